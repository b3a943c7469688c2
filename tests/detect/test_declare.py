"""The declaration gate of real scenes: isolated blobs pass, structure tips and edges do not."""

from __future__ import annotations

import numpy as np
import pytest

from saa.pipeline.config import PipelineConfig
from saa.detect.declare import DeclarationGate, DeclareConfig, peak_isolation, peak_softness
from saa.detect.detector import Detector, DetectorConfig
from saa.core.errors import ConfigError
from saa.tbd.base import TBDOutput
from saa.core.types import Detections


def sky(shape: tuple[int, int] = (120, 160), *, gx: float = 0.0, gy: float = 0.0,
        noise: float = 0.0, seed: int = 0) -> np.ndarray:
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    img = 150.0 + gx * xx + gy * yy + np.random.default_rng(seed).normal(0.0, noise, shape)
    return img


def as_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def test_isolated_blob_on_a_gradient_reads_its_own_contrast() -> None:
    # a plane through the ring removes the gradient exactly: A is the blob's contrast
    img = sky(gx=0.4, gy=-0.3)
    img[59:62, 79:82] -= 30.0
    A, sigma, E, ext = peak_isolation(img.astype(np.float32), [[80, 60]])
    assert A[0] == pytest.approx(30.0, abs=1e-3)
    assert sigma[0] == pytest.approx(0.0, abs=1e-3) and E[0] == pytest.approx(0.0, abs=1e-3)
    assert not ext[0]


def test_polarity_does_not_matter() -> None:
    dark, bright = sky(), sky()
    dark[50:53, 50:53] -= 25.0
    bright[50:53, 50:53] += 25.0
    a1 = peak_isolation(as_u8(dark), [[51, 51]])
    a2 = peak_isolation(as_u8(bright), [[51, 51]])
    for u, v in zip(a1, a2):
        np.testing.assert_allclose(u, v)


def test_a_mast_top_and_a_branch_from_the_image_edge_are_structures() -> None:
    img = sky()
    img[30:, 100] -= 35.0                     # a mast from the bottom edge, tip at (100, 31)
    img[29:33, 99:102] -= 10.0
    img[70, :25] -= 40.0                      # a branch entering from the left edge, tip at (24, 70)
    img[60, 60] -= 40.0                       # an isolated one-pixel target far from both
    gate = DeclarationGate(DeclareConfig(enabled=True))
    ok, structure = gate.passes(as_u8(img), [[100, 31], [24, 70], [60, 60]])
    assert ok.tolist() == [False, False, True]
    assert structure.tolist() == [True, True, False]


def test_faint_and_noisy_peaks_are_not_declared_and_not_structures() -> None:
    faint = sky()
    faint[39:42, 39:42] -= 8.0                # below a_min = 10 grey levels (codec residue)
    noisy = sky(noise=4.0, seed=3)
    noisy[40, 40] -= 12.0                     # 3 sigma: below k = 5
    gate = DeclarationGate(DeclareConfig(enabled=True))
    for img in (faint, noisy):
        ok, structure = gate.passes(as_u8(img), [[40, 40]])
        assert not ok[0] and not structure[0]
    loud = sky(noise=4.0, seed=3)
    loud[39:42, 39:42] -= 40.0
    assert gate.passes(as_u8(loud), [[40, 40]])[0][0]


def test_non_finite_or_outside_positions_are_rejected() -> None:
    A, _, _, ext = peak_isolation(as_u8(sky()), [[np.nan, 3.0], [500.0, 10.0]])
    assert np.isnan(A).all() and ext.all()


def _posterior(shape: tuple[int, int], peaks: list[tuple[int, int, float]]) -> np.ndarray:
    P = np.zeros(shape, np.float32)
    for x, y, v in peaks:
        P[y, x] = v
    return P


