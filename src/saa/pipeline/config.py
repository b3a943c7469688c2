"""The pipeline configuration: every stage's config composed into one, loaded from TOML.

A TOML file has one table per stage, keys as the stage config's fields (units in
the names)::

    [camera]
    lens = "narrow17"          # or hfov_deg = 17.0

    [tbd]
    filter = "bank"
    beta = 0.9

    [detect]
    threshold = 1.2

A bad value fails at load time naming the file, the key, the allowed range and
the value received, e.g. ``cfg.toml: tbd.beta: must be in (0, 1), got 1.5``.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..enhance.conditioning import ArtefactConfig
from ..assess.assessor import AssessConfig
from ..avoid.avoider import AvoidConfig
from ..core.camera import LENSES, Camera, CameraConfig
from ..enhance.clutter import ClutterConfig
from ..detect.classifier import ClassifierConfig
from ..detect.declare import DeclareConfig
from ..detect.detector import DetectorConfig
from ..enhance.enhancer import EnhanceConfig
from ..core.errors import ConfigError, InputError
from ..detect.hold import HoldConfig
from ..enhance.skymask import SkyMaskConfig
from ..stabilise import StabiliseConfig
from ..tbd import FILTERS, TBDConfig
from ..track import TrackerConfig
from ..core.validate import check_range, from_mapping, to_mapping


def _default_skymask() -> SkyMaskConfig:
    """The flight default recomputes the sky mask every second frame (and on every re-basing
    of the stabiliser): the mask moves by whole 8 px cells and is smoothed over frames anyway,
    and this saves about 1 ms per 1024x768 frame (``saa bench --only pipeline``); compressed
    video keeps every frame (:meth:`PipelineConfig.for_compressed_video`)."""
    return SkyMaskConfig(update_every=2)


def _default_enhance() -> EnhanceConfig:
    return EnhanceConfig(clutter=ClutterConfig(enabled=True))


@dataclass(frozen=True)
class PipelineConfig:
    """All stages, one table each. ``track_enabled``/``avoid_enabled`` switch the later stages off.

    Attributes
    ----------
    camera : CameraConfig
        The camera model: lens or field of view (:class:`saa.core.camera.CameraConfig`).
    stabilise : StabiliseConfig
        Image stabilisation (:mod:`saa.stabilise`).
    skymask : SkyMaskConfig
        Sky / ground segmentation; the temporal filter sees the sky only (:mod:`saa.enhance.skymask`).
    enhance : EnhanceConfig
        Morphology and the clutter front end (:mod:`saa.enhance`).
    tbd : TBDConfig
        The temporal (track-before-detect) filter (:mod:`saa.tbd`).
    detect : DetectorConfig
        Thresholds, peaks and the persistence rule of the declarations (:mod:`saa.detect`).
    track : TrackerConfig
        Angle-only tracking (:mod:`saa.track`).
    assess : AssessConfig
        Threat assessment: alert levels per track (:mod:`saa.assess`).
    avoid : AvoidConfig
        The avoidance command (:mod:`saa.avoid`).
    artefacts : ArtefactConfig
        Compressed video conditioning, used with ``video_conditioning`` (:mod:`saa.enhance.conditioning`).
    declare : DeclareConfig
        The image gate on declared peaks, for compressed footage (:mod:`saa.detect.declare`).
    hold : HoldConfig
        Resolved aircraft held on their blob when the filter drops them (:mod:`saa.detect.hold`).
    track_enabled : bool
        Run tracking, assessment and avoidance after detection.
    avoid_enabled : bool
        Run avoidance (with ``track_enabled``).
    video_conditioning : bool
        Condition the morphology output for compressed video (``artefacts``).
    candidates_k : int
        How many candidate peaks each frame reports regardless of the threshold (for evaluation; 0: none).

    Notes
    -----
    ``declare`` (off by default; on for compressed real footage) is the image gate of
    :mod:`saa.detect.declare` on the declared peaks; ``classifier.enabled`` puts the learned
    candidate classifier of :mod:`saa.detect.classifier` in its place, and (``detect.threshold``
    not set) the temporal filter's threshold at the classifier's operating point.
    ``hold`` (:mod:`saa.detect.hold`) keeps measuring a high-contrast confirmed target on its blob
    when the temporal filter drops it (a resolved aircraft near closest approach); off for
    compressed real footage, where a held structure would bypass the declaration gate.

    ``video_conditioning`` (off by default; on for compressed real footage) replaces the
    enhancer by :class:`saa.enhance.conditioning.ConditionedEnhancer` with ``artefacts``: both
    contrast polarities balanced (``polarity = "auto"``), the codec block grid divided out,
    a noise-floor dither (``docs/evaluation.md``, real footage).

    The default detection chain is the clutter-aware one (``tbd.filter = "local"`` with
    ``enhance.clutter.enabled = true``): on simulated cloudy and target-free skies it
    removes the chapter chain's persistent cloud false alarms (``docs/clutter.md``).
    :meth:`with_filter` switches between it and the chapter's chains.
    """

    camera: CameraConfig = field(default_factory=CameraConfig)
    stabilise: StabiliseConfig = field(default_factory=StabiliseConfig)
    skymask: SkyMaskConfig = field(default_factory=_default_skymask)
    enhance: EnhanceConfig = field(default_factory=_default_enhance)
    tbd: TBDConfig = field(default_factory=TBDConfig)
    detect: DetectorConfig = field(default_factory=DetectorConfig)
    track: TrackerConfig = field(default_factory=TrackerConfig)
    assess: AssessConfig = field(default_factory=AssessConfig)
    avoid: AvoidConfig = field(default_factory=AvoidConfig)
    artefacts: ArtefactConfig = field(default_factory=lambda: ArtefactConfig(polarity="auto"))
    declare: DeclareConfig = field(default_factory=DeclareConfig)
    classifier: ClassifierConfig = field(default_factory=ClassifierConfig)
    hold: HoldConfig = field(default_factory=HoldConfig)
    track_enabled: bool = True
    avoid_enabled: bool = True
    video_conditioning: bool = False
    candidates_k: int = 5

    def __post_init__(self) -> None:
        for name in ("track_enabled", "avoid_enabled", "video_conditioning"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name}: must be true or false, got {getattr(self, name)!r}")
        check_range("candidates_k", self.candidates_k, 0, 100, integer=True)

    def replace(self, **changes: Any) -> "PipelineConfig":
        """A copy with top-level fields replaced (stage configs are replaced whole)."""
        return dataclasses.replace(self, **changes)

    def with_stage(self, stage: str, **changes: Any) -> "PipelineConfig":
        """A copy with fields of one stage config changed, validated again.

        Examples
        --------
        >>> cfg = PipelineConfig().with_stage("tbd", filter="hmm")
        >>> cfg.tbd.filter
        'hmm'
        """
        sub = getattr(self, stage)
        try:
            new = dataclasses.replace(sub, **changes)
        except ConfigError as exc:
            msg = str(exc)          # some configs name their fields with the stage already
            raise ConfigError(msg if msg.startswith(f"{stage}.") else f"{stage}.{msg}") from None
        return dataclasses.replace(self, **{stage: new})

    def with_filter(self, name: str) -> "PipelineConfig":
        """The chain of filter ``name``: a chapter filter (hmm, viterbi, bank) runs on the
        plain morphology output, as in the chapter; ``local`` runs behind the clutter front end
        (``clutter_front_end`` of its entry in :data:`saa.tbd.base.FILTERS`).

        Examples
        --------
        >>> cfg = PipelineConfig().with_filter("bank")
        >>> cfg.tbd.filter, cfg.enhance.clutter.enabled
        ('bank', False)
        """
        FILTERS.check("tbd.filter", name)
        clutter = dataclasses.replace(self.enhance.clutter, enabled=FILTERS.get(name).clutter_front_end)
        return self.with_stage("tbd", filter=name).with_stage("enhance", clutter=clutter)

    def for_compressed_video(self) -> "PipelineConfig":
        """The profile for lossy (H.264 and the like) video: the chapter's bank on the
        conditioned morphology output (both polarities, codec grid removed, noise floor),
        declared through the image gate of :mod:`saa.detect.declare` (isolated, contrasted peaks
        only; scene structures removed from the filter's input).

        Why each part is there (each measured with and without it on the Halmstad clips,
        ``docs/evaluation.md``): the flight default's tile-local chain, tuned on lossless
        frames, detects 0 % of the labelled frames of visible clips (codec smoothing leaves its
        measurement model almost no noise to scale by) where this profile detects 73 %; the
        declaration gate, the sky mask's ``sky_line_from_top`` and the persistence rule
        (:mod:`saa.detect.persistence`) bring the false-alarm events down to about one per
        minute on the 112 visible clips (``saa dataset --sensor V``).
        """
        cfg = self.with_filter("bank").replace(video_conditioning=True)
        return (cfg.with_stage("declare", enabled=True)
                .with_stage("hold", min_contrast_grey=0.0)
                .with_stage("skymask", update_every=1, sky_line_from_top=True))

    def to_dict(self) -> dict[str, Any]:
        return to_mapping(self)

    def camera_for(self, source_camera: Camera | None, width: int, height: int) -> Camera:
        """The camera: forced by this config, else the source's, else 51 deg."""
        hfov = self.camera.resolve_hfov()
        if hfov is not None:
            return Camera.from_hfov(hfov, width, height)
        if source_camera is not None:
            return source_camera
        return Camera.from_hfov(LENSES["wide51"][0], width, height)


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None, *,
                base: PipelineConfig | None = None) -> PipelineConfig:
    """Load a TOML config file (None: defaults) and apply ``overrides`` (a nested dict).

    ``base`` (default: :class:`PipelineConfig`'s defaults) is what the file and the
    overrides apply to, in that order: a profile such as :meth:`PipelineConfig.for_compressed_video`
    as the base, so that the user's file and command line win over the profile.

    Raises
    ------
    InputError
        The file is missing or not TOML.
    ConfigError
        A key is unknown or a value is out of range (the message names the file and key).
    """
    data: dict[str, Any] = {}
    where = "config"
    if path is not None:
        p = Path(path)
        where = str(p)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(f"{p}: no such config file") from None
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{p}: not valid TOML ({exc})") from None
        except UnicodeDecodeError:
            raise InputError(f"{p}: not UTF-8 text (a TOML file is UTF-8)") from None
        except OSError as exc:
            raise InputError(f"{p}: cannot read ({exc.strerror})") from None
    if overrides:
        data = _merge(data, overrides)
    if base is not None:
        data = _merge(base.to_dict(), data)
    try:
        return from_mapping(PipelineConfig, data, "")
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def dump_toml(cfg: PipelineConfig) -> str:
    """The config as TOML text (so a run's config can be re-used as a file)."""
    d = cfg.to_dict()
    top = {k: v for k, v in d.items() if not isinstance(v, dict)}
    lines = [f"{k} = {_toml_value(v)}" for k, v in top.items()]
    for k, v in d.items():
        if isinstance(v, dict):
            lines += _toml_table(k, v)
    return "\n".join(lines) + "\n"


def _toml_table(name: str, d: dict[str, Any]) -> list[str]:
    lines = ["", f"[{name}]"]
    subs = []
    for k, v in d.items():
        if isinstance(v, dict):
            subs.append((k, v))
        elif v is not None:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in subs:
        lines += _toml_table(f"{name}.{k}", v)
    return lines


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v) if v == v and v not in (float("inf"), float("-inf")) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    return str(v)
