"""Candidate classifier cost at 1024x768 (``saa bench --only classifier``).

One declared frame's work for 32 candidate peaks: the rule gate's figures (with the line
test on every peak), the features of :func:`saa.detect.classifier.candidate_features`
(patches, rings, motion against two earlier frames) and the shipped model's trees; the
baseline is the rule gate's own test of the same peaks (:meth:`DeclarationGate.measure`,
stabilised frame only). The note splits the classifier's time into figures, features and trees.
"""

from __future__ import annotations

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
    from ..detect.classifier import TreeModel, candidate_features
    from ..detect.declare import DeclarationGate

    frames, xy, score = _scene()
    gate = DeclarationGate()
    model = TreeModel.load()
    hist = {1: frames[2], 3: frames[0]}
    img = frames[3]
    repeat = 10 if quick else 40

    def figures() -> object:
        return gate.figures(img, xy, all_lines=True)

    ok, _, fig = gate.figures(img, xy, all_lines=True)

    def features() -> object:
        return candidate_features(img, xy, score, 3.0, fig, ok, hist)

    X = candidate_features(img, xy, score, 3.0, fig, ok, hist)

    def whole() -> object:
        o, _, f = gate.figures(img, xy, all_lines=True)
        return model.predict(candidate_features(img, xy, score, 3.0, f, o, hist))

    t_all = time_ms(whole, repeat=repeat)
    t_fig = time_ms(figures, repeat=repeat)
    t_feat = time_ms(features, repeat=repeat)
    t_tree = time_ms(lambda: model.predict(X), repeat=repeat)
    t_rule = time_ms(lambda: gate.measure(img, xy), repeat=repeat)
    return [BenchRow("classifier", f"classify {N} candidates ({len(model.feature)} trees, depth {model.depth})",
                     t_all, t_rule, note=f"figures {t_fig:.2f} + features {t_feat:.2f} + trees {t_tree:.2f} ms; "
                     f"baseline: the rule gate's test of the same peaks")]
