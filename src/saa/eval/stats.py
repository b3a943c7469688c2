"""Confidence intervals for the numbers that evaluation reports.

Proportions (detection probability, encounter detection rate) get the Wilson score
interval; event rates (false alarms per hour) get the exact Poisson (Garwood) interval;
anything else (a mean declaration range) gets a percentile bootstrap.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats as _st

Z95 = 1.959963984540054


def wilson(successes: float, n: float, *, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    Parameters
    ----------
    successes, n : float
        Number of successes and of trials (``0 <= successes <= n``).
    z : float
        Normal quantile (1.96 for 95 %).

    Returns
    -------
    (lo, hi) : tuple of float
        The interval; ``(nan, nan)`` when ``n == 0``.

    Notes
    -----
    With :math:`\\hat p = s/n`,

    .. math:: \\frac{\\hat p + z^2/2n \\pm z\\sqrt{\\hat p(1-\\hat p)/n + z^2/4n^2}}{1 + z^2/n}

    (Wilson, J. Am. Stat. Assoc. 22, 1927). Unlike the normal approximation it stays
    inside [0, 1] and is not degenerate at 0 or n successes.

    Examples
    --------
    >>> lo, hi = wilson(0, 10)
    >>> lo, round(hi, 3)
    (0.0, 0.278)
    """
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"wilson: need 0 <= successes <= n, got {successes}, {n}")
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    z2 = z * z
    den = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def poisson_rate(count: float, exposure: float, *, level: float = 0.95) -> tuple[float, float, float]:
    """Rate of a Poisson count over an exposure, with the exact (Garwood) interval.

    Parameters
    ----------
    count : float
        Number of events (e.g. false alarms).
    exposure : float
        Exposure in the rate's unit (e.g. hours of flight); > 0.
    level : float
        Confidence level.

    Returns
    -------
    (rate, lo, hi) : tuple of float
        ``count / exposure`` and its interval; NaNs when ``exposure == 0``.

    Notes
    -----
    :math:`lo = \\chi^2_{\\alpha/2}(2k)/2T`, :math:`hi = \\chi^2_{1-\\alpha/2}(2k+2)/2T`
    (Garwood, Biometrika 28, 1936); ``lo = 0`` for ``k = 0``.

    Examples
    --------
    >>> r, lo, hi = poisson_rate(0, 1.0)
    >>> r, lo, round(hi, 3)
    (0.0, 0.0, 3.689)
    """
    if exposure < 0 or count < 0:
        raise ValueError(f"poisson_rate: need count >= 0 and exposure >= 0, got {count}, {exposure}")
    if exposure == 0:
        return (math.nan, math.nan, math.nan)
    a = 1.0 - level
    lo = 0.0 if count == 0 else float(_st.chi2.ppf(a / 2, 2 * count)) / 2
    hi = float(_st.chi2.ppf(1 - a / 2, 2 * count + 2)) / 2
    return (count / exposure, lo / exposure, hi / exposure)


def bootstrap(
    values: ArrayLike,
    stat: Callable[[np.ndarray], float] = np.mean,
    *,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Percentile bootstrap interval of ``stat`` over independent ``values``.

    Returns ``(stat(values), lo, hi)``; NaNs for an empty sample. NaN values are dropped.
    Seeded, so the same input gives the same interval.
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (math.nan, math.nan, math.nan)
    est = float(stat(v))
    if v.size == 1:
        return (est, est, est)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    boots = np.apply_along_axis(stat, 1, v[idx]) if stat is not np.mean else v[idx].mean(axis=1)
    a = (1.0 - level) / 2
    return (est, float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a)))
