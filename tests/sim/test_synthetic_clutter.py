"""Synthetic clutter clips: reproducible from the seed, labels where the targets are drawn."""

from __future__ import annotations

import numpy as np
import pytest

from saa.sim.clutter import ClipSpec, random_spec, render_clip


def test_same_seed_same_clip_and_target_free_sky_has_no_labels():
    s = random_spec("NONE", 5, frames=6, width=160, height=128)
    a, la = render_clip(s)
    b, lb = render_clip(s)
    assert la == lb == [] and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(render_clip(random_spec("NONE", 6, frames=6, width=160, height=128))[0][0], a[0])


def test_labels_cover_the_drawn_target():
    for kind, size in (("POINT", 1.0), ("AIRPLANE", 30.0), ("BIRD", 6.0), ("HELICOPTER", 16.0)):
        spec = ClipSpec(kind, seed=11, width=200, height=160, frames=5, coverage=0.0, snr=8.0, size_px=size,
                        skyline=False, noise=1.0)
        imgs, labels = render_clip(spec)
        assert len(labels) == 5
        yy, xx = np.mgrid[0:160, 0:200].astype(float)
        basis = np.column_stack([np.ones(yy.size), (yy.ravel() / 159) ** 1.5, xx.ravel()])   # the sky's model
        for k, cx, cy, w, h in labels:
            img = imgs[k].astype(float)
            coef = np.linalg.lstsq(basis, img.ravel(), rcond=None)[0]
            res = img - (basis @ coef).reshape(img.shape)
            dark = np.argwhere(res < -5 * spec.noise)                       # (y, x) of the target's pixels
            assert len(dark), kind
            inside = (np.abs(dark[:, 1] - cx) <= w / 2 + 2) & (np.abs(dark[:, 0] - cy) <= h / 2 + 2)
            assert inside.mean() > 0.95, (kind, inside.mean())


def test_a_test_set_of_one_condition(tmp_path):
    """``kinds``, ``snr`` and ``coverage`` fix what a held-out synthetic set holds."""
    import csv

    from saa.sim.clutter import write_dataset

    names = write_dataset(tmp_path, clips_per_kind=2, seed=7, frames=10, width=96, height=80,
                          kinds=("NONE", "POINT"), snr=2.5, coverage=(0.6, 0.7))
    assert names == ["V_SYNNONE_700000", "V_SYNNONE_700001", "V_SYNPOINT_701000", "V_SYNPOINT_701001"]
    with open(tmp_path / "sequences.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["distance_bin"] for r in rows] == ["COV60", "COV70", "COV60", "COV70"]
    with pytest.raises(ValueError, match="kinds"):
        write_dataset(tmp_path, kinds=("CLOUD",))
