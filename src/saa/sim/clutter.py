"""Synthetic clips with the clutter of real scenes, in the Halmstad layout (``saa train synth``).

Each clip (:func:`render_clip`, seeded) is a fixed camera's view of a sky, ``W x H`` grey
levels, with what the real clips hold besides the targets:

* sky: ``L(y) = L_top + (L_hor - L_top) (y / H)^1.5``, plus a slight horizontal slope;
* broken cumulus at coverage ``c`` (0-0.7): value noise ``n`` (three octaves of seeded
  grids, bicubic up-sampling), opacity ``alpha = smoothstep((n - q_{1-c}) / w + 1/2)``, lit
  tops brighter than the sky and shaded bases darker, drifting ``0.05-0.4`` px per frame;
* a skyline (trees: unions of discs; buildings: rectangles; masts: 1-2 px poles with a
  lamp head; wires: a catenary ``y = y0 - a (cosh((x - x0) / a) - 1)``, image rows down), dark against the sky;
* sun glints: 2-3 px saturated specks that blink on a few frames, on the skyline;
* targets: a point target (Gaussian spot of ``sigma`` 0.8-1.2 px, peak ``SNR x noise``
  below the sky), a resolved aircraft of 10-60 px (fuselage, wings and tail as filled
  polygons) with, at random, a contrail (a bright widening line from its tail to the edge),
  a helicopter (body and a blurred rotor line), a bird (a 3-8 px dark blob whose wings
  beat at 3-6 Hz, moving with a jitter);
* sensor: Gaussian noise (``noise`` grey levels), a random-walk camera jitter (0.3 px
  per frame), and lossy compression: MPEG-4 Part 2 (``mp4v``, OpenCV's built-in encoder;
  the wheels carry no H.264 encoder) at its default quality.

Labels are the target's box (centre, size) per frame, as the dataset's CSVs
(:func:`saa.io.halmstad.read_labels`: 1-based top-left corner); a clip of class
``NONE`` has no target (a target-free sky). :func:`write_dataset` writes ``Video_V/``,
``labels_csv/V/`` and ``sequences.csv``, so ``saa train extract`` and ``saa dataset`` run
on it as on the real clips.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

KINDS = ("NONE", "POINT", "AIRPLANE", "HELICOPTER", "BIRD")
#: The dataset class each kind is labelled with.
LABEL = {"NONE": "NONE", "POINT": "DRONE", "AIRPLANE": "AIRPLANE", "HELICOPTER": "HELICOPTER", "BIRD": "BIRD"}


@dataclass(frozen=True)
class ClipSpec:
    kind: str
    seed: int
    width: int = 640
    height: int = 512
    frames: int = 120
    coverage: float = 0.3
    snr: float = 4.0
    size_px: float = 20.0
    skyline: bool = True
    contrail: bool = False
    noise: float = 2.0


def _noise_field(rng: np.random.Generator, w: int, h: int, cell: int) -> NDArray[np.float32]:
    out = np.zeros((h, w), np.float32)
    amp = 1.0
    for o in range(3):
        c = max(cell >> o, 4)
        g = rng.random((h // c + 3, w // (2 * c) + 3)).astype(np.float32)    # cells twice as wide
        out += amp * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
        amp /= 2
    return out


def _sky(spec: ClipSpec, rng: np.random.Generator, w: int, h: int) -> NDArray[np.float32]:
    top, hor = rng.uniform(120, 170), rng.uniform(170, 220)
    y = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None]
    x = np.linspace(-0.5, 0.5, w, dtype=np.float32)[None, :]
    return top + (hor - top) * y ** 1.5 + rng.uniform(-8, 8) * x


def _clouds(spec: ClipSpec, rng: np.random.Generator, w: int, h: int, sky: NDArray[np.float32]
            ) -> NDArray[np.float32]:
    """The sky with clouds, on a canvas ``w`` wide (wider than the frame: the clouds drift)."""
    if spec.coverage <= 0:
        return sky
    n = _noise_field(rng, w, h, int(rng.integers(24, 64)))
    t = float(np.quantile(n, 1.0 - spec.coverage))
    edge = rng.uniform(0.03, 0.15)
    a = np.clip((n - t) / edge + 0.5, 0.0, 1.0)
    alpha = a * a * (3 - 2 * a)
    shade = _noise_field(rng, w, h, 32)
    shade = (shade - shade.min()) / max(float(np.ptp(shade)), 1e-6)
    cloud = sky + rng.uniform(10, 40) - rng.uniform(20, 60) * shade
    return sky + alpha * (cloud - sky)


def _skyline(rng: np.random.Generator, w: int, h: int) -> tuple[NDArray[np.float32], list[tuple[int, int]]]:
    """``(mask, glint spots)``: the skyline's opacity (1 = ground object) and candidate glint sites."""
    m = np.zeros((h, w), np.uint8)
    base = int(h * rng.uniform(0.8, 0.95))
    m[base:] = 1
    x = 0
    while x < w:                                   # trees and buildings along the base
        if rng.random() < 0.6:
            r = int(rng.integers(8, 30))
            for _ in range(int(rng.integers(3, 8))):
                cv2.circle(m, (int(x + rng.integers(-r, r)), int(base - rng.integers(0, 2 * r))),
                           int(r * rng.uniform(0.5, 1.0)), 1, -1)
            x += 2 * r
        else:
            bw, bh = int(rng.integers(20, 80)), int(rng.integers(10, 80))
            cv2.rectangle(m, (x, base - bh), (x + bw, base), 1, -1)
            x += bw + int(rng.integers(0, 20))
    spots = []
    for _ in range(int(rng.integers(0, 3))):       # masts with a lamp head
        mx, top = int(rng.integers(10, w - 10)), int(base - rng.integers(60, 200))
        cv2.line(m, (mx, base), (mx, top), 1, int(rng.integers(1, 3)))
        cv2.circle(m, (mx, top), int(rng.integers(2, 4)), 1, -1)
        spots.append((mx, top))
    if rng.random() < 0.5:                          # a wire
        a = rng.uniform(300, 900)
        xs = np.arange(w)
        ys = base - rng.uniform(80, 200) - a * (np.cosh((xs - rng.uniform(0, w)) / a) - 1)   # sags
        pts = np.stack([xs, ys], 1).astype(np.int32)
        cv2.polylines(m, [pts], False, 1, 1)
    ys, xs = np.nonzero(m[: base - 2])
    if len(xs):
        k = rng.integers(0, len(xs), 4)
        spots += [(int(xs[i]), int(ys[i])) for i in k]
    return m.astype(np.float32), spots


