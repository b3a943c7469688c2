"""Hand-built truth for the evaluation tests."""

from __future__ import annotations

import numpy as np

from saa.io.flight import Truth


def straight_truth(n: int = 50, fps: float = 10.0, *, r0: float = 1000.0, r1: float = 100.0,
                   target_id: int = 1, x0: float = 20.0, y0: float = 30.0, vx: float = 0.5,
                   extra: dict | None = None) -> Truth:
    """One target moving right at ``vx`` px/frame, range falling linearly from r0 to r1."""
    f = np.arange(n)
    return Truth(f.astype(np.int64), f / fps, np.full(n, target_id, np.int64), x0 + vx * f,
                 np.full(n, y0), np.linspace(r0, r1, n), dict(extra or {}))


def concat(*ts: Truth) -> Truth:
    keys = set().union(*(t.extra for t in ts))
    return Truth(np.concatenate([t.frame for t in ts]), np.concatenate([t.time_s for t in ts]),
                 np.concatenate([t.target_id for t in ts]), np.concatenate([t.x for t in ts]),
                 np.concatenate([t.y for t in ts]), np.concatenate([t.range_m for t in ts]),
                 {k: np.concatenate([t.extra.get(k, np.full(len(t), np.nan)) for t in ts]) for k in keys})