def test_gate_declares_the_target_behind_a_stronger_structure_and_remembers_it() -> None:
    img = sky()
    img[30:, 100] -= 35.0
    img[29:33, 99:102] -= 10.0                # mast tip at (100, 31): the belief's favourite
    img[79:82, 39:42] -= 30.0                 # the target at (40, 80), a small share of the belief
    P = _posterior(img.shape, [(100, 31, 0.9), (40, 80, 0.02)])
    out = TBDOutput(9.0, P, (100.0, 31.0))
    det = Detector(DetectorConfig(threshold=5.0), filter="bank")
    declared = det.step(out)
    assert declared.xy.tolist() == [[100.0, 31.0]]        # the plain rule declares the mast
    gate = DeclarationGate(DeclareConfig(enabled=True, suppress_frames=2, suppress_px=3, suppress_after=1))
    d = gate.step(out, as_u8(img), det, declared)
    np.testing.assert_allclose(d.xy, [[40.0, 80.0]], atol=0.5)
    assert gate.active == 1
    Y = np.ones(img.shape, np.float32)
    gate.suppress(Y)
    assert Y[28:35, 97:104].max() == 0.0 and Y.sum() == Y.size - 49
    gate.suppress(Y := np.ones(img.shape, np.float32))
    assert gate.active == 0                   # expired after suppress_frames
    gate.suppress(Y := np.ones(img.shape, np.float32))
    assert Y.min() == 1.0


def test_a_structure_is_removed_only_when_seen_in_place_and_away_from_a_target() -> None:
    img = sky()
    img[30:, 100] -= 35.0
    img[29:33, 99:102] -= 10.0                # mast tip at (100, 31)
    out = TBDOutput(9.0, _posterior(img.shape, [(100, 31, 0.9)]), (100.0, 31.0))
    det = Detector(DetectorConfig(threshold=5.0), filter="bank")
    gate = DeclarationGate(DeclareConfig(enabled=True, suppress_after=3))
    for k in range(3):
        assert gate.active == 0
        assert len(gate.step(out, as_u8(img), det, det.step(out))) == 0
    assert gate.active == 1
    # the same mast beside a target 15 px away: a side lobe of the target, never counted
    img2 = img.copy()
    img2[29:32, 84:87] -= 30.0                # target at (85, 30)
    out2 = TBDOutput(9.0, _posterior(img.shape, [(100, 31, 0.9), (85, 30, 0.1)]), (100.0, 31.0))
    gate2 = DeclarationGate(DeclareConfig(enabled=True, suppress_after=1, ring_fraction=10.0))
    d = gate2.step(out2, as_u8(img2), det, det.step(out2))
    assert gate2.active == 0 and len(d) == 1


def test_gate_keeps_an_undeclared_frame_undeclared() -> None:
    img = sky()
    img[79:82, 39:42] -= 30.0
    out = TBDOutput(1.0, _posterior(img.shape, [(40, 80, 0.5)]), (40.0, 80.0))
    det = Detector(DetectorConfig(threshold=5.0), filter="bank")
    d = DeclarationGate(DeclareConfig(enabled=True)).step(out, as_u8(img), det, det.step(out))
    assert len(d) == 0 and isinstance(d, Detections)


def test_config_and_profiles() -> None:
    assert not PipelineConfig().declare.enabled               # flight default unchanged
    assert PipelineConfig().for_compressed_video().declare.enabled
    with pytest.raises(ConfigError):
        DeclareConfig(window_px=40)
    with pytest.raises(ConfigError):
        DeclareConfig(extent_fraction=0.0)


def _reference_plane(img: np.ndarray, x: float, y: float, w: int):
    """The reference window (clipped at the border), the plane (a + b x + c y) fitted to its
    border ring by least squares, the ring pixels (row, col), the centre and the origin."""
    H, W = img.shape
    r = w // 2
    cx, cy = int(round(x)), int(round(y))
    x0, x1, y0, y1 = max(cx - r, 0), min(cx + r + 1, W), max(cy - r, 0), min(cy + r + 1, H)
    win = img[y0:y1, x0:x1].astype(float)
    h, ww = win.shape
    pts = [(i, j) for i in range(h) for j in range(ww) if i in (0, h - 1) or j in (0, ww - 1)]
    coef = np.linalg.lstsq(np.array([[1.0, j, i] for i, j in pts]), np.array([win[i, j] for i, j in pts]),
                           rcond=None)[0]
    return win, coef, pts, cx, cy, x0, y0