def _aircraft(size: float, heading: float) -> list[NDArray[np.float64]]:
    """Polygons (unit: px, centred) of a fuselage, wings and tail of span ``size``."""
    L = size
    fus = np.array([[-0.5, -0.05], [0.5, -0.04], [0.55, 0.0], [0.5, 0.04], [-0.5, 0.05]]) * L
    wing = np.array([[0.05, 0.0], [-0.15, 0.5], [-0.25, 0.5], [-0.1, 0.0], [-0.25, -0.5], [-0.15, -0.5]]) * L
    tail = np.array([[-0.4, 0.0], [-0.5, 0.18], [-0.55, 0.18], [-0.5, 0.0], [-0.55, -0.18], [-0.5, -0.18]]) * L
    c, s = np.cos(heading), np.sin(heading)
    R = np.array([[c, -s], [s, c]])
    return [p @ R.T for p in (fus, wing, tail)]


def _draw_target(img: NDArray[np.float32], spec: ClipSpec, xy: NDArray[np.float64], k: int, heading: float,
                 rng: np.random.Generator, sky_level: float) -> tuple[float, float]:
    """Draw the target at ``xy`` on frame ``k``; returns its box size ``(w, h)``."""
    x, y = float(xy[0]), float(xy[1])
    if spec.kind == "POINT":
        s = 0.8 + 0.4 * (spec.seed % 5) / 4
        r = int(np.ceil(4 * s))
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1].astype(np.float32)
        ix, iy = int(round(x)), int(round(y))
        g = np.exp(-((xx - (x - ix)) ** 2 + (yy - (y - iy)) ** 2) / (2 * s * s))
        _blend(img, ix, iy, r, -spec.snr * spec.noise * g)
        return 8.0, 8.0
    if spec.kind == "BIRD":
        beat = 0.5 + 0.5 * np.sin(2 * np.pi * k * rng.uniform(3, 6) / 30.0)
        a, b = spec.size_px * (0.5 + 0.5 * beat), spec.size_px * 0.35
        cv2.ellipse(img, (int(round(x * 4)), int(round(y * 4))), (int(a * 2), int(b * 2)), np.degrees(heading),
                    0, 360, sky_level - 60, -1, cv2.LINE_AA, 2)
        return 2 * a + 4, 2 * a + 4
    shade = sky_level - rng.uniform(50, 90) if k == 0 else sky_level - 70
    if spec.kind == "AIRPLANE":
        polys = _aircraft(spec.size_px, heading)
        if spec.contrail:
            tail = np.array([x, y]) - 0.55 * spec.size_px * np.array([np.cos(heading), np.sin(heading)])
            far = tail - 2000 * np.array([np.cos(heading), np.sin(heading)])
            trail = np.zeros_like(img)
            cv2.line(trail, (int(tail[0] * 4), int(tail[1] * 4)), (int(far[0] * 4), int(far[1] * 4)), 1.0,
                     max(int(spec.size_px * 0.3), 4), cv2.LINE_AA, 2)
            img += cv2.GaussianBlur(trail, (0, 0), 2.0) * 40.0
    else:                                                     # helicopter: body and rotor
        L = spec.size_px
        polys = [np.array([[-0.3, -0.15], [0.3, -0.15], [0.35, 0.1], [-0.3, 0.15]]) * L,
                 np.array([[-0.7, -0.03], [-0.3, -0.03], [-0.3, 0.03], [-0.7, 0.03]]) * L]
        rot = 0.5 * L * np.array([np.cos(0.9 * k), 0.15 * np.sin(0.9 * k)])
        cv2.line(img, (int((x - rot[0]) * 4), int((y - 0.2 * L - rot[1]) * 4)),
                 (int((x + rot[0]) * 4), int((y - 0.2 * L + rot[1]) * 4)), sky_level - 30, 1, cv2.LINE_AA, 2)
    for p in polys:
        cv2.fillPoly(img, [np.round((p + (x, y)) * 4).astype(np.int32)], sky_level - 70, cv2.LINE_AA, 2)
    ext = np.vstack(polys)
    return float(np.ptp(ext[:, 0])) + 2, float(np.ptp(ext[:, 1])) + 2


