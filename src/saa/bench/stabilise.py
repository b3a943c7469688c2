"""Stabilisation benchmarks, and a small jittered-sky generator with exact truth.

The generator (:func:`jitter_flight`) is self-contained so that the
stabilisation proof and tests do not depend on the simulator: a procedural
cloud (or blue) sky lies on the image plane of a fixed reference attitude,
far away; each frame is that sky seen at a jittered attitude, through the
project's camera model (homography ``K R_cn(a_k) R_cn(a_ref)^T K^-1``), with
sensor noise and 8-bit quantisation. The IMU record is the true attitude plus
white noise, a constant bias and an optional time offset.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.frame import Attitude, Frame
from ..stabilise.imu import cam_from_ned, homography_between
from . import BenchRow, time_ms


# ---------------------------------------------------------------------- sky
def cloud_sky(height: int, width: int, rng: np.random.Generator, *, coverage: float = 0.5,
              sky_dn: float = 140.0, gradient_dn: float = 30.0, cloud_dn: float = 70.0) -> NDArray[np.float32]:
    """A float32 sky: vertical brightness gradient plus fractal clouds (``coverage`` 0: blue sky)."""
    y = np.linspace(-1.0, 1.0, height, dtype=np.float32)[:, None]
    sky = sky_dn + gradient_dn * y + np.zeros((1, width), np.float32)
    if coverage <= 0:
        return sky.astype(np.float32)
    field_ = np.zeros((height, width), np.float32)
    amp = 1.0
    for octave in range(6):
        cells = 3 * 2 ** octave
        gh, gw = max(2, cells * height // max(height, width)), max(2, cells * width // max(height, width))
        g = rng.standard_normal((gh + 1, gw + 1)).astype(np.float32)
        field_ += amp * cv2.resize(g, (width, height), interpolation=cv2.INTER_CUBIC)
        amp *= 0.55
    field_ = (field_ - field_.mean()) / (field_.std() + 1e-9)
    thr = float(np.quantile(field_, 1.0 - coverage))
    dens = np.clip((field_ - thr) / 1.0, 0.0, 1.0)
    dens = dens * dens * (3.0 - 2.0 * dens)  # smoothstep: soft and hard edges
    return (sky + cloud_dn * dens).astype(np.float32)


@dataclass
class JitterFlight:
    """A jittered sky flight: frames, true and measured attitudes."""

    camera: Camera
    frames: list[Frame]
    true_att: list[Attitude]
    ref_att: Attitude
    meta: dict[str, object] = field(default_factory=dict)

    def true_raw_to_frame(self, k: int, j: int) -> NDArray[np.float64]:
        """Homography raw frame ``k`` pixels -> frame ``j`` pixels."""
        return homography_between(self.camera, self.true_att[k], self.true_att[j])


def jitter_attitudes(n: int, fps: float, rng: np.random.Generator, *, jitter_deg: float,
                     roll_jitter_deg: float, turn_dps: float = 0.0,
                     base: Attitude = Attitude(0.0, 0.0, 0.0), dt_offset_s: float = 0.0) -> list[Attitude]:
    """Attitudes: sums of sinusoids (0.4-6 Hz, random phases) with the given RMS per axis."""
    freqs = np.array([0.4, 1.3, 2.9, 6.1])
    ph = rng.uniform(0, 2 * np.pi, (3, len(freqs)))
    amp = np.array([1.0, 0.6, 0.35, 0.2])
    norm = math.sqrt(0.5 * float(np.sum(amp ** 2)))
    t = np.arange(n) / fps + dt_offset_s
    out = []
    rms = np.radians([roll_jitter_deg, jitter_deg, jitter_deg])
    for tk in t:
        v = (amp[None, :] * np.sin(2 * np.pi * freqs[None, :] * tk + ph)).sum(axis=1) / norm * rms
        out.append(Attitude(base.roll + v[0], base.pitch + v[1], base.yaw + v[2] + math.radians(turn_dps) * tk))
    return out


def jitter_flight(n_frames: int = 60, *, seed: int = 0, sky: str = "cloudy", width: int = 1024,
                  height: int = 768, hfov_deg: float = 51.0, fps: float = 15.0, jitter_deg: float = 0.1,
                  roll_jitter_deg: float = 0.05, turn_dps: float = 0.0, noise_dn: float = 2.0,
                  imu_noise_deg: float = 0.01, imu_bias_deg: float = 0.05, imu_offset_s: float = 0.0,
                  coverage: float = 0.5) -> JitterFlight:
    """A flight of ``n_frames`` jittered frames with exact truth (see the module docstring).

    ``sky`` is "cloudy" or "blue". ``imu_offset_s`` delays the IMU record: the
    attitude written for frame k is the true one at ``t_k - imu_offset_s``.
    """
    rng = np.random.default_rng(seed)
    cam = Camera.from_hfov(hfov_deg, width, height)
    att = jitter_attitudes(n_frames, fps, rng, jitter_deg=jitter_deg, roll_jitter_deg=roll_jitter_deg,
                           turn_dps=turn_dps)
    att_imu = jitter_attitudes(n_frames, fps, np.random.default_rng(seed), jitter_deg=jitter_deg,
                               roll_jitter_deg=roll_jitter_deg, turn_dps=turn_dps, dt_offset_s=-imu_offset_s)
    rng_rest = np.random.default_rng(seed + 1)
    max_ang = math.radians(4 * max(jitter_deg, roll_jitter_deg) + abs(turn_dps) * n_frames / fps)
    margin = int(math.ceil(cam.fx * math.tan(max_ang) + 0.5 * max_ang * math.hypot(width, height))) + 8
    tw, th = width + 2 * margin, height + 2 * margin
    tex = cloud_sky(th, tw, rng_rest, coverage=coverage if sky == "cloudy" else 0.0)
    ref = Attitude(0.0, 0.0, 0.0)
    K_tex = cam.K.copy()
    K_tex[0, 2] += margin
    K_tex[1, 2] += margin
    Kinv = np.linalg.inv(cam.K)
    bias = np.radians(imu_bias_deg) * rng_rest.standard_normal(3)
    frames = []
    for k, (a, ai) in enumerate(zip(att, att_imu)):
        H_tex_from_raw = K_tex @ cam_from_ned(ref) @ cam_from_ned(a).T @ Kinv
        img = cv2.warpPerspective(tex, H_tex_from_raw, (width, height),
                                  flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        img = img + rng_rest.normal(0.0, noise_dn, img.shape).astype(np.float32)
        u8 = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        e = np.radians(imu_noise_deg) * rng_rest.standard_normal(3) + bias
        meas = Attitude(ai.roll + e[0], ai.pitch + e[1], ai.yaw + e[2])
        frames.append(Frame(k, k / fps, u8, meas, f"jitter#{k}"))
    return JitterFlight(cam, frames, att, ref, {"sky": sky, "seed": seed, "jitter_deg": jitter_deg})


# ---------------------------------------------------------------------- bench
def _cpu_ms(fn: Callable[[], object], repeat: int) -> float:
    """Process CPU time per call (ms), all threads: a figure that a loaded machine disturbs less."""
    import time

    fn()
    t0 = time.process_time()
    for _ in range(repeat):
        fn()
    return (time.process_time() - t0) / repeat * 1e3


def _interleaved(fns: list[Callable[[], object]], repeat: int, rounds: int = 5) -> list[tuple[float, float]]:
    """(median wall ms, CPU ms) per call of each function, timed in alternating rounds of
    ``repeat / rounds`` calls so that a change of load on a shared machine falls on all alike."""
    import time

    per = max(1, repeat // rounds)
    walls: list[list[float]] = [[] for _ in fns]
    cpus = [0.0] * len(fns)
    for fn in fns:
        for _ in range(3):
            fn()
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            c0 = time.process_time()
            for _ in range(per):
                t0 = time.perf_counter()
                fn()
                walls[i].append(time.perf_counter() - t0)
            cpus[i] += time.process_time() - c0
    return [(float(np.median(w) * 1e3), c / (rounds * per) * 1e3) for w, c in zip(walls, cpus)]


def run(quick: bool) -> list[BenchRow]:
    """Per-frame time of each stabiliser (estimate + warp) on a jittered cloudy 1024x768 flight.

    ``ms_per_frame`` is the median wall time; the note adds the process CPU
    time per frame (all threads), which a machine shared with other jobs
    inflates less than the wall time. The rotation model's projection correlation
    (reduced frame, :mod:`saa.stabilise.prc_aligned`) has a baseline: the same method
    measuring the full frame (``prc_level = 0``: one full-frame warp per pass), timed in
    alternating rounds with it.
    """
    from ..stabilise import StabiliseConfig, Stabiliser

    fl = jitter_flight(16, seed=3, sky="cloudy", jitter_deg=0.0534, roll_jitter_deg=0.0267)
    rows = []
    repeat = 15 if quick else 90

    def stepper(cfg: StabiliseConfig) -> Callable[[], None]:
        st = Stabiliser(cfg, fl.camera)
        st.step(fl.frames[0])
        i = [1]

        def one() -> None:
            st.step(fl.frames[i[0]])
            i[0] = 1 + i[0] % (len(fl.frames) - 1)
        return one

    full = dict(prc_level=0)
    whole = "the full frame (prc_level 0)"
    for label, cfg, base, base_label in (
        ("prc rigid (translation) + warpAffine", StabiliseConfig(method="prc", model="rigid", prc_rotation=False),
         None, ""),
        ("prc rigid (translation + roll) + warpAffine", StabiliseConfig(method="prc", model="rigid"), None, ""),
        ("prc rotation (1/2 frame, pre-aligned, 2 passes) + warp", StabiliseConfig(method="prc"),
         StabiliseConfig(method="prc", **full), whole),
        ("flow rigid + warpAffine", StabiliseConfig(method="flow", model="rigid"), None, ""),
        ("flow rotation + warp", StabiliseConfig(method="flow"), None, ""),
        ("imu rotation + warp", StabiliseConfig(method="imu"), None, ""),
        ("auto (prc+imu, checked) + warp", StabiliseConfig(method="auto"), StabiliseConfig(method="auto", **full),
         whole),
        ("auto (flow+imu, checked) + warp", StabiliseConfig(method="auto", auto_image="flow"),
         StabiliseConfig(method="auto"), "auto with projection correlation (the default)"),
    ):
        fns = [stepper(cfg)] + ([stepper(base)] if base is not None else [])
        times = _interleaved(fns, repeat)
        (ms, cpu) = times[0]
        note = f"cpu {cpu:.2f} ms ({1e3 / cpu:.0f} fps) goal <= 2 ms"
        if base is not None:
            note += f"; baseline: {base_label}, cpu {times[1][1]:.2f} ms"
        rows.append(BenchRow("stabilise", label, ms, baseline_ms=times[1][0] if base is not None else float("nan"),
                             note=note))
    img = fl.frames[1].image
    M = np.array([[1.0, 0.001, 2.3], [-0.001, 1.0, 1.7]])

    def warp() -> None:
        cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    rows.append(BenchRow("stabilise", "warpAffine alone (bilinear, replicate)", time_ms(warp, repeat=repeat),
                         note=f"cpu {_cpu_ms(warp, repeat):.2f} ms"))
    H = np.array([[1.0, 0.001, 2.3], [-0.001, 1.0, 1.7], [2e-6, -1e-6, 1.0]])

    def warp_h() -> None:
        cv2.warpPerspective(img, H, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE)

    rows.append(BenchRow("stabilise", "warpPerspective alone (bilinear, replicate)", time_ms(warp_h, repeat=repeat),
                         note=f"cpu {_cpu_ms(warp_h, repeat):.2f} ms"))
    return rows


# ---------------------------------------------------------------------- residual study
@dataclass
class TruthSequence:
    """Frames with the true image motion between any two of them.

    ``true_h(k, j)`` is the 3x3 homography taking raw frame ``k`` pixels to raw
    frame ``j`` pixels for the sky background; ``attitude_h`` the same from the
    camera rotation alone (they differ by the simulator's cloud drift).
    """

    label: str
    camera: Camera
    frames: list[Frame]
    true_h: Callable[[int, int], NDArray[np.float64]]
    note: str = ""
    attitude_h: Callable[[int, int], NDArray[np.float64]] | None = None
    true_att: list[Attitude] | None = None

    def with_imu(self, noise_deg: float, bias_deg: float, seed: int) -> "TruthSequence":
        """The same frames with the IMU record replaced: true attitude + white noise + constant bias."""
        if self.true_att is None:
            raise ValueError("with_imu: the sequence has no true attitudes")
        rng = np.random.default_rng(seed + 7919)
        bias = math.radians(bias_deg) * rng.standard_normal(3)
        frames = []
        for f, a in zip(self.frames, self.true_att):
            e = math.radians(noise_deg) * rng.standard_normal(3) + bias
            frames.append(Frame(f.index, f.time_s, f.image, Attitude(a.roll + e[0], a.pitch + e[1], a.yaw + e[2]),
                                f.name))
        note = self.note.rsplit(", IMU", 1)[0] + f", IMU noise {noise_deg:g} deg"
        return dataclasses.replace(self, frames=frames, note=note)


def sim_sequence(sky: str, n_frames: int, seed: int, **overrides: Any) -> TruthSequence:
    """A sky-only flight of :mod:`saa.sim` with its true background motion.

    The truth is the simulator's own sky warp: raw frame ``k`` to frame ``j`` is
    ``K R_cn,j Rz(drift (t_j - t_k)) R_nc,k K^-1`` (camera rotation plus the slow
    cloud drift the simulator applies); ``overrides`` go to the scenario.
    """
    from ..sim import Simulator, make_scenario

    fps = 15.0
    scn = make_scenario("no-intruder", clouds=0.5 if sky == "cloudy" else 0.0,
                        duration_s=(n_frames - 0.5) / fps, fps=fps, **overrides)
    sim = Simulator(scn, seed=seed)
    frames: list[Frame] = []
    R: list[NDArray[np.float64]] = []
    regen0 = sim.sky.regenerations
    for frame, _ in sim.frames():
        frames.append(frame)
        R.append(sim.R_ned_from_cam.copy())
    if sim.sky.regenerations != regen0:
        raise RuntimeError("the simulated sky was rebuilt during the flight: no continuous truth")
    t = np.array([f.time_s for f in frames])
    K, Kinv, drift = sim.camera.K, np.linalg.inv(sim.camera.K), sim.sky.drift
    from ..core.geometry import rot_z

    def true_h(k: int, j: int) -> NDArray[np.float64]:
        return K @ R[j].T @ rot_z(drift * (t[j] - t[k])) @ R[k] @ Kinv

    def attitude_h(k: int, j: int) -> NDArray[np.float64]:
        return K @ R[j].T @ R[k] @ Kinv

    note = (f"saa.sim no-intruder, clouds {scn.clouds:g}, jitter {scn.jitter_px:g} px RMS, "
            f"cloud drift {scn.cloud_drift_dps:g} deg/s")
    note += f", IMU noise {scn.imu_noise_deg:g} deg (simulator)"
    true_att = [Attitude(row[5], row[6], row[7]) for row in sim.state_rows]
    return TruthSequence(sky, sim.camera, frames, true_h, note, attitude_h, true_att)


def builtin_sequence(sky: str, n_frames: int, seed: int, **kw: Any) -> TruthSequence:
    """The same from :func:`jitter_flight` (no simulator needed)."""
    fl = jitter_flight(n_frames, seed=seed, sky=sky, **kw)
    return TruthSequence(sky, fl.camera, fl.frames, fl.true_raw_to_frame, "built-in jitter_flight (no cloud drift)",
                         fl.true_raw_to_frame, list(fl.true_att))


def residuals(seq: TruthSequence, cfg: Any) -> dict[str, Any]:
    """Residual image motion of one stabiliser on one sequence.

    For frame ``k`` with reference ``r`` (the frame of the last re-base), the
    error at grid point ``p`` is ``e_k(p) = M_k p - H_true(k -> r) p``. Reported
    (pixels, RMS over an 8x8 grid and the frames after each reference):

    - ``rms``: after removing, per reference, the mean error field (a constant
      offset of the whole stabilised sequence is no motion; it comes from the
      noise of the reference attitude for the IMU);
    - ``abs``: without removing it;
    - ``floor``: ``rms`` of the best rigid (2x3) fit of the true homography,
      the limit of any affine correction (perspective of a wide lens);
    - ``rms_att``: ``rms`` against the camera rotation alone (``attitude_h``),
      where the sequence has it (NaN otherwise).
    """
    from collections import Counter

    from ..stabilise import Stabiliser
    from ..stabilise.base import grid_points, rigid_raw_to_ref
    from ..stabilise.flow import solve_rigid
    from ..stabilise.imu import apply_homography
    from ..core.types import Transform

    cam = seq.camera
    g = grid_points(cam.width, cam.height, 8)
    c = (cam.cx, cam.cy)
    st = Stabiliser(cfg, cam)
    epochs: list[list[NDArray[np.float64]]] = []
    epochs_att: list[list[NDArray[np.float64]]] = []
    floor: list[list[NDArray[np.float64]]] = []
    methods: Counter[str] = Counter()
    reasons: Counter[str] = Counter()
    ok = n = 0
    ref = 0
    import time as _time
    t_total = 0.0
    for k, f in enumerate(seq.frames):
        t0 = _time.perf_counter()
        _, tf = st.step(f)
        t_total += _time.perf_counter() - t0
        if k == 0 or tf.rebase is not None:
            ref = k
            epochs.append([])
            epochs_att.append([])
            floor.append([])
            continue
        n += 1
        ok += int(tf.ok)
        methods[tf.method if tf.ok else "failed"] += 1
        reasons[tf.reason.split(":")[0].split(" (")[0]] += 1
        q = apply_homography(seq.true_h(k, ref), g)
        epochs[-1].append(tf.to_ref(g) - q)
        if seq.attitude_h is not None:
            epochs_att[-1].append(tf.to_ref(g) - apply_homography(seq.attitude_h(k, ref), g))
        best = Transform(rigid_raw_to_ref(*solve_rigid(q, g, c), c))
        floor[-1].append(best.to_ref(g) - q)
    def demean(ep: list[list[NDArray[np.float64]]]) -> NDArray[np.float64]:
        es = [np.array(e) for e in ep if e]
        return np.concatenate([e - e.mean(axis=0, keepdims=True) for e in es]) if es else np.zeros((0, len(g), 2))

    errs = [np.array(e) for e in epochs if e]
    allerr = np.concatenate(errs) if errs else np.zeros((0, len(g), 2))
    demeaned = demean(epochs)

    def rms(E: NDArray[np.float64]) -> float:
        return float(np.sqrt(np.mean(np.sum(E ** 2, axis=-1)))) if E.size else float("nan")

    return {"rms_px": rms(demeaned), "abs_px": rms(allerr), "floor_px": rms(demean(floor)),
            "rms_att_px": rms(demean(epochs_att)),
            "ok_frac": ok / max(n, 1), "rebases": st.n_rebases, "methods": dict(methods),
            "reasons": dict(reasons), "warnings": st.warnings,
            "imu_state": st.monitor.state if st.monitor is not None else "",
            "ms_per_frame": 1e3 * t_total / max(len(seq.frames), 1)}


#: Goals from the issue (px): image methods on cloudy sky, inertial with a realistic IMU.
IMAGE_GOAL_PX, IMU_GOAL_PX = 0.3, 0.5
#: The better IMU of the study: a navigation-grade (fibre-optic gyro) INS like the chapter's iMAR FSAS.
FOG_IMU_DEG = 0.005


#: The issue's goal on a walking, rolling camera (px RMS over the whole frame, corners included).
WALK_GOAL_PX = 0.1


def _row(sky: str, label: str, seq: TruthSequence, method: str, judge: bool, **cfg: Any) -> dict[str, Any]:
    from ..stabilise import StabiliseConfig

    r = residuals(seq, StabiliseConfig(method=method, **cfg))
    goal, passed = "", None
    if judge == "walk":
        goal, passed = f"< {WALK_GOAL_PX:g} px", bool(r["rms_px"] < WALK_GOAL_PX)
    elif judge:
        chosen = r["methods"]
        share_imu = chosen.get("imu", 0) / max(1, sum(chosen.values()))
        if method in ("prc", "flow"):
            if sky == "cloudy":
                goal, passed = f"< {IMAGE_GOAL_PX:g} px", bool(r["rms_px"] < IMAGE_GOAL_PX)
            else:
                goal, passed = "reports failure", bool(r["ok_frac"] == 0.0)
        elif method == "imu":
            goal, passed = f"< {IMU_GOAL_PX:g} px", bool(r["rms_px"] < IMU_GOAL_PX)
        elif method == "auto" and sky == "blue":
            goal, passed = f"< {IMU_GOAL_PX:g} px, chooses imu", bool(r["rms_px"] < IMU_GOAL_PX and share_imu == 1.0)
    return {"sky": sky, "method": label, "goal": goal, "passed": passed, "note": seq.note, **r}


def residual_study(n_frames: int = 90, seed: int = 0, *, source: str = "sim") -> list[dict[str, Any]]:
    """The proof table: residual motion per method on cloudy and blue sky (see :func:`residuals`).

    Main flights: jitter only (the simulator's cloud drift set to zero, so the
    background moves exactly with the camera and the truth is unambiguous),
    with the simulator's IMU (0.02 deg noise) and with a navigation-grade one
    (:data:`FOG_IMU_DEG`) on the same frames. A last block repeats the cloudy
    flight with the simulator's default cloud drift (0.01 deg/s), unjudged: the
    image methods follow the clouds, the IMU the camera (see the ``vs att`` column).
    """
    rows: list[dict[str, Any]] = []
    fog = f"FOG {FOG_IMU_DEG:g}deg"
    for sky in ("cloudy", "blue"):
        if source == "sim":
            seq = sim_sequence(sky, n_frames, seed, cloud_drift_dps=0.0)
        else:
            seq = builtin_sequence(sky, n_frames, seed, jitter_deg=0.0534, roll_jitter_deg=0.0267)
        for method in ("none", "prc", "flow", "imu", "auto"):
            rows.append(_row(sky, method, seq, method, judge=True))
        if seq.true_att is not None:
            better = seq.with_imu(FOG_IMU_DEG, 0.1, seed)
            for method in ("imu", "auto"):
                rows.append(_row(sky, f"{method} ({fog})", better, method, judge=True))
    if source == "sim":
        seq = sim_sequence("cloudy", n_frames, seed).with_imu(FOG_IMU_DEG, 0.1, seed)
        for method in ("prc", "flow", "imu", "auto"):
            rows.append(_row("cloudy", f"{method} (drift, {fog})", seq, method, judge=False))
        rows += walk_study(n_frames, seed)
    return rows


def walk_sequence(n_frames: int, seed: int, *, fog: bool = True, **overrides: Any) -> TruthSequence:
    """The issue's flight: cloudy sky, a 2 px/frame random walk of pitch and yaw plus 0.6 deg of roll at
    0.3 Hz, no cloud drift; with ``fog`` the IMU record is replaced by a navigation-grade one
    (:data:`FOG_IMU_DEG`), else the simulator's IMU model (and its fault) records it."""
    kw: dict[str, Any] = {"cloud_drift_dps": 0.0, "jitter_walk_px": 2.0, "roll_osc_deg": 0.6, "roll_osc_hz": 0.3}
    kw.update(overrides)
    seq = sim_sequence("cloudy", n_frames, seed, **kw)
    if fog:
        seq = seq.with_imu(FOG_IMU_DEG, 0.1, seed)
    seq.note = seq.note.replace("cloud drift", "walk 2 px/frame + 0.6 deg roll, cloud drift")
    return seq


def walk_study(n_frames: int, seed: int) -> list[dict[str, Any]]:
    """Rows "walk": each method under the rotation model (judged against :data:`WALK_GOAL_PX`;
    ``auto`` with each image method), under the rigid 2x3 model (unjudged: what the perspective
    of the lens costs it) and projection correlation on the full frame (``prc_level = 0``,
    unjudged: what the reduction costs)."""
    seq = walk_sequence(n_frames, seed)
    rows = [_row("walk", m, seq, m, judge="walk") for m in ("prc", "flow", "imu", "auto")]
    rows.append(_row("walk", "auto (flow)", seq, "auto", judge="walk", auto_image="flow"))
    rows += [_row("walk", f"{m} (rigid)", seq, m, judge=False, model="rigid") for m in ("prc", "flow", "imu")]
    # projection correlation on the full frame (prc_level 0), against which the reduced frame is judged
    rows += [_row("walk", f"{m} (full frame)", seq, m, judge=False, prc_level=0) for m in ("prc", "auto")]
    return rows


#: Words the warning about each fault must hold to name it (``None``: no warning at all).
FAULT_WORDS = {"none": None, "sign-roll": "roll reversed", "sign-roll-pitch": "roll and pitch reversed",
               "mount-90": "about yaw", "boresight-2": "boresight", "offset-0.08": "time offset",
               "bias": "bias", "dropout": "dropped values", "frozen": "frozen values"}

#: IMU faults of the fault study (``saa stabilisation --faults``; "" is the sound IMU).
FAULTS = tuple("" if k == "none" else k for k in FAULT_WORDS)


def fault_study(n_frames: int = 120, seed: int = 0, *, auto_image: str | None = None) -> list[dict[str, Any]]:
    """Each IMU fault on the walk flight (cloudy, with the simulator's IMU model plus the fault):
    the warning ``auto`` gives (checking with ``auto_image``, None: the default), the IMU state,
    how often the image estimate was used, the residual."""
    from ..stabilise import StabiliseConfig

    cfg = StabiliseConfig(method="auto") if auto_image is None else StabiliseConfig(method="auto", auto_image=auto_image)
    out = []
    for fault in FAULTS:
        seq = walk_sequence(n_frames, seed, fog=False, imu_fault=fault, imu_noise_deg=FOG_IMU_DEG)
        r = residuals(seq, cfg)
        image = sum(v for k, v in r["reasons"].items() if not k.startswith("featureless"))
        out.append({"fault": fault or "none", "state": r["imu_state"], "warnings": r["warnings"],
                    "rms_px": r["rms_px"], "methods": r["methods"], "reasons": r["reasons"],
                    "frames": len(seq.frames), "image_frames": image})
    return out


def fault_named(row: dict[str, Any]) -> bool:
    """Whether a fault-study row's warnings name its fault (and a sound IMU gets none)."""
    words = FAULT_WORDS[row["fault"]]
    return not row["warnings"] if words is None else any(words in w for w in row["warnings"])


def format_fault_summary(by_seed: dict[int, list[dict[str, Any]]]) -> str:
    """The fault study over several seeds: per fault, on how many the warning named it, and the residual."""
    seeds = sorted(by_seed)
    lines = [f"{'fault':<16} {'named':>7} {'rms px median':>14} {'max':>7}", "-" * 48]
    for i, fault in enumerate(r["fault"] for r in by_seed[seeds[0]]):
        rows = [by_seed[s][i] for s in seeds]
        rms = np.array([r["rms_px"] for r in rows])
        k = sum(fault_named(r) for r in rows)
        lines.append(f"{fault:<16} {f'{k}/{len(rows)}':>7} {np.median(rms):14.3f} {rms.max():7.3f}")
    return "\n".join(lines)


def format_fault_table(rows: list[dict[str, Any]]) -> str:
    """The fault study as text: one line per fault, its warning below."""
    lines = [f"{'fault':<16} {'imu state':<11} {'rms px':>7}  chosen", "-" * 90]
    for r in rows:
        chosen = ", ".join(f"{k} {v}" for k, v in sorted(r["methods"].items(), key=lambda kv: -kv[1]))
        lines.append(f"{r['fault']:<16} {r['state']:<11} {r['rms_px']:7.3f}  {chosen}")
        for w in r["warnings"] or ["(no warning)"]:
            lines.append(f"{'':<16} {w}")
    return "\n".join(lines)


def format_residual_table(rows: list[dict[str, Any]]) -> str:
    """The study as a fixed-width table."""
    head = (f"{'sky':<7} {'method':<28} {'rms px':>7} {'abs px':>7} {'vs att':>7} {'floor':>6} {'ok':>5} "
            f"{'rebase':>6} {'ms':>6}  {'chosen':<22} {'goal':<24} pass")
    lines = [head, "-" * len(head)]
    for r in rows:
        chosen = ", ".join(f"{k} {v}" for k, v in sorted(r["methods"].items(), key=lambda kv: -kv[1]))
        p = "" if r["passed"] is None else ("yes" if r["passed"] else "NO")
        lines.append(f"{r['sky']:<7} {r['method']:<28} {r['rms_px']:7.3f} {r['abs_px']:7.3f} {r['rms_att_px']:7.3f} "
                     f"{r['floor_px']:6.3f} "
                     f"{r['ok_frac']:5.2f} {r['rebases']:6d} {r['ms_per_frame']:6.2f}  {chosen:<22} "
                     f"{r['goal']:<24} {p}")
    return "\n".join(lines)
