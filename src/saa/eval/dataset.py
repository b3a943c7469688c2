"""Scoring detections against boxed truth (the Halmstad clips) and summarising a dataset run.

Definitions used throughout (the docs state them beside every table):

* **Match rule.** A detection at ``(u, v)`` matches a labelled object with box centre
  ``(cx, cy)`` and size ``w x h`` when it lies inside the box enlarged by ``margin_px`` on
  every side, ``|u - cx| <= w/2 + margin`` and ``|v - cy| <= h/2 + margin``, or within
  ``gate_px`` of the centre, ``hypot(u - cx, v - cy) <= gate``. The boxes of this dataset
  are loose (a few-pixel target in a 14-31 px box), so the box, not its area, is the test.
* **Detection probability** ``Pd``: over labelled (frame, object) pairs after the warm-up
  (frames with ``time_s >= warmup_s``), the fraction with at least one matching detection.
* **False detection**: a detection after the warm-up that matches no object of its frame.
  ``fd_per_min`` counts them per minute of evaluated video (every false detection on every
  frame counts).
* **False alarm event**: false detections chained in space and time (within ``gate_px``
  of the previous one, with gaps of at most ``event_gap_frames``) count as one event;
  ``fa_per_min`` is events per minute. An event lasting ``>= sustained_s`` is *sustained*.
* **Scene events** (``fa_per_min_scene``): the same chaining, but of the false detections'
  positions in *scene* coordinates, the stabiliser's first reference of the clip (each
  frame's raw -> reference map composed with the inverses of the re-basings since:
  ``s = R_1^-1 ... R_m^-1 M_k p``). A static object that a panning camera sweeps across
  the image at 15-40 px per frame is one event there, where the image chain breaks it
  into several; a moving one is split as in the image. Closer to the literature's count of
  unique false tracks (``LITERATURE.md``: HFAR, false tracks per hour) than the image
  chain, and never higher than it by more than the chains the stabiliser breaks.
* **Declaration delay**: time from the first labelled frame of a clip to the first frame
  with a detection matching an object (NaN when never declared).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import InputError
from ..io.flight import Truth
from ..io.halmstad import is_label_csv, labels_for_video, read_labels
from ..core.types import Detections, affine_points, as_homography
from ..core.validate import check_range

if TYPE_CHECKING:  # pragma: no cover
    from ..enhance.conditioning import ArtefactConfig
    from ..pipeline.config import PipelineConfig
    from ..core.frame import Frame
    from ..io.halmstad import Clip


def load_truth(path: str | Path, *, fps: float = 30.0) -> Truth:
    """Truth from a flight folder / ``truth.csv``, a Halmstad label CSV or a Halmstad clip.

    Parameters
    ----------
    path : str or Path
        A flight folder or ``truth.csv`` (read by :meth:`Truth.read`); a Halmstad
        ``<seq>_LABELS.csv`` (recognised by its header; box centres, ``box_w``/``box_h``
        in ``extra``); or a Halmstad ``.mp4`` whose label file sits in the dataset layout.
    fps : float
        Frame rate for Halmstad labels (``time_s = frame / fps``).
    """
    p = Path(path)
    if p.suffix.lower() == ".mp4":
        lab = labels_for_video(p)
        if lab is None:
            raise InputError(f"{p}: no label CSV found in the dataset layout (labels_csv/<sensor>/)")
        return read_labels(lab, fps=fps)
    if is_label_csv(p):
        return read_labels(p, fps=fps)
    return Truth.read(p)


@dataclass(frozen=True)
class BoxMatchConfig:
    """Box-aware match rule and the event definitions (see the module docstring)."""

    margin_px: float = 8.0
    gate_px: float = 15.0
    warmup_s: float = 1.0
    event_gap_frames: int = 5
    sustained_s: float = 1.0

    def __post_init__(self) -> None:
        check_range("margin_px", self.margin_px, 0.0, 1e4)
        check_range("gate_px", self.gate_px, 0.0, 1e4)
        check_range("warmup_s", self.warmup_s, 0.0, 1e4)
        check_range("event_gap_frames", self.event_gap_frames, 0, 10_000, integer=True)
        check_range("sustained_s", self.sustained_s, 0.0, 1e4)


def match_boxes(
    det_xy: ArrayLike,
    box_cxcywh: ArrayLike,
    *,
    margin_px: float = 8.0,
    gate_px: float = 15.0,
) -> NDArray[np.bool_]:
    """Which detections match which boxes: ``(M boxes, N detections)`` bool.

    Parameters
    ----------
    det_xy : (N, 2) float
        Detections (x, y), 0-based pixels.
    box_cxcywh : (M, 4) float
        Box centre and size (cx, cy, w, h); a NaN size means "centre only" (gate test).
    margin_px, gate_px : float
        Enlargement of the box on every side, and radius around the centre.

    Notes
    -----
    ``match[m, n] = (|u_n - cx_m| <= w_m/2 + margin and |v_n - cy_m| <= h_m/2 + margin)
    or (u_n - cx_m)^2 + (v_n - cy_m)^2 <= gate^2``.

    Examples
    --------
    >>> match_boxes([[10, 10], [30, 10]], [[12, 10, 4, 4]], margin_px=1, gate_px=0).tolist()
    [[True, False]]
    """
    d = np.asarray(det_xy, dtype=float).reshape(-1, 2)
    b = np.asarray(box_cxcywh, dtype=float).reshape(-1, 4)
    dx = np.abs(d[None, :, 0] - b[:, None, 0])
    dy = np.abs(d[None, :, 1] - b[:, None, 1])
    hw = np.nan_to_num(b[:, 2:3] / 2.0, nan=-np.inf)
    hh = np.nan_to_num(b[:, 3:4] / 2.0, nan=-np.inf)
    in_box = (dx <= hw + margin_px) & (dy <= hh + margin_px)
    in_gate = dx * dx + dy * dy <= gate_px * gate_px
    return in_box | in_gate


@dataclass(frozen=True)
class ClipScore:
    """Counts for one clip; sums over clips give the dataset table (see :func:`summarise`)."""

    name: str
    sensor: str = ""
    cls: str = ""
    n_frames: int = 0
    eval_frames: int = 0
    eval_s: float = 0.0
    truth_pairs: int = 0
    detected_pairs: int = 0
    false_detections: int = 0
    fa_events: int = 0
    sustained_events: int = 0
    declaration_delay_s: float = math.nan
    fa_events_scene: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def pd(self) -> float:
        return self.detected_pairs / self.truth_pairs if self.truth_pairs else math.nan

    def as_row(self) -> dict[str, object]:
        row = {k: v for k, v in asdict(self).items() if k != "extra"}
        row["pd"] = self.pd
        row.update(self.extra)
        return row


def _boxes(truth: Truth) -> NDArray[np.float64]:
    w = truth.extra.get("box_w", np.full(len(truth), np.nan))
    h = truth.extra.get("box_h", np.full(len(truth), np.nan))
    return np.column_stack([truth.x, truth.y, w, h]) if len(truth) else np.zeros((0, 4))


def false_alarm_events(
    frames: ArrayLike, xy: ArrayLike, *, gate_px: float, gap_frames: int
) -> list[tuple[int, int, float, float]]:
    """Chain false detections into events: ``[(first_frame, last_frame, x, y), ...]``.

    A false detection joins the live event whose last position is nearest and within
    ``gate_px`` and whose last frame is at most ``gap_frames + 1`` frames before; otherwise
    it starts a new event. Events are returned in order of their first frame.

    Examples
    --------
    >>> false_alarm_events([0, 1, 2, 9, 2], [[0, 0], [1, 0], [2, 0], [3, 0], [50, 50]],
    ...                    gate_px=5, gap_frames=2)
    [(0, 2, 2.0, 0.0), (2, 2, 50.0, 50.0), (9, 9, 3.0, 0.0)]
    """
    f = np.asarray(frames, dtype=np.int64).reshape(-1)
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    order = np.argsort(f, kind="stable")
    live: list[list[float]] = []  # [first, last, x, y]
    done: list[list[float]] = []
    for i in order:
        fi, (x, y) = int(f[i]), p[i]
        still = []
        for ev in live:
            (still if fi - ev[1] <= gap_frames + 1 else done).append(ev)
        live = still
        best, best_d = None, gate_px
        for ev in live:
            dist = math.hypot(ev[2] - x, ev[3] - y)
            if dist <= best_d and ev[1] < fi:
                best, best_d = ev, dist
        if best is None:
            live.append([fi, fi, float(x), float(y)])
        else:
            best[1], best[2], best[3] = fi, float(x), float(y)
    done.extend(live)
    done.sort(key=lambda e: (e[0], e[1]))
    return [(int(a), int(b), x, y) for a, b, x, y in done]


def score_clip(
    det_frame: ArrayLike,
    det_xy: ArrayLike,
    truth: Truth,
    *,
    n_frames: int,
    fps: float,
    cfg: BoxMatchConfig = BoxMatchConfig(),
    name: str = "",
    sensor: str = "",
    cls: str = "",
    extra: dict[str, Any] | None = None,
    det_scene: ArrayLike | None = None,
) -> ClipScore:
    """Score one clip's detections against its boxes (definitions in the module docstring).

    Parameters
    ----------
    det_frame : (K,) int
        Frame index of each detection.
    det_xy : (K, 2) float
        Detection positions in raw-frame pixels.
    truth : Truth
        Labelled objects (``extra`` may carry ``box_w``, ``box_h``; without them the gate
        alone decides).
    n_frames : int
        Frames in the clip (frames without a label still count for false alarms).
    fps : float
        Frame rate; the warm-up is the first ``round(warmup_s * fps)`` frames.
    det_scene : (K, 2) float, optional
        The detections' scene positions (module docstring); with them the false
        detections are also chained there (``fa_events_scene``).
    """
    if n_frames < 0 or not (fps > 0):
        raise ValueError("score_clip: n_frames must be >= 0 and fps > 0")
    df = np.asarray(det_frame, dtype=np.int64).reshape(-1)
    dxy = np.asarray(det_xy, dtype=float).reshape(-1, 2)
    if len(df) != len(dxy):
        raise ValueError("score_clip: det_frame and det_xy must have the same length")
    dsc = None if det_scene is None else np.asarray(det_scene, dtype=float).reshape(-1, 2)
    if dsc is not None and len(dsc) != len(dxy):
        raise ValueError("score_clip: det_scene and det_xy must have the same length")
    boxes = _boxes(truth)
    warm = int(round(cfg.warmup_s * fps))
    first_lab = int(truth.frame.min()) if len(truth) else -1
    det_sorted = np.argsort(df, kind="stable")
    df_s, dxy_s = df[det_sorted], dxy[det_sorted]
    t_sorted = np.argsort(truth.frame, kind="stable")
    tf_s, boxes_s = truth.frame[t_sorted], boxes[t_sorted]
    truth_pairs = detected = 0
    first_hit = -1
    false_mask = np.zeros(len(df_s), bool)
    for k in np.unique(np.r_[df_s, tf_s]):
        d0, d1 = np.searchsorted(df_s, k), np.searchsorted(df_s, k, side="right")
        t0, t1 = np.searchsorted(tf_s, k), np.searchsorted(tf_s, k, side="right")
        m = match_boxes(dxy_s[d0:d1], boxes_s[t0:t1], margin_px=cfg.margin_px, gate_px=cfg.gate_px)
        hit_obj = m.any(axis=1)
        if hit_obj.any() and first_hit < 0:
            first_hit = int(k)
        if k < warm or k >= n_frames:
            continue
        truth_pairs += t1 - t0
        detected += int(hit_obj.sum())
        false_mask[d0:d1] = ~m.any(axis=0)
    ok = false_mask & (df_s >= warm) & (df_s < n_frames)
    events = false_alarm_events(df_s[ok], dxy_s[ok], gate_px=cfg.gate_px, gap_frames=cfg.event_gap_frames)
    n_scene = None if dsc is None else len(false_alarm_events(df_s[ok], dsc[det_sorted][ok], gate_px=cfg.gate_px,
                                                              gap_frames=cfg.event_gap_frames))
    sus = sum(1 for a, b, _, _ in events if (b - a + 1) >= cfg.sustained_s * fps)
    eval_frames = max(0, n_frames - warm)
    delay = (first_hit - first_lab) / fps if first_hit >= 0 and first_lab >= 0 else math.nan
    return ClipScore(name, sensor, cls, int(n_frames), eval_frames, eval_frames / fps, int(truth_pairs),
                     int(detected), int(ok.sum()), len(events), int(sus), float(delay), n_scene, dict(extra or {}))


SUMMARY_COLUMNS = ("sensor", "cls", "clips", "eval_min", "pd", "fd_per_min", "fa_per_min", "fa_per_min_scene",
                   "sustained", "clips_pd_ge_goal", "delay_median_s", "never_declared")


def summarise(scores: Iterable[ClipScore], *, keys: Sequence[str] = ("sensor", "cls"),
              goals: dict[str, float] | None = None) -> list[dict[str, object]]:
    """Pool clip scores by ``keys`` (sums of counts, not means of ratios), plus an 'ALL' row.

    ``clips_pd_ge_goal`` counts clips whose own Pd reaches ``goals[cls]`` (default 0.9).
    """
    goals = goals or {}
    groups: dict[tuple[str, ...], list[ClipScore]] = {}
    sc = list(scores)
    for s in sc:
        groups.setdefault(tuple(str(getattr(s, k)) for k in keys), []).append(s)
    for sensor in sorted({s.sensor for s in sc}):
        groups[(sensor,) + ("ALL",) * (len(keys) - 1)] = [s for s in sc if s.sensor == sensor]
    rows = []
    for key, g in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1:] == ("ALL",) * (len(keys) - 1), kv[0])):
        tp = sum(s.truth_pairs for s in g)
        minutes = sum(s.eval_s for s in g) / 60.0
        delays = np.array([s.declaration_delay_s for s in g], float)
        fin = delays[np.isfinite(delays)]
        row: dict[str, object] = dict(zip(keys, key))
        row.update({
            "clips": len(g),
            "eval_min": minutes,
            "pd": sum(s.detected_pairs for s in g) / tp if tp else math.nan,
            "fd_per_min": sum(s.false_detections for s in g) / minutes if minutes else math.nan,
            "fa_per_min": sum(s.fa_events for s in g) / minutes if minutes else math.nan,
            "fa_per_min_scene": (sum(s.fa_events_scene for s in g) / minutes  # type: ignore[misc]
                                 if minutes and all(s.fa_events_scene is not None for s in g) else math.nan),
            "sustained": sum(s.sustained_events for s in g),
            "clips_pd_ge_goal": sum(1 for s in g if s.truth_pairs and s.pd >= goals.get(s.cls, 0.9)),
            "delay_median_s": float(np.median(fin)) if len(fin) else math.nan,
            "never_declared": int(np.sum(~np.isfinite(delays))),
        })
        rows.append(row)
    return rows


def markdown_table(rows: Sequence[dict[str, object]], columns: Sequence[str]) -> str:
    """A GitHub markdown table; floats with 3 significant figures, Pd as a percentage."""
    def fmt(c: str, v: object) -> str:
        if v is None:
            return "-"
        if isinstance(v, float):
            if math.isnan(v):
                return "-"
            if c == "pd" or c.startswith("Pd "):
                return f"{100 * v:.1f}%"
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(c, r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


SECTION = "## Real footage (Halmstad)"


def write_docs_section(path: str | Path, body: str) -> None:
    """Put ``SECTION`` + ``body`` at the end of ``path``, replacing an earlier copy of it.

    Only the text from the section heading to the next ``## `` heading (or the end) is
    replaced; the rest of the file is kept byte for byte. Written atomically.
    """
    from ..io.atomic import AtomicFile

    p = Path(path)
    text = p.read_text(encoding="utf-8") if p.is_file() else "# Evaluation\n"
    start = text.find("\n" + SECTION + "\n")
    if start >= 0:
        nxt = text.find("\n## ", start + len(SECTION) + 2)
        tail = text[nxt:] if nxt >= 0 else ""
        text = text[:start].rstrip("\n") + tail
    text = text.rstrip("\n") + "\n\n" + SECTION + "\n\n" + body.strip("\n") + "\n"
    p.parent.mkdir(parents=True, exist_ok=True)
    with AtomicFile(p, "w", newline=None) as fh:
        fh.write(text)


# ---------------------------------------------------------------------------------------------
# Running the pipeline over a folder of clips


@dataclass
class ClipRun:
    """One clip through the pipeline: its score plus what the examples and CSVs need."""

    score: ClipScore
    det_frame: NDArray[np.int64]
    det_xy: NDArray[np.float64]
    det_scene: NDArray[np.float64]
    det_score: NDArray[np.float64]
    det_false: NDArray[np.bool_]
    det_terrain: NDArray[np.bool_]
    decoded_frames: int
    ms_per_frame: float


def scale_truth(truth: Truth, sx: float, sy: float) -> Truth:
    """``truth``'s boxes in the image resized by ``(sx, sy)``: 0-based pixel centres map as
    ``u' = (u + 1/2) sx - 1/2`` (OpenCV's resize), box sizes as ``w' = sx w``, ``h' = sy h``.

    Examples
    --------
    >>> t = Truth(np.array([0]), np.array([0.0]), np.array([1]), np.array([9.5]), np.array([3.5]),
    ...           np.array([np.nan]), {"box_w": np.array([8.0]), "box_h": np.array([4.0])})
    >>> h = scale_truth(t, 0.5, 0.5)
    >>> h.x.tolist(), h.y.tolist(), h.extra["box_w"].tolist(), h.extra["box_h"].tolist()
    ([4.5], [1.5], [4.0], [2.0])
    """
    extra = dict(truth.extra)
    if "box_w" in extra:
        extra["box_w"] = extra["box_w"] * sx
    if "box_h" in extra:
        extra["box_h"] = extra["box_h"] * sy
    return replace(truth, x=(truth.x + 0.5) * sx - 0.5, y=(truth.y + 0.5) * sy - 0.5, extra=extra)


def _resized_size(w: int, h: int, scale: float) -> tuple[int, int]:
    """The frame size at ``scale`` (at least 1 x 1)."""
    return max(1, int(round(w * scale))), max(1, int(round(h * scale)))


def _clip_frames(source: Any, scale: float) -> Iterator["Frame"]:
    """The source's frames, resized by ``scale`` (``cv2.INTER_AREA``) unless it is 1."""
    import cv2

    for frame in source:
        if scale != 1.0:
            h, w = frame.image.shape
            frame = replace(frame, image=cv2.resize(frame.image, _resized_size(w, h, scale),
                                                    interpolation=cv2.INTER_AREA))
        yield frame