def _reference_isolation(img: np.ndarray, x: float, y: float, w: int = 41, f: float = 0.25
                         ) -> tuple[float, float, float, bool]:
    """Slow, obvious version of peak_isolation for one point (lstsq plane, scipy labels)."""
    from scipy import ndimage

    win, coef, pts, cx, cy, x0, y0 = _reference_plane(img, x, y, w)
    h, ww = win.shape
    res = np.array([[win[i, j] - (coef[0] + coef[1] * j + coef[2] * i) for j in range(ww)] for i in range(h)])
    rr = np.array([res[i, j] for i, j in pts])
    sigma = 1.4826 * np.median(np.abs(rr - np.median(rr)))
    py, px = cy - y0, cx - x0
    cen = res[max(py - 2, 0):py + 3, max(px - 2, 0):px + 3]
    c = res if cen.mean() >= 0 else -res
    cc = c[max(py - 2, 0):py + 3, max(px - 2, 0):px + 3]
    A = cc.max()
    iy, ix = np.unravel_index(np.argmax(cc), cc.shape)
    lab, _ = ndimage.label(c >= max(f * A, 1.0), structure=np.ones((3, 3)))
    ys, xs = np.nonzero(lab == lab[max(py - 2, 0) + iy, max(px - 2, 0) + ix])
    ext = ys.min() == 0 or xs.min() == 0 or ys.max() == h - 1 or xs.max() == ww - 1
    return float(A), float(sigma), float(np.abs(rr).max()), bool(ext)


def test_matches_a_slow_reference_on_random_scenes() -> None:
    rng = np.random.default_rng(5)
    img = sky((100, 140), gx=0.2, gy=0.1, noise=2.0, seed=5)
    for _ in range(6):                        # blobs and bars of random size and contrast
        x, y = rng.integers(0, 140), rng.integers(0, 100)
        img[y:y + rng.integers(1, 30), x:x + rng.integers(1, 4)] += rng.uniform(-40, 40)
    img = as_u8(img)
    xy = np.column_stack([rng.uniform(0, 139, 12), rng.uniform(0, 99, 12)])
    A, s, E, ext = peak_isolation(img, xy)
    for k, (x, y) in enumerate(xy):
        ra, rs, re, rext = _reference_isolation(img, x, y)
        assert A[k] == pytest.approx(ra, abs=1e-3) and s[k] == pytest.approx(rs, abs=1e-3)
        assert E[k] == pytest.approx(re, abs=1e-3) and ext[k] == rext


def _reference_softness(img: np.ndarray, x: float, y: float, w: int = 41, f: float = 0.25) -> tuple[float, float]:
    """Slow, obvious version of peak_softness for one point: the component by scipy labels,
    the gradient by the Sobel sums written out (reflected border), the component grown by
    one pixel by looking at each pixel's 3 x 3 neighbours."""
    from scipy import ndimage

    win, coef, pts, cx, cy, x0, y0 = _reference_plane(img, x, y, w)
    h, ww = win.shape
    res = np.array([[win[i, j] - (coef[0] + coef[1] * j + coef[2] * i) for j in range(ww)] for i in range(h)])
    py, px = cy - y0, cx - x0
    c = res if res[max(py - 2, 0):py + 3, max(px - 2, 0):px + 3].mean() >= 0 else -res
    cc = c[max(py - 2, 0):py + 3, max(px - 2, 0):px + 3]
    A = cc.max()
    iy, ix = np.unravel_index(np.argmax(cc), cc.shape)
    lab, _ = ndimage.label(c >= max(f * A, 1.0), structure=np.ones((3, 3)))
    comp = lab == lab[max(py - 2, 0) + iy, max(px - 2, 0) + ix]
    pad = np.pad(c, 1, mode="reflect")            # OpenCV's default border (reflect-101)
    best = 0.0
    for i in range(h):
        for j in range(ww):
            if not comp[max(i - 1, 0):i + 2, max(j - 1, 0):j + 2].any():
                continue
            p = pad[i:i + 3, j:j + 3]
            gx = (p[0, 2] + 2 * p[1, 2] + p[2, 2]) - (p[0, 0] + 2 * p[1, 0] + p[2, 0])
            gy = (p[2, 0] + 2 * p[2, 1] + p[2, 2]) - (p[0, 0] + 2 * p[0, 1] + p[0, 2])
            best = max(best, float(np.hypot(gx, gy)) / 8.0)
    return float(comp.sum()), best


