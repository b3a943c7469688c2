#!/usr/bin/env python3
"""How much evidence the tiles of the tile-local filter see: could low-evidence tiles be skipped?

``tile_evidence.py [--size WxH] [--frames N] [--targets K]`` runs the default pipeline
(``Pipeline.step``, stabilisation off) over the bench's sky frames
(:func:`saa.bench.scale.sky_frames`) and records, for every tile of the first tiling and every
frame after the first ten, the largest log likelihood ratio ``max_t ln b`` (capped at
``llr_max``), the tile mean of ``b`` and whether the tile's input is all zero. A tile could be
left unpropagated (held at the prior, its update nearly the identity) only where ``b`` stays
near or below 1, i.e. where ``max_t ln b`` is small; the script prints the share of tiles under
each bound. On the bench's frames (1024x768, 30 % cloud) the median tile's maximum is the cap
itself: every 64x64 tile of clear sky holds a noise pixel the model counts as a 4.5-sigma
return, so no evidence bound skips a useful share of clear sky; only tiles with a zero input
(ground under the sky mask, fully gated cloud) are idle (``TBDConfig.local_skip_empty``).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="1024x768")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--targets", type=int, default=1)
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.lower().split("x"))
    from saa.bench.scale import sky_frames
    from saa.core.camera import Camera
    from saa.pipeline.config import PipelineConfig
    from saa.pipeline.pipeline import Pipeline
    from saa.tbd import local

    rec: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    measure = local.LocalHMMFilter._measure

    def recording(self, Y, rows=None):
        b, c0 = measure(self, Y, rows)
        n = self.grids[0].tile
        ty, tx = h // n, w // n
        blk = (ty, n, tx, n)
        lb = np.log(b[:ty * n, :tx * n]).reshape(blk)
        rec.append((lb.max(axis=(1, 3)), b[:ty * n, :tx * n].reshape(blk).mean(axis=(1, 3)),
                    ~np.asarray(Y[:ty * n, :tx * n] != 0).reshape(blk).any(axis=(1, 3))))
        return b, c0

    local.LocalHMMFilter._measure = recording
    cfg = PipelineConfig().with_stage("stabilise", method="none")
    p = Pipeline(cfg, Camera.from_hfov(51.0, w, h), threads=False)
    for f in sky_frames(a.frames, (h, w), targets=a.targets):
        p.step(f)
    mx = np.array([r[0] for r in rec[10:]])
    mean_b = np.array([r[1] for r in rec[10:]])
    empty = np.array([r[2] for r in rec[10:]])
    llr_max = cfg.tbd.measurement.llr_max
    print(f"{w}x{h}, {a.targets} target(s), {len(mx)} frames x {mx[0].size} tiles of "
          f"{p.tbd.grids[0].tile} px (first tiling); llr_max = {llr_max:g}")
    print("tile max ln b, quantiles 10/50/90 %: "
          + " / ".join(f"{q:.2f}" for q in np.quantile(mx, [0.1, 0.5, 0.9])))
    print("tile mean b, quantiles 10/50/90 %: "
          + " / ".join(f"{q:.3g}" for q in np.quantile(mean_b, [0.1, 0.5, 0.9])))
    for bound in (0.0, 2.0, 4.0, 6.0, 8.0):
        print(f"share of tiles with max ln b <= {bound:g}: {100 * float((mx <= bound).mean()):.1f} %")
    print(f"share of tiles with an all-zero input: {100 * float(empty.mean()):.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
