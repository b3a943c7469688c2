"""Gating and global-nearest-neighbour assignment (lean path).

Notes
-----
Same problem as Stone Soup's ``GNNWith2DAssignment`` over a
``DistanceHypothesiser`` with the Mahalanobis measure: each track ``i`` may take
one detection ``j`` with cost ``d_ij = sqrt(nu^T S_i^-1 nu)`` when
``d_ij < gate``, or the "missed" hypothesis at cost ``gate``; the assignment
minimising the total cost is found with the augmented matrix
``[D | diag(gate)]`` (off-diagonal missed entries infeasible) and
``scipy.optimize.linear_sum_assignment`` (Jonker-Volgenant).

For 2 degrees of freedom the chi-square gate has a closed form:
``P(d^2 < g^2) = 1 - exp(-g^2 / 2)``, so ``g = sqrt(-2 ln(1 - p_gate))``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment


def gate_distance(p_gate: float) -> float:
    """Mahalanobis gate for a 2-D measurement holding probability ``p_gate``.

    Examples
    --------
    >>> round(gate_distance(1 - math.exp(-4.5)), 12)
    3.0
    """
    return math.sqrt(-2.0 * math.log1p(-p_gate))


def gnn_assign(dist: NDArray[np.float64], gate: float) -> NDArray[np.int64]:
    """Assign detections to tracks: ``(n,)`` column index per row, -1 for missed.

    Parameters
    ----------
    dist : (n, m) float64
        Mahalanobis distances (inf where not gateable).
    gate : float
        Gate distance, also the cost of a missed detection.
    """
    n, m = dist.shape
    out = np.full(n, -1, np.int64)
    if n == 0 or m == 0:
        return out
    rows = np.flatnonzero(np.any(dist < gate, axis=1))
    if len(rows) == 0:
        return out
    r = len(rows)
    cost = np.full((r, m + r), np.inf)
    sub = dist[rows]
    cost[:, :m] = np.where(sub < gate, sub, np.inf)
    cost[np.arange(r), m + np.arange(r)] = gate
    ri, ci = linear_sum_assignment(cost)
    hit = ci < m
    out[rows[ri[hit]]] = ci[hit]
    return out
