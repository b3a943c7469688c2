#!/usr/bin/env python3
"""CPU time of the candidate classifier's chain (patch stacks, features, trees) for 32 candidates
at 1024x768, against the chain of an earlier commit, interleaved in one process.

``python scripts/classifier_cost_vs.py COMMIT`` imports ``saa/detect/candfeatures.py`` and the
shipped model of ``COMMIT`` (``git show``) beside this tree's, on the scene of
``saa bench --only classifier``, and alternates blocks of 20 calls of each (15 blocks); it prints
each chain's median and least CPU time per call and the ratio of the medians. One core
(``OMP_NUM_THREADS=1`` is set before NumPy loads).
"""

from __future__ import annotations

import importlib.util
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np


def _show(commit: str, path: str) -> bytes:
    return subprocess.run(["git", "show", f"{commit}:{path}"], check=True, capture_output=True).stdout


def main(commit: str) -> int:
    from saa.bench.classifier import _scene
    from saa.detect import candfeatures as cf
    from saa.detect.classifier import TreeModel

    tmp = Path(tempfile.mkdtemp()) / "old_candfeatures.py"
    tmp.write_bytes(_show(commit, "src/saa/detect/candfeatures.py"))
    spec = importlib.util.spec_from_file_location("old_candfeatures", tmp)
    assert spec is not None and spec.loader is not None
    old_cf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(old_cf)
    with np.load(io.BytesIO(_show(commit, "src/saa/data/candidate_classifier.npz"))) as z:
        old_m = TreeModel(z["feature"], z["threshold"], z["left"], z["right"], z["value"], float(z["bias"]),
                          tuple(str(n) for n in z["names"]))
    new_m = TreeModel.load()
    frames, xy, score = _scene()
    images = [frames[3], frames[2], frames[0]]
    chains = {commit[:10]: lambda: old_m.predict(old_cf.features(old_cf.patch_stack(images, xy), score, 3.0)),
              "this tree": lambda: new_m.predict(cf.features(cf.patch_stack(images, xy), score, 3.0))}
    times: dict[str, list[float]] = {k: [] for k in chains}
    for _ in range(15):
        for name, f in chains.items():
            t0 = time.process_time()
            for _ in range(20):
                f()
            times[name].append((time.process_time() - t0) / 20 * 1e3)
    for name, v in times.items():
        print(f"{name:12s} median {np.median(v):.2f} ms CPU, least {min(v):.2f} ms")
    a, b = (float(np.median(v)) for v in times.values())
    print(f"ratio of medians {a / b:.2f}; load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print("usage: classifier_cost_vs.py COMMIT", file=sys.stderr)
        raise SystemExit(2)
    raise SystemExit(main(sys.argv[1]))
