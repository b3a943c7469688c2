"""The simulator: a frame source that knows the truth, steppable in closed loop.

One :meth:`Simulator.step` renders one frame at ``t_k = k / fps``: own-ship
and intruder geometry, camera attitude (own-ship attitude plus jitter), sky
warp, intruder silhouettes, sensor noise; it returns the frame (with the IMU
attitude record, as a flight folder would give it) and the truth of every
intruder. The command passed to ``step`` acts over the interval from the
previous frame to this one (a closed loop computes it from the previous frame).

Truth per target per frame (``truth.csv``): pixel position in the raw frame
(jitter included; NaN when outside the image), range, bearing and elevation
of eq. 10.4 in the (true) camera frame, time to closest approach from the
current relative state (``tcpa = -r.v / |v|^2``, straight-line), predicted
miss distance, SNR as defined in :mod:`saa.sim.sensor`, visibility (in the
image and less than half hidden by cloud), apparent wing span in pixels,
projected area ``area_px`` (the integral of the rendered coverage, px^2), the
signed peak contrast in grey levels and the cloud occlusion (coverage-weighted
cloud opacity, when the intruder is behind the clouds).

Apparent contrast follows Koschmieder's law of the atmosphere::

    C(R) = C0 exp(-3.912 R / V_met)

(``V_met`` the meteorological visibility), and the target changes the
background ``B`` by ``B C(R) c(x, y) (1 - alpha(x, y))`` with the coverage ``c``
of :mod:`saa.sim.target` and the cloud opacity ``alpha`` when the intruder is
behind the clouds (above the cloud layer, or beyond ``cloud_range_m`` when set).
With ``scenario.snr`` set, ``C`` is scaled every frame so that the unoccluded
peak SNR equals it (a dark target's ``C`` stops at -1: one too small to reach
that SNR even when black gets less, and the truth says what it got).
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass, fields
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from numpy.typing import NDArray

from .. import __version__
from ..core.camera import Camera
from ..core.frame import Attitude, Frame
from ..core.geometry import R_BODY_FROM_CAM, body_from_cam, ned_from_body, rot_y, wrap_pi
from ..io.source import Source
from ..core.validate import check_range
from .encounter import IntruderTrajectory, Scenario, make_ownship, place_intruder, planned_heading_cmd
from .ownship import OwnShip
from .platform import Imu, Jitter, Walk
from .sensor import Sensor, snr_db
from .sky import SkyCanvas
from .target import patch_bounds, project_bars, render_coverage

KOSCHMIEDER = 3.912


@dataclass(frozen=True)
class TargetTruth:
    """Truth of one intruder in one frame (angles in degrees, as written to truth.csv)."""

    frame: int
    time_s: float
    target_id: int
    x: float
    y: float
    range_m: float
    bearing_deg: float
    elevation_deg: float
    tcpa_s: float
    cpa_m: float
    snr: float
    snr_db: float
    visible: int
    in_image: int
    size_px: float
    area_px: float
    contrast_grey: float
    occlusion: float

    def row(self) -> list[Any]:
        """The CSV row; x, y empty when the target is outside the image."""
        r = list(astuple(self))
        if not math.isfinite(self.x):
            r[3] = r[4] = ""
        return r


TRUTH_COLUMNS = tuple(f.name for f in fields(TargetTruth))
TRUTH_EXTRA = TRUTH_COLUMNS[6:]
STATE_EXTRA = ("true_roll_rad", "true_pitch_rad", "true_yaw_rad", "north_m", "east_m", "alt_m",
               "vn_mps", "ve_mps", "vd_mps", "bank_deg", "heading_cmd_deg", "climb_cmd_mps")


class Simulator:
    """Closed-loop capable encounter simulator.

    Parameters
    ----------
    scenario : Scenario
    seed : int
        Everything random (sky, jitter, IMU, noise) comes from independent streams of this seed.
    camera_yaw_deg : float
        The camera's mount turned from the nose (positive right; one camera of an array,
        :mod:`saa.pipeline.array`): ``R_body_from_cam = Rz(yaw) Ry(pitch) R_BODY_FROM_CAM``.

    Attributes
    ----------
    camera : Camera
    ownship : OwnShip
        Live own-ship state (``position``, ``velocity``, ``heading``, ``bank``, ...).
    intruders : list of IntruderTrajectory
        ``intruders[i].state(t)`` gives position, velocity and attitude at any time.
    truth : list of TargetTruth
        Every truth row so far.
    state_rows : list of list
        Every ``state.csv`` row so far (header ``frame,time_s,roll_rad,pitch_rad,yaw_rad`` + STATE_EXTRA).
    min_range_m : (N,) float64
        Smallest own-ship to intruder distance so far (checked at 50 Hz between frames).

    Examples
    --------
    >>> from saa.sim import make_scenario
    >>> sim = Simulator(make_scenario("head-on", duration_s=0.2, clouds=0.0), seed=1)
    >>> [f.index for f, _ in sim.frames()]
    [0, 1, 2]
    """

    def __init__(self, scenario: Scenario, *, seed: int = 0, camera_yaw_deg: float = 0.0) -> None:
        check_range("seed", seed, 0, 2**63 - 1, integer=True)
        check_range("camera_yaw_deg", camera_yaw_deg, -180, 180)
        self.scenario = scn = scenario
        self.seed = int(seed)
        self.camera_yaw_deg = float(camera_yaw_deg)
        self.camera: Camera = scn.camera()
        ss = np.random.SeedSequence(self.seed)
        r_sky, r_noise, r_jit, r_imu = (np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(4))
        self.ownship: OwnShip = make_ownship(scn)
        self.intruders: list[IntruderTrajectory] = [place_intruder(scn, s) for s in scn.intruders]
        self.jitter = Jitter(scn.jitter_px / self.camera.fx, r_jit)
        r_walk = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, 4])))
        self.walk = (Walk(scn.jitter_walk_px / self.camera.fx, math.radians(scn.roll_osc_deg), scn.roll_osc_hz,
                          scn.fps, scn.duration_s, r_walk)
                     if scn.jitter_walk_px > 0 or scn.roll_osc_deg > 0 else None)
        self.imu = Imu(math.radians(scn.imu_noise_deg), math.radians(scn.imu_bias_deg), scn.imu_offset_s, r_imu,
                       fault=scn.imu_fault)
        self.sky = SkyCanvas(scn, self.camera, r_sky, math.radians(scn.own_heading_deg + camera_yaw_deg))
        self.sensor = Sensor(self.camera, scn.read_noise_grey, scn.shot_gain, scn.vignetting, r_noise)
        self.R_body_from_cam = (body_from_cam(math.radians(camera_yaw_deg), math.radians(scn.camera_pitch_deg))
                                if camera_yaw_deg else rot_y(math.radians(scn.camera_pitch_deg)) @ R_BODY_FROM_CAM)
        self.dt = 1.0 / scn.fps
        self.n_frames = scn.n_frames
        self.index = 0
        self.truth: list[TargetTruth] = []
        self.state_rows: list[list[Any]] = []
        self.min_range_m = np.full(len(self.intruders), np.inf)
        self._hist_t: list[float] = []
        self._hist_att: list[NDArray[np.float64]] = []
        self._bg = np.empty(self.camera.shape, np.float32)
        self._cmd = (planned_heading_cmd(scn, 0.0), 0.0)
        self.R_ned_from_cam = np.eye(3)

    def reset(self) -> None:
        """Back to frame 0 with the same scenario and seed (the same flight again)."""
        self.__init__(self.scenario, seed=self.seed, camera_yaw_deg=self.camera_yaw_deg)  # type: ignore[misc]

    # ------------------------------------------------------------------ access
    @property
    def meta(self) -> dict[str, Any]:
        """What ``meta.json`` of this flight holds (fps, camera, scenario, seed, CPA states, IMU)."""
        return flight_meta(self)

    @property
    def time_s(self) -> float:
        """Time of the next frame to render."""
        return self.index * self.dt

    @property
    def done(self) -> bool:
        return self.index >= self.n_frames

    def intruder_positions(self, t: float | None = None) -> NDArray[np.float64]:
        """(N, 3) intruder NED positions at ``t`` (default: the last rendered frame)."""
        t = self._t_last if t is None else t
        return np.array([tr.state(t)[0] for tr in self.intruders]).reshape(-1, 3)

    @property
    def _t_last(self) -> float:
        return max(0, self.index - 1) * self.dt

    # ------------------------------------------------------------------ stepping
    def frames(self) -> Iterator[tuple[Frame, list[TargetTruth]]]:
        """Yield ``(frame, truth)`` until the scenario's duration, holding the original course."""
        while not self.done:
            yield self.step()

    def step(self, command: Any = None, *, advance: bool = True) -> tuple[Frame, list[TargetTruth]]:
        """Advance to the next frame under ``command`` and render it.

        ``command`` is anything with ``heading_cmd_deg`` (relative to the original course,
        positive right) and ``climb_cmd_mps`` (e.g. :class:`saa.core.types.Command`); ``None`` or
        ``active=False`` holds the original course, level. ``advance=False`` renders the next
        frame without moving the own-ship: another simulator sharing ``ownship`` (a second
        camera of the same aircraft) moves it.
        """
        if self.index > 0 and advance:
            self._advance(command)
        out = self._render()
        self.index += 1
        return out

    def _advance(self, command: Any) -> None:
        t0 = (self.index - 1) * self.dt
        n = max(1, int(math.ceil(self.dt / 0.02 - 1e-9)))
        h = self.dt / n
        for k in range(n):
            t = t0 + k * h
            base = planned_heading_cmd(self.scenario, t)
            if command is None or not getattr(command, "active", True):
                psi, climb = base, 0.0
            else:
                psi = base + math.radians(float(command.heading_cmd_deg))
                climb = float(getattr(command, "climb_cmd_mps", 0.0))
            self._cmd = (psi, climb)
            self.ownship.step(h, psi, climb)
            if self.intruders:
                d = np.linalg.norm(self.intruder_positions(t + h) - self.ownship.position, axis=1)
                np.minimum(self.min_range_m, d, out=self.min_range_m)

    def _imu_true(self, t: float) -> NDArray[np.float64]:
        """True airframe + jitter attitude at any past (or slightly future) time."""
        keep = int(abs(self.imu.offset_s) / self.dt) + 3  # enough history to interpolate the lag
        ts = np.asarray(self._hist_t[-keep:])
        att = np.asarray(self._hist_att[-keep:])
        if len(ts) == 1 or t <= ts[-1]:
            own = np.array([np.interp(t, ts, att[:, j]) for j in range(3)])
        else:
            slope = (att[-1] - att[-2]) / (ts[-1] - ts[-2])
            own = att[-1] + slope * (t - ts[-1])
        return own + self._motion(t)

    def _motion(self, t: float) -> NDArray[np.float64]:
        """Platform attitude disturbance (jitter, random walk, roll oscillation) at ``t`` (rad)."""
        d = self.jitter.at(t)
        return d if self.walk is None else d + self.walk.at(t)

    def _render(self) -> tuple[Frame, list[TargetTruth]]:
        scn, cam, k = self.scenario, self.camera, self.index
        t = k * self.dt
        own = self.ownship
        roll, pitch, yaw = own.attitude()
        att_own = np.array([roll, pitch, own.heading])
        self._hist_t.append(t)
        self._hist_att.append(att_own)
        true_att = att_own + self._motion(t)
        R_ned_from_cam = ned_from_body(*true_att) @ self.R_body_from_cam
        self.R_ned_from_cam = R_ned_from_cam
        R_cam_from_ned = R_ned_from_cam.T
        self.sky.ensure_in_view(R_ned_from_cam, t)
        bg = self.sky.render(R_ned_from_cam, t, out=self._bg)
        cam_pos = own.position.copy()
        rows = []
        for i, traj in enumerate(self.intruders):
            rows.append(self._target(i, traj, t, bg, R_cam_from_ned, cam_pos))
        if self.intruders:
            np.minimum(self.min_range_m, [r.range_m for r in rows], out=self.min_range_m)
        image = self.sensor.expose(bg)
        imu = self.imu.measure(self._imu_true(t - self.imu.offset_s), t, k)
        imu[2] = float(wrap_pi(imu[2])) if np.isfinite(imu[2]) else math.nan
        v = own.velocity
        self.state_rows.append([
            k, t, imu[0], imu[1], imu[2], true_att[0], true_att[1], float(wrap_pi(true_att[2])),
            cam_pos[0], cam_pos[1], -cam_pos[2], v[0], v[1], v[2] + 0.0, math.degrees(own.bank),
            math.degrees(float(wrap_pi(self._cmd[0]))), self._cmd[1]])
        self.truth.extend(rows)
        att = Attitude(float(imu[0]), float(imu[1]), float(imu[2])) if np.isfinite(imu).all() else None
        frame = Frame(k, t, image, att, f"sim:{scn.name}#{k}")
        return frame, rows

    def _target(self, i: int, traj: IntruderTrajectory, t: float, bg: NDArray[np.float32],
                R_cam_from_ned: NDArray[np.float64], cam_pos: NDArray[np.float64]) -> TargetTruth:
        scn, cam, spec = self.scenario, self.camera, traj.spec
        pos, vel, att_i = traj.state(t)
        rel = pos - cam_pos
        rng = float(np.linalg.norm(rel))
        p_cam = R_cam_from_ned @ rel
        x, y, vis = cam.project(p_cam[None, :])
        x_f, y_f, in_img = float(x[0]), float(y[0]), bool(vis[0])
        if p_cam[2] > 0:
            bearing = math.degrees(math.atan(p_cam[0] / p_cam[2]))
            elevation = math.degrees(math.atan(-p_cam[1] / p_cam[2]))
        else:
            bearing = elevation = math.nan
        v_rel = vel - self.ownship.velocity
        vv = float(v_rel @ v_rel)
        tcpa = -float(rel @ v_rel) / vv if vv > 1e-12 else math.inf
        cpa = float(np.linalg.norm(rel + v_rel * max(tcpa, 0.0))) if math.isfinite(tcpa) else rng
        size_px = spec.wingspan_m * cam.fx / max(rng, 1e-9)
        snr = contrast = occ = area = 0.0
        bars = project_bars(cam, R_cam_from_ned, cam_pos, ned_from_body(*att_i), pos, spec.wingspan_m)
        patch = patch_bounds(bars, scn.psf_sigma_px, cam.width, cam.height) if bars is not None else None
        if patch is not None:
            x0, y0, w, h = patch
            cov = render_coverage(bars, x0, y0, w, h, scn.psf_sigma_px)  # type: ignore[arg-type]
            area = float(cov.sum())  # projected area in px^2 (union of the bars, inside the image)
            B = bg[y0:y0 + h, x0:x0 + w]
            V = self.sensor.vignette_at(x0, y0, w, h)
            C = spec.contrast * math.exp(-KOSCHMIEDER * rng / scn.visibility_m)
            unocc = (B * cov) * V
            if scn.snr is not None:
                j = int(np.argmax(unocc))
                pk = float(unocc.flat[j])
                sd0 = float(self.sensor.noise_sd(float((B * V).flat[j]) if np.ndim(V) else float(B.flat[j])))
                C = math.copysign(scn.snr * sd0 / pk, spec.contrast) if pk > 0 else 0.0
                C = max(C, -1.0)  # nothing is darker than black: a tiny dark target may fall short
            if scn.cloud_range_m is None:  # the layer: a line of sight meets it before the intruder
                behind = -rel[2] > scn.cloud_base_m  # iff the intruder is above the cloud base
            else:
                behind = rng > scn.cloud_range_m
            if behind and scn.clouds > 0:
                alpha = self.sky.alpha_patch(self.R_ned_from_cam, t, x0, y0, w, h)
                s = float(cov.sum())
                occ = float((cov * alpha).sum() / s) if s > 0 else 0.0
                vis_frac = 1.0 - alpha
            else:
                vis_frac = 1.0
            delta = (B * np.float32(C)) * cov * vis_frac
            shown = delta * V
            j = int(np.argmax(np.abs(shown)))
            contrast = float(shown.flat[j])
            level = float(B.flat[j] * (V.flat[j] if np.ndim(V) else V))
            sd = float(self.sensor.noise_sd(level))
            snr = abs(contrast) / sd if sd > 0 else math.inf
            B += delta
        visible = int(in_img and occ < 0.5 and snr > 0)
        if not in_img:
            x_f = y_f = math.nan
        return TargetTruth(self.index, t, i + 1, x_f, y_f, rng, bearing, elevation, tcpa, cpa, snr,
                           snr_db(snr), visible, int(in_img), size_px, area, contrast, occ)