def _clip_truth(clip: "Clip", scale: float, size: tuple[int, int]) -> Truth:
    """The clip's labels, scaled to its frames (decoded ``size`` = (W, H)) at ``scale``."""
    truth = read_labels(clip.labels, fps=clip.fps)
    if scale == 1.0:
        return truth
    w, h = _resized_size(*size, scale)
    return scale_truth(truth, w / size[0], h / size[1])


def run_clip(clip: "Clip", cfg: "PipelineConfig", *, artefacts: "ArtefactConfig | None" = None,
             match: BoxMatchConfig = BoxMatchConfig(), max_frames: int | None = None,
             declare: str = "detections", scale: float = 1.0) -> ClipRun:
    """Run one Halmstad clip through :class:`saa.pipeline.pipeline.Pipeline` (detection only) and score it.

    ``artefacts`` (optional) swaps the pipeline's enhancer for
    :class:`saa.enhance.conditioning.ConditionedEnhancer` (grid-phase normalisation, polarity).
    A detection is flagged *terrain* when it lies at or below the sky mask's boundary
    (the mask is computed even when detections below the horizon are allowed). Its scene
    position (module docstring) is its reference position mapped back through the
    re-basings of the stabiliser's reference since the first frame.
    ``declare="tracks"`` scores the confirmed tracks of the tracker instead of the
    detector's per-frame detections (score: the track's last detection score).
    ``scale`` (0 < s <= 1) runs the clip resized by ``s`` (``cv2.INTER_AREA``) and scores it
    against boxes scaled alike (:func:`scale_truth`); positions are then in resized pixels.
    Targets become smaller and, when unresolved, fainter, as at a longer range: a proxy for
    more distant footage, not a substitute (the scene's structures shrink as well).
    """
    if not (0.0 < scale <= 1.0):
        raise ValueError(f"scale must be in (0, 1], got {scale!r}")
    from ..enhance.conditioning import ConditionedEnhancer
    from ..io.source import open_source
    from ..pipeline.pipeline import Pipeline
    from ..pipeline.stages import Stages

    if declare not in ("detections", "tracks"):
        raise ValueError(f"declare must be 'detections' or 'tracks', got {declare!r}")
    cfg = cfg.replace(track_enabled=declare == "tracks", avoid_enabled=False, candidates_k=0)
    src = open_source(clip.video)
    w, h = _resized_size(*src.frame_size(), scale)
    pipe = Pipeline(cfg, cfg.camera_for(None, w, h), stages=Stages(
        enhancer=None if artefacts is None else ConditionedEnhancer(cfg.enhance, artefacts)))
    truth = _clip_truth(clip, scale, src.frame_size())
    det_frame, det_xy, det_score, det_terrain, det_scene, n, ms = _declarations(
        pipe, _clip_frames(src, scale), max_frames, declare)
    n_frames = n if max_frames is not None else max(n, clip.n_frames)
    score = score_clip(det_frame, det_xy, truth, n_frames=n_frames, fps=clip.fps, cfg=match,
                       name=clip.sequence, sensor=clip.sensor, cls=clip.cls, det_scene=det_scene)
    false = _false_flags(det_frame, det_xy, truth, match)
    warm = int(round(match.warmup_s * clip.fps))
    tf = false & det_terrain & (det_frame >= warm)
    t_events = false_alarm_events(det_frame[tf], det_xy[tf], gate_px=match.gate_px, gap_frames=match.event_gap_frames)
    t_sus = sum(1 for a, b, _, _ in t_events if (b - a + 1) >= match.sustained_s * clip.fps)
    extra = {"terrain_fd": float(tf.sum()), "terrain_sustained": float(t_sus), "decoded_frames": float(n),
             "ms_per_frame": ms, "distance_bin": clip.distance_bin}
    score = ClipScore(**{**asdict(score), "extra": extra})
    return ClipRun(score, det_frame, det_xy, det_scene, det_score, false, det_terrain, n, ms)


