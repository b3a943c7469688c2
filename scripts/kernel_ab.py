#!/usr/bin/env python3
"""The sky mask's 4x area reduction against OpenCV's, by CPU time, alternating calls.

``kernel_ab.py [--size WxH ...] [--calls N] [--cv-threads N]`` times
``cv2.resize(image, (w // 4, h // 4), interpolation=cv2.INTER_AREA)`` and
:func:`saa.enhance.skymask.area_quarter` (the same bytes) on a random uint8 frame of each size,
call by call in alternating order, by the CPU time of the whole process (OpenCV's worker threads
included), and prints the medians (ms per call).
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", nargs="+", default=["1024x768", "2448x2048"], help="frame sizes WxH")
    ap.add_argument("--calls", type=int, default=200, help="calls of each (median)")
    ap.add_argument("--cv-threads", type=int, default=None, metavar="N", help="cv2.setNumThreads(N) first")
    a = ap.parse_args()
    if a.cv_threads is not None:
        cv2.setNumThreads(a.cv_threads)
    from saa.enhance.skymask import area_quarter
    rng = np.random.default_rng(0)
    for size in a.size:
        w, h = (int(v) for v in size.lower().split("x"))
        img = rng.integers(0, 256, (h, w), dtype=np.uint8)
        fns = {"cv2.resize INTER_AREA": lambda: cv2.resize(img, (w // 4, h // 4), interpolation=cv2.INTER_AREA),
               "area_quarter": lambda: area_quarter(img)}
        spent: dict[str, list[float]] = {k: [] for k in fns}
        for i in range(a.calls):
            for k in (list(fns) if i % 2 else list(fns)[::-1]):
                t0 = time.process_time()
                fns[k]()
                spent[k].append(time.process_time() - t0)
        print(f"{w}x{h}, cv2 threads {cv2.getNumThreads()}: " +
              ", ".join(f"{k} {np.median(v) * 1e3:.3f} ms" for k, v in spent.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
