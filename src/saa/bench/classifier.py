"""Candidate classifier cost at 1024x768 (``saa bench --only classifier``).

One declared frame's work for 32 candidate peaks: their patch stacks (now, 1 and 3 frames
ago), the features of :func:`saa.detect.candfeatures.features` and the shipped model's
trees; the baseline is the rule gate's own test of the same peaks
(:meth:`DeclarationGate.measure`, stabilised frame only). The note splits the time. One core:
the BLAS thread pool is held to one thread while it runs (``threadpoolctl``, when installed;
OpenBLAS threads on these small products cost several times the CPU: 8.9 against 2.2 ms in one
run at load 10); the note says which.
"""

from __future__ import annotations

import time

import numpy as np

from . import BenchRow, time_ms

H, W, N = 768, 1024, 32


def _scene(seed: int = 0) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    base = 120.0 + 60.0 * yy / H + 20.0 * xx / W
    xy = np.column_stack([rng.uniform(40, W - 40, N), rng.uniform(40, H - 40, N)])
    frames = []
    for k in range(4):
        img = base + rng.normal(0.0, 3.0, (H, W))
        for x, y in xy:
            img[int(y) - 1:int(y) + 2, int(x) + k - 1:int(x) + k + 2] -= 30.0
        frames.append(np.clip(np.round(img), 0, 255).astype(np.uint8))
    score = np.sort(rng.uniform(0.01, 1.0, N))[::-1]
    return frames, xy, score


def run(quick: bool) -> list[BenchRow]:
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        return _run(quick, "BLAS threads as set")
    with threadpool_limits(limits=1):
        return _run(quick, "one BLAS thread")


def _run(quick: bool, threads: str) -> list[BenchRow]:
    from ..detect.candfeatures import features, patch_stack
    from ..detect.classifier import TreeModel
    from ..detect.declare import DeclarationGate

    frames, xy, score = _scene()
    gate = DeclarationGate()
    model = TreeModel.load()
    images = [frames[3], frames[2], frames[0]]               # now, 1 and 3 frames ago
    repeat = 10 if quick else 40
    stack = patch_stack(images, xy)
    X = features(stack, score, 3.0)

    def whole() -> object:
        return model.predict(features(patch_stack(images, xy), score, 3.0))

    c0 = time.process_time()
    t_all = time_ms(whole, repeat=repeat)
    cpu = (time.process_time() - c0) * 1e3 / (repeat + 3)
    t_cut = time_ms(lambda: patch_stack(images, xy), repeat=repeat)
    t_feat = time_ms(lambda: features(stack, score, 3.0), repeat=repeat)
    t_tree = time_ms(lambda: model.predict(X), repeat=repeat)
    t_rule = time_ms(lambda: gate.measure(frames[3], xy), repeat=repeat)
    return [BenchRow("classifier", f"classify {N} candidates ({len(model.feature)} trees, depth {model.depth})",
                     t_all, t_rule, note=f"cpu {cpu:.2f} ms; patches {t_cut:.2f} + features {t_feat:.2f} + trees {t_tree:.2f} ms; "
                     f"{threads}; baseline: the rule gate's test of the same peaks (stabilised frame only)")]