def _declarations(pipe: Any, frames: Iterable[Any], max_frames: int | None, declare: str
                  ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_],
                             NDArray[np.float64], int, float]:
    """Run ``frames`` through ``pipe``: ``(frame, xy, score, terrain, scene, n, ms)`` of its
    declarations (detections, or confirmed tracks with ``declare="tracks"``), the frames run
    and the wall-clock milliseconds per frame (:func:`run_clip`)."""
    import time

    fr: list[int] = []
    xy: list[NDArray[np.float64]] = []
    sc: list[NDArray[np.float64]] = []
    terr: list[NDArray[np.bool_]] = []
    scene: list[NDArray[np.float64]] = []
    to_scene = np.eye(3)                       # current reference -> the clip's first reference
    n = 0
    t0 = time.perf_counter()
    for frame in frames:
        if max_frames is not None and n >= max_frames:
            break
        r = pipe.step(frame)
        n += 1
        if r.transform.rebase is not None:
            to_scene = to_scene @ np.linalg.inv(as_homography(r.transform.rebase))
        d = r.detections
        if declare == "tracks":
            conf = [t for t in r.tracks if t.status == "confirmed"]
            d = Detections(np.array([t.xy for t in conf]).reshape(-1, 2),
                           np.array([t.score for t in conf], float), r.statistic)
        if len(d):
            fr.extend([r.index] * len(d))
            xy.append(d.xy)
            sc.append(d.score)
            ref = r.transform.to_ref(d.xy)
            scene.append(affine_points(to_scene, ref))
            b = pipe.skymasker.boundary_px
            if b is None:
                terr.append(np.zeros(len(d), bool))
            else:
                # boundary in reference coordinates; detections mapped to raw: use the reference position
                col = np.clip(np.round(ref[:, 0]).astype(int), 0, len(b) - 1)
                terr.append(ref[:, 1] >= b[col] - pipe.skymasker.cfg.margin_px)
    ms = (time.perf_counter() - t0) * 1e3 / max(n, 1)
    return (np.asarray(fr, np.int64), np.vstack(xy) if xy else np.zeros((0, 2)),
            np.concatenate(sc) if sc else np.zeros(0), np.concatenate(terr) if terr else np.zeros(0, bool),
            np.vstack(scene) if scene else np.zeros((0, 2)), n, ms)


