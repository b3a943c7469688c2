"""The matched pre-filter of the measurement model (``tbd.measurement.matched_px``): the kernel
and the correlation against the sums written out, the tile-local filter's likelihood on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.errors import ConfigError
from saa.tbd.base import TBDConfig
from saa.tbd.local import LocalHMMFilter, positive_scale
from saa.tbd.measurement import MeasurementConfig, matched_kernel, matched_output


def _kernel_ref(s: float) -> list[float]:
    h = math.ceil(2.0 * s)
    w = [math.exp(-o * o / (2.0 * s * s)) for o in range(-h, h + 1)]
    return [v / sum(w) for v in w]


def _matched_ref(Y: np.ndarray, s: float) -> np.ndarray:
    """``Y_m(p) = sum_{a,b} k(a) k(b) Y(p + (a, b))``, zero outside the image, pixel by pixel."""
    k = _kernel_ref(s)
    h = len(k) // 2
    H, W = Y.shape
    out = np.zeros((H, W))
    for i in range(H):
        for j in range(W):
            acc = 0.0
            for a in range(-h, h + 1):
                for b in range(-h, h + 1):
                    if 0 <= i + a < H and 0 <= j + b < W:
                        acc += k[a + h] * k[b + h] * float(Y[i + a, j + b])
            out[i, j] = acc
    return out


@pytest.mark.parametrize("s", [0.5, 0.7, 1.3])
def test_matched_kernel_and_output_equal_the_sums_written_out(rng, s: float) -> None:
    np.testing.assert_allclose(matched_kernel(s), _kernel_ref(s), rtol=1e-6)
    Y = np.abs(rng.normal(0.0, 1.0, (13, 17))).astype(np.float32)
    Y[rng.random(Y.shape) < 0.4] = 0.0                     # gated clutter: exact zeros
    got = matched_output(Y, s)
    assert got.dtype == np.float32 and got.shape == Y.shape
    np.testing.assert_allclose(got, _matched_ref(Y, s), rtol=1e-5, atol=1e-6)
    buf = np.empty_like(Y)
    assert matched_output(Y, s, buf) is buf and np.array_equal(buf, got)


def test_local_filter_likelihood_is_the_model_on_the_matched_output(rng) -> None:
    """``b = exp(clip(mu (Y_m - m+) / s+ - mu^2 / 2, -c, min(c, llr_max)))`` on ``Y_m``."""
    mc = MeasurementConfig(matched_px=0.7)
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16, measurement=mc), (32, 48))
    Y = np.abs(rng.normal(0.0, 1.0, (32, 48))).astype(np.float32)
    Y[10, 20] += 8.0
    b = f._measure(Y)[0].astype(np.float64)
    Ym = _matched_ref(Y, 0.7).astype(np.float32)
    m, s = positive_scale(Ym, stride_px=max(1, mc.stride_px // 2), clip_sigma=mc.clip_sigma)
    mu = mc.snr
    want = np.exp(np.clip(mu * (Ym.astype(np.float64) - m) / s - mu * mu / 2, -mc.clip, min(mc.clip, mc.llr_max)))
    np.testing.assert_allclose(b, want, rtol=1e-4)
    # off (the default): the single-pixel model on Y itself
    f0 = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), (32, 48))
    m0, s0 = positive_scale(Y, stride_px=max(1, mc.stride_px // 2), clip_sigma=mc.clip_sigma)
    want0 = np.exp(np.clip(mu * (Y.astype(np.float64) - m0) / s0 - mu * mu / 2, -mc.clip, mc.llr_max))
    np.testing.assert_allclose(f0._measure(Y)[0].astype(np.float64), want0, rtol=1e-4)


def test_the_matched_peak_depends_less_on_the_pixel_phase() -> None:
    """The peak pixel of a blurred point holds a share of its light set by its pixel phase; the
    matched output's peak less so (Gaussian PSF sigma 0.65 px, pixel-integrated: 1.60 against 1.32)."""
    from scipy.special import erf

    def image(cx: float, cy: float) -> np.ndarray:
        e = np.arange(-0.5, 16.0)                          # pixel edges
        fx = np.diff(0.5 * erf((e - cx) / (0.65 * math.sqrt(2))))
        fy = np.diff(0.5 * erf((e - cy) / (0.65 * math.sqrt(2))))
        return np.outer(fy, fx).astype(np.float32)

    centre, corner = image(8.0, 8.0), image(8.5, 8.5)
    assert centre.max() / corner.max() > 1.55               # single pixels: 0.31 against 0.19
    mc, mk = matched_output(centre, 0.7).max(), matched_output(corner, 0.7).max()
    assert 1.0 < mc / mk < 1.35


@pytest.mark.parametrize("v", [0.1, 5.0, -1.0])
def test_bad_matched_px_is_a_config_error(v: float) -> None:
    with pytest.raises(ConfigError, match="matched_px"):
        MeasurementConfig(matched_px=v)


def _flight(kind: str, matched: float, **kw) -> dict:
    from saa.cli.clutter import run_flight, score_flight
    from saa.sim import make_scenario

    name = "head-on" if kind == "target" else "no-intruder"
    scn = make_scenario(name, width=320, height=240, **kw)
    over = {"tbd": {"measurement": {"matched_px": matched}}}
    fl = run_flight(scn, 11, ("after",), overrides=over)
    return score_flight(fl, "after", 4.0, 30, (2, 3))


def test_a_dim_point_target_is_declared_with_the_matched_model_and_missed_without() -> None:
    """SNR 2.5 (peak pixel), 1 px of jitter, clear sky, 320x240, 10 s, threshold 4 and the
    2-of-3 rule: the default declares none of the 120 frames after the warm-up; the matched model
    holds the target from 7.9 s on (60 frames), with no false declaration."""
    kw = {"snr": 2.5, "jitter_px": 1.0, "clouds": 0.0, "duration_s": 10.0}
    off, on = _flight("target", 0.0, **kw), _flight("target", 0.7, **kw)
    assert off["vis"] == on["vis"] == 120
    assert off["tp"] <= 6
    assert on["tp"] >= 50 and on["decl_s"] < 9.0
    assert on["fa"] == 0


def test_a_target_free_cloudy_sky_stays_silent_with_the_matched_model() -> None:
    s = _flight("free", 0.7, jitter_px=1.0, clouds=0.6, duration_s=20.0)
    assert s["fa"] == 0