class SimSource(Source):
    """A :class:`saa.io.source.Source` that renders a scenario on the fly (no disk).

    Iterating yields the frames of :meth:`Simulator.frames` (IMU attitude attached);
    ``sim`` gives the truth (``sim.truth``) and state as they are produced. ``state`` is
    None: the attitude travels with each frame, as the IMU record would.
    """

    def __init__(self, scenario: Scenario, *, seed: int = 0) -> None:
        self.sim = Simulator(scenario, seed=seed)
        self.path = Path(f"sim:{scenario.name}")
        self.meta = flight_meta(self.sim)
        self.state = None
        self.fps = float(scenario.fps)
        self.n_frames = self.sim.n_frames
        self.skipped = []

    def frame_size(self) -> tuple[int, int]:
        return self.sim.camera.width, self.sim.camera.height

    def __iter__(self) -> Iterator[Frame]:
        self.sim.reset()
        for frame, _ in self.sim.frames():
            yield frame


def flight_meta(sim: Simulator) -> dict[str, Any]:
    """meta.json content of a simulated flight (deterministic: no clock, no host)."""
    scn, cam = sim.scenario, sim.camera
    return {
        "fps": scn.fps, "hfov_deg": cam.hfov_deg, "width": cam.width, "height": cam.height,
        "camera": cam.to_dict(), "source": "saa.sim", "saa_version": __version__, "seed": sim.seed,
        "scenario": scn.to_dict(),
        "intruders": [{"target_id": i + 1, "tcpa_s": tr.t_cpa, "position_cpa_ned_m": tr.p_cpa.tolist(),
                       "heading_cpa_deg": math.degrees(tr.psi_cpa)} for i, tr in enumerate(sim.intruders)],
        "imu": {"bias_rad": sim.imu.bias.tolist(), "noise_rad": sim.imu.noise, "offset_s": sim.imu.offset_s,
                **({"fault": sim.imu.fault} if sim.imu.fault else {})},
        "snr_definition": "peak |target contrast| (grey, noise-free) / noise sd of the background at that pixel; "
                          "snr_db = 20 log10(snr)",
    }


def write_flight(scenario: Scenario, out: str | Path, *, seed: int = 0, progress: bool = False,
                 force: bool = False) -> Path:
    """Simulate ``scenario`` and write a flight folder (frames, meta.json, state.csv, truth.csv).

    The folder appears only when complete, and replaces only an earlier simulated flight
    (or an empty folder; anything with ``force``). Same scenario and seed give the same bytes.
    """
    from ..io.flight import FlightWriter

    sim = Simulator(scenario, seed=seed)
    out = Path(out)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sim.n_frames, desc=f"simulate {scenario.name}", unit="frame")
    with FlightWriter(out, meta=flight_meta(sim), with_state=True, with_truth=True,
                      state_extra=STATE_EXTRA, truth_extra=TRUTH_EXTRA, written_by="saa simulate",
                      force=force) as fw:
        for frame, truth in sim.frames():
            fw.add_frame(frame.image)
            fw.add_state(sim.state_rows[-1])
            for tt in truth:
                fw.add_truth(tt.row())
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return out