def test_softness_matches_a_slow_reference_on_random_scenes() -> None:
    rng = np.random.default_rng(11)
    img = sky((100, 140), gx=0.2, gy=-0.1, noise=1.5, seed=11)
    yy, xx = np.mgrid[0:100, 0:140]
    for _ in range(5):                        # puffs of random width, bars and dots
        x, y, s = rng.uniform(10, 130), rng.uniform(10, 90), rng.uniform(0.7, 5.0)
        img += rng.uniform(-40, 40) * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * s * s))
        bx, by = rng.integers(0, 140), rng.integers(0, 100)
        img[by:by + rng.integers(1, 6), bx:bx + rng.integers(1, 6)] += rng.uniform(-40, 40)
    img = as_u8(img)
    xy = np.column_stack([rng.uniform(0, 139, 10), rng.uniform(0, 99, 10)])
    n, G = peak_softness(img, xy)
    for k, (x, y) in enumerate(xy):
        rn, rg = _reference_softness(img, x, y)
        assert n[k] == rn and G[k] == pytest.approx(rg, rel=1e-4, abs=1e-3)


def test_a_soft_puff_is_a_structure_and_sharp_or_small_blobs_pass() -> None:
    """A cloud puff or the daytime moon (a wide blob without edges) is not a target; a
    resolved target of the same size with sharp edges is, and so is a small blurred dot."""
    yy, xx = np.mgrid[0:120, 0:160]
    img = sky(noise=0.5, seed=2)
    img += 25.0 * np.exp(-((xx - 40) ** 2 + (yy - 40) ** 2) / (2 * 3.5 ** 2))   # puff, s = 3.5 px
    img[((xx - 120) ** 2 + (yy - 40) ** 2) <= 25] -= 25.0                         # sharp disc, r = 5 px
    img -= 25.0 * np.exp(-((xx - 80) ** 2 + (yy - 95) ** 2) / (2 * 1.3 ** 2))   # blurred dot, s = 1.3 px
    u8 = as_u8(img)
    gate = DeclarationGate(DeclareConfig(enabled=True))
    ok, structure = gate.passes(u8, [[40, 40], [120, 40], [80, 95]])
    assert ok.tolist() == [False, True, True] and structure.tolist() == [True, False, False]
    n, G = peak_softness(u8, [[40, 40], [120, 40], [80, 95]])
    assert n[0] >= 40 and G[0] < 0.35 * 25 and n[1] >= 40 and G[1] > 0.35 * 25 and n[2] < 40
    off = DeclarationGate(DeclareConfig(enabled=True, soft_area_px=0))
    assert off.passes(u8, [[40, 40]])[0].tolist() == [True]


