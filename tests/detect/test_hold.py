"""Holding a high-contrast confirmed target on its blob when the filter drops it (saa.detect.hold)."""

from __future__ import annotations

import numpy as np
import pytest

from saa.core.errors import ConfigError
from saa.detect.hold import HELD_BRANCH, HoldConfig, ResolvedHold
from saa.core.types import Detections, Track, Transform


def _track(xy, amp, status="confirmed", tid=1) -> Track:
    return Track(tid, np.asarray(xy, float), 0.0, 0.0, 0.0, 0.0, np.zeros(2), status, amplitude=amp)


def _sky(rng, blob=None, contrast=40.0, shape=(80, 120)) -> np.ndarray:
    img = 150.0 + rng.normal(0, 1.5, shape)
    if blob is not None:                                # a dark cross: 31 px wings, 3 px fuselage
        x, y = blob
        img[y, x - 15:x + 16] -= 0.6 * contrast
        img[y - 1:y + 2, x - 1:x + 2] -= contrast
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _slow_reference(img, pred, g):
    """The hold's measurement point written out: the 3x3-mean extremum within g of pred."""
    x0, y0 = int(round(pred[0])), int(round(pred[1]))
    win = img[y0 - g:y0 + g + 1, x0 - g:x0 + g + 1].astype(float)
    med = np.median(win)
    best, at = -1.0, None
    for yy in range(y0 - g, y0 + g + 1):
        for xx in range(x0 - g, x0 + g + 1):
            lo_y, hi_y = max(yy - 1, y0 - g), min(yy + 2, y0 + g + 1)
            lo_x, hi_x = max(xx - 1, x0 - g), min(xx + 2, x0 + g + 1)
            m = img[lo_y:hi_y, lo_x:hi_x].astype(float)
            # cv2.blur replicates the border (BORDER_REFLECT_101); compare inside only
            if hi_y - lo_y < 3 or hi_x - lo_x < 3:
                continue
            d = abs(m.mean() - med)
            if d > best:
                best, at = d, (xx, yy)
    return at


def _slow_core_centroid(img, anchor, frac, half=15):
    """The core centroid written out: flood fill of c >= frac A from the anchor's 3x3."""
    x0, y0 = anchor
    win = img[y0 - half:y0 + half + 1, x0 - half:x0 + half + 1].astype(float)
    ring = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]])
    b = np.median(ring)
    sgn = -1.0 if win[half - 1:half + 2, half - 1:half + 2].mean() < b else 1.0
    c = sgn * (win - b)
    a = c[half - 1:half + 2, half - 1:half + 2].max()
    seeds = [(half + dy, half + dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
             if c[half + dy, half + dx] >= frac * a]
    # the component of the strongest seed (as the fast code: the most common label of the 3x3)
    comps = []
    seen = np.zeros(c.shape, bool)
    for sd in seeds:
        if seen[sd]:
            continue
        stack, comp = [sd], []
        seen[sd] = True
        while stack:
            y, x = stack.pop()
            comp.append((y, x))
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    yy, xx = y + dy, x + dx
                    if 0 <= yy < c.shape[0] and 0 <= xx < c.shape[1] and not seen[yy, xx] \
                            and c[yy, xx] >= frac * a:
                        seen[yy, xx] = True
                        stack.append((yy, xx))
        comps.append(comp)
    comp = max(comps, key=lambda cm: sum(1 for p in cm if abs(p[0] - half) <= 1 and abs(p[1] - half) <= 1))
    wsum = sum(c[p] for p in comp)
    return (x0 - half + sum(c[p] * p[1] for p in comp) / wsum, y0 - half + sum(c[p] * p[0] for p in comp) / wsum)


def test_a_dropped_bright_track_is_measured_on_its_blob(rng):
    h = ResolvedHold()
    h.update([_track([60.0, 40.0], 40.0)])
    img = _sky(rng, blob=(62, 41))
    out = h.step(img, Transform.identity(), Detections.empty(3.0), 4.0)
    assert len(out) == 1 and out.branch.tolist() == [HELD_BRANCH] and out.score.tolist() == [4.0]
    assert out.xy[0] == pytest.approx([62.0, 41.0], abs=0.6)
    anchor = _slow_reference(img, (60.0, 40.0), 8)
    assert out.xy[0] == pytest.approx(_slow_core_centroid(img, anchor, 0.7), abs=1e-9)
    assert out.amplitude[0] == pytest.approx(64.0, abs=4.0) and out.statistic == 3.0   # fuselage + wing


def test_the_hold_follows_a_moving_blob_and_breaks_when_it_goes(rng):
    h = ResolvedHold()
    xs = [40, 44, 48, 52, 56]                           # 4 px per frame: predicted ahead
    h.update([_track([36.0, 40.0], 40.0)])
    for x in xs:
        out = h.step(_sky(rng, blob=(x, 40)), Transform.identity(), Detections.empty(), 4.0)
        assert len(out) == 1 and out.xy[0] == pytest.approx([x, 40.0], abs=0.6)
        h.update([_track(out.xy[0], float(out.amplitude[0]))])
    assert len(h.step(_sky(rng), Transform.identity(), Detections.empty(), 4.0)) == 0   # gone
    faded = _sky(rng, blob=(60, 40), contrast=15.0)     # below half the last contrast
    assert len(h.step(faded, Transform.identity(), Detections.empty(), 4.0)) == 0


def test_what_is_not_held(rng):
    img = _sky(rng, blob=(62, 41))
    claimed = Detections(np.array([[61.0, 40.0]]), np.array([6.0]), 6.0)
    for tracks, dets in (([_track([60.0, 40.0], 40.0)], claimed),          # the filter has it
                         ([_track([60.0, 40.0], 10.0)], Detections.empty()),  # dim: never held
                         ([_track([60.0, 40.0], np.nan)], Detections.empty()),
                         ([_track([60.0, 40.0], 40.0, status="coasting")], Detections.empty())):
        h = ResolvedHold()
        h.update(tracks)
        out = h.step(img, Transform.identity(), dets, 4.0)
        assert len(out) == len(dets) and np.array_equal(out.branch, dets.branch)
    off = ResolvedHold(HoldConfig(min_contrast_grey=0.0))
    off.update([_track([60.0, 40.0], 40.0)])
    assert len(off.step(img, Transform.identity(), Detections.empty(), 4.0)) == 0
    with pytest.raises(ConfigError, match="keep_fraction"):
        HoldConfig(keep_fraction=2.0)


def test_positions_go_through_the_stabiliser_transform(rng):
    """Tracks and detections are raw-frame pixels; the blob is measured in the stabilised
    image: a raw -> reference shift of (+5, -3) px."""
    M = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -3.0]])
    h = ResolvedHold()
    h.update([_track([57.0, 44.0], 40.0)])              # raw (57, 44) = reference (62, 41)
    out = h.step(_sky(rng, blob=(62, 41)), Transform(M), Detections.empty(), 4.0)
    assert len(out) == 1 and out.xy[0] == pytest.approx([57.0, 44.0], abs=0.6)