def _blend(img: NDArray[np.float32], ix: int, iy: int, r: int, patch: NDArray[np.float32]) -> None:
    h, w = img.shape
    y0, y1, x0, x1 = iy - r, iy + r + 1, ix - r, ix + r + 1
    if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
        return
    img[y0:y1, x0:x1] += patch


def render_clip(spec: ClipSpec) -> tuple[list[NDArray[np.uint8]], list[tuple[int, float, float, float, float]]]:
    """The frames (uint8, before compression) and labels ``(frame, cx, cy, w, h)`` of ``spec``."""
    rng = np.random.default_rng(spec.seed)
    W, H, n = spec.width, spec.height, spec.frames
    drift = rng.uniform(0.05, 0.4) * rng.choice([-1, 1])
    margin = int(abs(drift) * n) + 8
    cw = W + 2 * margin
    sky = _sky(spec, rng, cw, H)
    canvas = _clouds(spec, rng, cw, H, sky)
    ground, spots = _skyline(rng, W + 16, H + 16) if spec.skyline else (None, [])
    glints = [(x, y, int(rng.integers(0, n)), int(rng.integers(2, 8))) for x, y in spots if rng.random() < 0.4]
    ground_level = rng.uniform(30, 90)
    sky_top = int(H * 0.75) if spec.skyline else H - 20
    pos = np.array([rng.uniform(0.2 * W, 0.8 * W), rng.uniform(0.1 * H, 0.6 * sky_top)])
    speed = {"POINT": (0.2, 1.0), "AIRPLANE": (0.3, 1.5), "HELICOPTER": (0.2, 1.0), "BIRD": (1.0, 3.0)}
    lo, hi = speed.get(spec.kind, (0.0, 0.0))
    heading = rng.uniform(-np.pi, np.pi)
    vel = rng.uniform(lo, hi) * np.array([np.cos(heading), np.sin(heading)])
    cam = np.zeros(2)
    frames, labels = [], []
    for k in range(n):
        cam += rng.normal(0.0, 0.3, 2)
        cam *= 0.95
        M = np.float32([[1, 0, -(margin + drift * k) + cam[0]], [0, 1, cam[1]]])
        img = cv2.warpAffine(canvas, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        if spec.kind != "NONE":
            p = pos + vel * k + (rng.normal(0, 0.4, 2) if spec.kind == "BIRD" else 0.0) + cam
            if 8 <= p[0] < W - 8 and 8 <= p[1] < sky_top:
                sky_level = float(img[int(p[1]), int(p[0])])
                bw, bh = _draw_target(img, spec, p, k, float(np.arctan2(vel[1], vel[0])), rng, sky_level)
                labels.append((k, float(p[0]), float(p[1]), max(bw, 4.0), max(bh, 4.0)))
        if ground is not None:
            Mg = np.float32([[1, 0, cam[0] - 8], [0, 1, cam[1] - 8]])
            g = cv2.warpAffine(ground, Mg, (W, H), flags=cv2.INTER_LINEAR)
            img = img * (1 - g) + ground_level * g
            for x, y, k0, dur in glints:
                if k0 <= k < k0 + dur:
                    gx, gy = int(round(x - 8 + cam[0])), int(round(y - 8 + cam[1]))
                    if 2 <= gx < W - 2 and 2 <= gy < H - 2:
                        img[gy - 1:gy + 2, gx - 1:gx + 2] = 255.0
        img += rng.normal(0.0, spec.noise, img.shape).astype(np.float32)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    return frames, labels


def random_spec(kind: str, seed: int, *, frames: int = 120, width: int = 640, height: int = 512) -> ClipSpec:
    """A clip of ``kind`` with its scene drawn from ``seed``: cloud cover 0-0.7, a skyline
    on two thirds of the clips, SNR 2-6 (point targets), 10-60 px (aircraft), 8-25 px
    (helicopters), 3-8 px (birds), a contrail on half the aircraft."""
    rng = np.random.default_rng([seed, 7])
    size = {"AIRPLANE": (10, 60), "HELICOPTER": (8, 25), "BIRD": (3, 8)}.get(kind, (1, 1))
    return ClipSpec(kind, seed, width, height, frames, coverage=float(rng.choice([0.0, 0.2, 0.4, 0.6, 0.7])),
                    snr=float(rng.uniform(2.0, 6.0)), size_px=float(rng.uniform(*size)),
                    skyline=bool(rng.random() < 2 / 3), contrail=bool(kind == "AIRPLANE" and rng.random() < 0.5),
                    noise=float(rng.uniform(1.5, 3.0)))


SEQ_COLUMNS = ("sequence", "sensor", "cls", "distance_bin", "inter_bin_number", "drone_type", "width", "height",
               "fps", "n_frames", "n_labelled_frames", "max_objects_per_frame", "median_box_w", "median_box_h",
               "median_target_halfmax_area_px", "mp4_bytes", "global_shift_p90_px_per_5frames")


def write_dataset(out: str | Path, *, clips_per_kind: int = 8, seed: int = 0, frames: int = 120,
                  width: int = 640, height: int = 512, kinds: tuple[str, ...] = KINDS,
                  snr: float | None = None, coverage: tuple[float, ...] | None = None) -> list[str]:
    """Render ``clips_per_kind`` clips of every kind of ``kinds`` into ``out`` in the
    Halmstad layout (module docstring); returns the clip names. Clip ``i`` of a kind has the
    seed ``seed * 100000 + 1000 * kind_index + i`` (``kind_index`` in :data:`KINDS`).
    ``snr`` fixes the point targets' SNR, ``coverage`` draws the cloud cover from its values
    (a held-out test set of one condition, e.g. ``snr=2.5``, ``coverage=(0.6, 0.7)``)."""
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise ValueError(f"kinds: {bad} not among {KINDS}")
    root = Path(out)
    (root / "Video_V").mkdir(parents=True, exist_ok=True)
    (root / "labels_csv" / "V").mkdir(parents=True, exist_ok=True)
    rows, names = [], []
    for kind in kinds:
        ki = KINDS.index(kind)
        for i in range(clips_per_kind):
            s = seed * 100000 + 1000 * ki + i
            spec = random_spec(kind, s, frames=frames, width=width, height=height)
            if snr is not None:
                spec = replace(spec, snr=float(snr))
            if coverage:
                spec = replace(spec, coverage=float(coverage[i % len(coverage)]))
            name = f"V_SYN{kind}_{s:06d}"
            imgs, labels = render_clip(spec)
            video = root / "Video_V" / f"{name}.mp4"
            wr = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (width, height), False)
            if not wr.isOpened():
                raise RuntimeError(f"{video}: OpenCV cannot write mp4v video")
            for im in imgs:
                wr.write(im)
            wr.release()
            with open(root / "labels_csv" / "V" / f"{name}_LABELS.csv", "w", newline="", encoding="utf-8") as fh:
                wcsv = csv.writer(fh)
                wcsv.writerow(["frame", "label", "x", "y", "width", "height"])
                for k, cx, cy, bw, bh in labels:
                    wcsv.writerow([k, LABEL[kind], f"{cx + 1 - bw / 2:.2f}", f"{cy + 1 - bh / 2:.2f}",
                                   f"{bw:.2f}", f"{bh:.2f}"])
            bws = [lb[3] for lb in labels] or [float("nan")]
            bhs = [lb[4] for lb in labels] or [float("nan")]
            rows.append([name, "V", LABEL[kind], f"COV{int(100 * spec.coverage)}", i, "", width, height, 30.0,
                         len(imgs), len(labels), 1 if labels else 0, float(np.median(bws)), float(np.median(bhs)),
                         "", video.stat().st_size, ""])
            names.append(name)
    with open(root / "sequences.csv", "w", newline="", encoding="utf-8") as fh:
        wcsv = csv.writer(fh)
        wcsv.writerow(SEQ_COLUMNS)
        wcsv.writerows(rows)
    return names