def _mast_scene(gate: bool) -> tuple[int, int]:
    """60 frames of a static mast (dark 3x3 head) and, from frame 20, a fainter moving target
    through the compressed-video profile; returns (declarations on the mast, on the target)."""
    from saa.core.camera import Camera
    from saa.core.frame import Frame
    from saa.pipeline.pipeline import Pipeline

    cfg = (PipelineConfig().for_compressed_video().with_stage("declare", enabled=gate)
           .replace(track_enabled=False, avoid_enabled=False))
    H, W = 120, 160
    pipe = Pipeline(cfg, Camera.from_hfov(51.0, W, H))
    rng = np.random.default_rng(0)
    base = np.full((H, W), 160.0)
    base[100:, :] = 60.0                      # ground
    base[40:100, 120] = 110.0                 # mast
    base[39:42, 119:122] = 60.0               # its head at (120, 40)
    on_mast = on_target = 0
    for k in range(60):
        img = base.copy()
        tx, ty = 30 + 0.5 * k, 50.0
        if k >= 20:
            img[int(ty) - 1:int(ty) + 2, int(tx) - 1:int(tx) + 2] -= 25.0
        img = np.clip(img + rng.normal(0, 1.0, img.shape), 0, 255).astype(np.uint8)
        for x, y in pipe.step(Frame(k, k / 30.0, img)).detections.xy:
            on_mast += abs(x - 120) < 6 and abs(y - 40) < 6
            on_target += k >= 20 and abs(x - tx) < 6 and abs(y - ty) < 6
    return on_mast, on_target


def test_pipeline_with_the_gate_declares_the_target_not_the_mast() -> None:
    mast, target = _mast_scene(gate=False)
    assert mast > 30 and target == 0          # the scene defeats the profile without the gate
    mast, target = _mast_scene(gate=True)
    assert mast == 0 and target >= 30         # of 40 frames with the target


def _reference_line_support(img: np.ndarray, x: float, y: float, w: int = 41, r_in: int = 12) -> float:
    """Slow, obvious version of line_support for one point (lstsq plane, loops over rays)."""
    win, coef, _, cx, cy, x0, y0 = _reference_plane(img, x, y, w)
    h, ww = win.shape
    r = w // 2
    best = 0.0
    for k in range(32):
        t = 2 * np.pi * k / 32
        samples = []
        for rho in range(r_in, r + 1):
            vals = []
            for lat in (-1, 0, 1):
                sx = int(np.round(cx - x0 + rho * np.cos(t) - lat * np.sin(t)))
                sy = int(np.round(cy - y0 + rho * np.sin(t) + lat * np.cos(t)))
                if 0 <= sx < ww and 0 <= sy < h:
                    vals.append(abs(win[sy, sx] - (coef[0] + coef[1] * sx + coef[2] * sy)))
            if vals:
                samples.append(max(vals))
        if len(samples) >= 3:
            s = np.sort(samples)
            best = max(best, s[int(np.floor(0.1 * (len(s) - 1)))])
    return float(best)


def test_line_support_matches_a_slow_reference() -> None:
    from saa.detect.declare import line_support

    rng = np.random.default_rng(11)
    img = sky((100, 140), gx=0.2, gy=-0.1, noise=2.0, seed=11)
    for _ in range(6):                        # poles and blobs of random length and contrast
        x, y = rng.integers(0, 140), rng.integers(0, 100)
        img[y:y + rng.integers(1, 40), x:x + rng.integers(1, 3)] += rng.uniform(-40, 40)
    img = as_u8(img)
    xy = np.column_stack([rng.uniform(0, 139, 12), rng.uniform(0, 99, 12)])
    xy[0] = (3.0, 2.0)                        # a corner: rays leave the cropped window
    L = line_support(img, xy)
    for k, (x, y) in enumerate(xy):
        assert L[k] == pytest.approx(_reference_line_support(img, x, y), abs=1e-3)
    assert np.isnan(line_support(img, [[np.nan, 5.0], [900.0, 5.0]])).all()


def test_lamp_on_a_faint_pole_is_a_structure_a_winged_target_is_not() -> None:
    img = sky(noise=1.0, seed=2)
    img[40:, 50] -= 8.0                       # a 1 px pole at 0.13 of the head: under f_ring, f_ext
    img[38:41, 49:52] -= 60.0                 # lamp head at (50, 39)
    img[70:73, 110:113] -= 60.0               # a target at (111, 71) ...
    img[71, 102:121] -= 30.0                  # ... with wings to 9 px either side (inside r_in)
    gate = DeclarationGate(DeclareConfig(enabled=True))
    ok, structure = gate.passes(as_u8(img), [[50, 39], [111, 71]])
    assert ok.tolist() == [False, True] and structure.tolist() == [True, False]
    # without the line test the lamp passes the other tests: the line test is what rejects it
    ok0, _ = DeclarationGate(DeclareConfig(enabled=True, line_fraction=0.0)).passes(as_u8(img), [[50, 39]])
    assert ok0.tolist() == [True]
    with pytest.raises(ConfigError):
        DeclareConfig(line_inner_px=21)       # rays must start inside the window