def _false_flags(det_frame: NDArray[np.int64], det_xy: NDArray[np.float64], truth: Truth,
                 cfg: BoxMatchConfig) -> NDArray[np.bool_]:
    """Per detection: matches no object of its frame (all frames, warm-up included)."""
    out = np.ones(len(det_frame), bool)
    boxes = _boxes(truth)
    for k in np.unique(det_frame):
        sel = det_frame == k
        m = match_boxes(det_xy[sel], boxes[truth.frame == k], margin_px=cfg.margin_px, gate_px=cfg.gate_px)
        out[sel] = ~m.any(axis=0)
    return out


def write_examples(runs: Sequence[ClipRun], clips: Sequence["Clip"], out: str | Path, *, n: int = 6,
                   match: BoxMatchConfig = BoxMatchConfig(), scale: float = 1.0) -> list[Path]:
    """PNG frames of failures: the ``n`` clips with the lowest Pd (a missed frame) and the
    ``n`` with the longest false-alarm event (its middle frame), at the ``scale`` the runs had.

    Drawn: the labelled box enlarged by the margin (green), hits (green dots), false
    detections (red circles), the sky-mask boundary (yellow).
    """
    import cv2

    from ..io.source import open_source
    from ..enhance.skymask import SkyMasker

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    by_name = {c.sequence: c for c in clips}
    picks: list[tuple[str, int, str]] = []
    scored = [r for r in runs if r.score.truth_pairs]
    for r in sorted(scored, key=lambda r: r.score.pd)[:n]:
        c = by_name[r.score.name]
        truth = read_labels(c.labels)                            # frame numbers only: no scaling
        warm = int(round(match.warmup_s * c.fps))
        hit = set(r.det_frame[~r.det_false].tolist())
        missed = [int(f) for f in np.unique(truth.frame) if warm <= f < r.decoded_frames and f not in hit]
        if missed:
            picks.append((r.score.name, missed[len(missed) // 2], "miss"))
    longest = []
    for r in runs:
        ok = r.det_false & (r.det_frame >= int(round(match.warmup_s * 30)))
        ev = false_alarm_events(r.det_frame[ok], r.det_xy[ok], gate_px=match.gate_px, gap_frames=match.event_gap_frames)
        if ev:
            a, b, _, _ = max(ev, key=lambda e: e[1] - e[0])
            longest.append((b - a, r.score.name, (a + b) // 2))
    for _, name, f in sorted(longest, reverse=True)[:n]:
        picks.append((name, f, "false-alarm"))
    written = []
    for name, f, kind in picks:
        clip = by_name[name]
        run = next(r for r in runs if r.score.name == name)
        src = open_source(clip.video)
        truth = _clip_truth(clip, scale, src.frame_size())
        sm = SkyMasker()
        img = None
        for frame in _clip_frames(src, scale):
            sm.step(frame.image)
            if frame.index == f:
                img = frame.image
                break
        if img is None:
            continue
        vis = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if sm.boundary_px is not None:
            b = sm.boundary_px - sm.cfg.margin_px
            pts = np.column_stack([np.arange(len(b)), np.clip(b, 0, img.shape[0] - 1)]).astype(np.int32)
            cv2.polylines(vis, [pts], False, (0, 220, 255), 1)
        sel = truth.frame == f
        for cx, cy, w, h in _boxes(truth.select(sel)):
            m = match.margin_px
            cv2.rectangle(vis, (int(cx - w / 2 - m), int(cy - h / 2 - m)), (int(cx + w / 2 + m), int(cy + h / 2 + m)),
                          (0, 200, 0), 1)
        d = run.det_frame == f
        for (x, y), fa in zip(run.det_xy[d], run.det_false[d]):
            if fa:
                cv2.circle(vis, (int(round(x)), int(round(y))), 7, (0, 0, 255), 2)
            else:
                cv2.circle(vis, (int(round(x)), int(round(y))), 2, (0, 255, 0), -1)
        cv2.putText(vis, f"{name} frame {f} ({kind})", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
        p = out / f"{name}_{f:04d}_{kind}.png"
        ok, buf = cv2.imencode(".png", vis)
        if ok:
            from ..io.atomic import AtomicFile

            with AtomicFile(p, "wb", newline=None) as fh:
                fh.write(buf.tobytes())
            written.append(p)
    return written
