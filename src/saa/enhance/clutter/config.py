"""Settings of the clutter front end (:mod:`saa.enhance.clutter`)."""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

from ...core.errors import ConfigError
from ...core.validate import check_choice, check_range

__all__ = ["ClutterConfig"]


@dataclass(frozen=True)
class ClutterConfig:
    """Settings of the clutter front end (:mod:`saa.enhance.clutter`).

    Attributes
    ----------
    enabled : bool
        Whether :class:`saa.enhance.enhancer.Enhancer` applies the front end.
    levels : int
        ``pyrDown`` reductions before the gradient (blur about ``2^levels`` px).
    grad_thr_grey_px : float
        Edge gate ``g_0``: clutter where the blurred gradient exceeds it (grey levels / px).
        0 switches the gate off.
    gate_radius_px : int
        Half-side of the square around a strong edge that is gated (full-res pixels).
    texture_k : float
        Texture gate: clutter where the local band-pass energy exceeds ``texture_k``
        times its clear-sky reference (0 switches the gate off).
    texture_window_px : int
        Side of the texture window (full-res pixels).
    cfar_window_px, cfar_guard_px : int
        Odd side ``W`` of the CFAR window and ``G`` of its guard square (full-res pixels).
        ``cfar_window_px = 0`` switches the CFAR off (global RMS of clear sky instead).
    cfar_decimate : int
        The CFAR windows are evaluated on ``Y`` area-reduced by this factor.
    floor_fraction : float
        Floor of the local scale as a fraction of the global clear-sky RMS. 1 (default):
        the CFAR can raise the scale above the clear-sky noise but never lower it
        (a small island of clear sky between gated clouds has few ring samples,
        and a lower floor let their scale fall and raised false alarms).
    border_px : int
        Zeroed border width (pixels).
    large_px : int
        Larger element of the multi-scale check (0 = off; odd, > the enhancer's element).
    gate_guard_px : int
        Guard of the edge gate: strong edges closer than this (half-side, pixels) do
        not gate, so a compact object does not gate itself; an edge that extends
        beyond the guard still does (0: no guard, a plain square).
    texture_guard_px : int
        Side of the texture ring's guard square (full-res pixels).
    scales : int
        Resolved-object channels: pyramid levels ``l = 1 .. scales`` (the frame
        reduced ``l`` times by ``cv2.pyrDown``), each with the enhancer's morphology
        and this front end run at that level (windows, guards and border in that
        level's pixels, edge gate guard ``scale_gate_guard_px``), combined as
        ``z = max(z_0, up(z_l) - scale_offset)`` (:mod:`saa.enhance.clutter.levels`). 0 = off.
    scale_offset : float
        Offset ``delta`` subtracted from each level's normalised output: a point
        target (whose larger levels are weak) and clear-sky noise keep ``z_0``.
    scale_gate_radius_px, scale_gate_guard_px, scale_texture_k, scale_texture_guard_px
        ``gate_radius_px``, ``gate_guard_px``, ``texture_k`` and ``texture_guard_px`` of the
        levels ``l >= 1`` (in that level's pixels). The texture threshold is higher there:
        the reduction averages the sensor noise away, so the clear-sky reference ``T_ref``
        is set by the sky's own faint structure and ``1.3 T_ref`` would gate half the sky.
    gate_every : int
        :class:`ClutterFilter` computes the gates of every level (edge, texture, border)
        on every ``gate_every``-th frame and keeps them for the frames between (1: every
        frame); the CFAR scales run on every frame (``docs/clutter.md``, "Front end: the figures
        behind its settings").
    gate_refresh_z : float
        After a frame whose resolved-object levels raised ``z`` by more than this
        (``max P(a_1) - delta``; its values on clear, cloudy and resolved-aircraft flights
        are in ``docs/clutter.md``), :class:`ClutterFilter` computes new gates for the coarse levels on the next frame:
        kept ones cannot follow an aircraft growing near closest approach.
    """

    enabled: bool = False
    levels: int = 2
    grad_thr_grey_px: float = 1.0
    gate_radius_px: int = 8
    texture_k: float = 1.3
    texture_window_px: int = 31
    cfar_window_px: int = 33
    cfar_guard_px: int = 9
    cfar_decimate: int = 4
    floor_fraction: float = 1.0
    border_px: int = 4
    large_px: int = 0
    gate_guard_px: int = 0
    texture_guard_px: int = 9
    scales: int = 2
    scale_offset: float = 3.0
    scale_gate_radius_px: int = 12
    scale_gate_guard_px: int = 8
    scale_texture_k: float = 4.0
    scale_texture_guard_px: int = 13
    gate_every: int = 4
    gate_refresh_z: float = 8.0

    def __post_init__(self) -> None:
        check_choice("enabled", self.enabled, (True, False))
        check_range("levels", self.levels, 0, 5, integer=True)
        check_range("grad_thr_grey_px", self.grad_thr_grey_px, 0, 255)
        check_range("gate_radius_px", self.gate_radius_px, 0, 200, integer=True)
        check_range("texture_k", self.texture_k, 0, 100)
        check_range("texture_window_px", self.texture_window_px, 3, 501, integer=True)
        check_range("cfar_window_px", self.cfar_window_px, 0, 501, integer=True)
        check_range("cfar_guard_px", self.cfar_guard_px, 1, 499, integer=True)
        check_range("cfar_decimate", self.cfar_decimate, 1, 8, integer=True)
        check_range("floor_fraction", self.floor_fraction, 0, 10)
        check_range("border_px", self.border_px, 0, 100, integer=True)
        check_range("large_px", self.large_px, 0, 101, integer=True)
        check_range("gate_guard_px", self.gate_guard_px, 0, 199, integer=True)
        check_range("texture_guard_px", self.texture_guard_px, 1, 499, integer=True)
        check_range("scales", self.scales, 0, 4, integer=True)
        check_range("scale_offset", self.scale_offset, 0, 100)
        check_range("scale_gate_radius_px", self.scale_gate_radius_px, 0, 200, integer=True)
        check_range("scale_gate_guard_px", self.scale_gate_guard_px, 0, 199, integer=True)
        check_range("scale_texture_k", self.scale_texture_k, 0, 100)
        check_range("scale_texture_guard_px", self.scale_texture_guard_px, 1, 499, integer=True)
        check_range("gate_every", self.gate_every, 1, 100, integer=True)
        check_range("gate_refresh_z", self.gate_refresh_z, 0, 1e6)
        if self.gate_guard_px and self.gate_guard_px >= self.gate_radius_px:
            raise ConfigError(f"gate_guard_px: must be smaller than gate_radius_px "
                              f"({self.gate_radius_px}), got {self.gate_guard_px}")
        if self.scales:
            self.level_config()   # validates the levels' settings
        if self.texture_guard_px >= self.texture_window_px:
            raise ConfigError(f"texture_guard_px: must be smaller than texture_window_px "
                              f"({self.texture_window_px}), got {self.texture_guard_px}")
        if self.cfar_window_px:
            for name in ("cfar_window_px", "cfar_guard_px"):
                if getattr(self, name) % 2 == 0:
                    raise ConfigError(f"{name}: must be an odd integer, got {getattr(self, name)}")
            if self.cfar_guard_px >= self.cfar_window_px:
                raise ConfigError(f"cfar_guard_px: must be smaller than cfar_window_px "
                                  f"({self.cfar_window_px}), got {self.cfar_guard_px}")
        if self.large_px and self.large_px % 2 == 0:
            raise ConfigError(f"large_px: must be 0 or an odd integer, got {self.large_px}")


    def level_config(self) -> "ClutterConfig":
        """The settings of the resolved-object levels ``l >= 1`` (``scales = 0``)."""
        return dataclasses.replace(
            self, scales=0, gate_radius_px=self.scale_gate_radius_px,
            gate_guard_px=self.scale_gate_guard_px, texture_k=self.scale_texture_k,
            texture_guard_px=self.scale_texture_guard_px)


@functools.lru_cache(maxsize=16)
def _level_config(c: ClutterConfig) -> ClutterConfig:
    """:meth:`ClutterConfig.level_config`, once per config (the settings are frozen)."""
    return c.level_config()