def test_a_faint_speck_beside_a_strong_isolated_target_is_not_declared() -> None:
    # the belief prefers a static faint speck (0.9) to the moving target (1e-4): the plain
    # relative-score rule declares the speck alone; f_c = 0.25 drops it and declares the target
    img = sky()
    img[40, 40] -= 12.0                       # a one-pixel speck of 12 grey levels at (40, 40)
    img[79:82, 109:112] -= 60.0               # the target at (110, 80): the speck is under 0.25 of it
    out = TBDOutput(9.0, _posterior(img.shape, [(40, 40, 0.9), (110, 80, 1e-4)]), (40.0, 40.0))
    det = Detector(DetectorConfig(threshold=5.0), filter="bank")
    d0 = DeclarationGate(DeclareConfig(enabled=True, relative_contrast=0.0)).step(out, as_u8(img), det, det.step(out))
    assert d0.xy.tolist() == [[40.0, 40.0]]
    d = DeclarationGate(DeclareConfig(enabled=True)).step(out, as_u8(img), det, det.step(out))
    np.testing.assert_allclose(d.xy, [[110.0, 80.0]], atol=0.5)
    # two targets of comparable contrast (12 against 30 grey levels): both still declared
    img2 = sky()
    img2[39:42, 39:42] -= 12.0
    img2[79:82, 109:112] -= 30.0
    out2 = TBDOutput(9.0, _posterior(img.shape, [(40, 40, 0.9), (110, 80, 0.8)]), (40.0, 40.0))
    assert len(DeclarationGate(DeclareConfig(enabled=True)).step(out2, as_u8(img2), det, det.step(out2))) == 2
    with pytest.raises(ConfigError):
        DeclareConfig(relative_contrast=1.5)
    with pytest.raises(ConfigError):
        DeclareConfig(raw_frame=1)  # type: ignore[arg-type]


def test_peaks_are_measured_in_the_raw_frame_when_given() -> None:
    # a lamp on a 1 px pole; the stabiliser's warp shifts the frame by half a pixel, which
    # spreads the pole over two columns at half its contrast, under the line test
    from saa.stabilise import warp_to_reference
    from saa.core.types import Transform

    raw = sky(noise=0.5, seed=4)
    raw[40:, 80] -= 7.0                       # pole: 0.1 of the head (0.05 once warped)
    raw[38:41, 79:82] -= 60.0                 # head at (80, 39)
    raw = as_u8(raw)
    tf = Transform(np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.0]]))
    warped = warp_to_reference(raw, tf.matrix)
    head_ref = tf.to_ref([[80.0, 39.0]])[0]
    out = TBDOutput(9.0, _posterior(raw.shape, [(int(round(head_ref[0])), 39, 0.9)]), tuple(head_ref))
    det = Detector(DetectorConfig(threshold=5.0), filter="bank")
    gate = DeclarationGate(DeclareConfig(enabled=True))
    assert len(gate.step(out, warped, det, det.step(out))) == 1                    # warped: passes
    assert len(gate.step(out, warped, det, det.step(out), raw=raw, transform=tf)) == 0  # raw: a lamp
    off = DeclarationGate(DeclareConfig(enabled=True, raw_frame=False))
    assert len(off.step(out, warped, det, det.step(out), raw=raw, transform=tf)) == 1
    # an isolated blob passes in both images
    raw2 = as_u8(sky(noise=0.5, seed=4) - np.pad(np.full((3, 3), 60.0), ((38, 79), (79, 78))))
    assert len(gate.step(out, warp_to_reference(raw2, tf.matrix), det, det.step(out), raw=raw2, transform=tf)) == 1
