"""The state alignment against the equations written out (saa.onboard.align)."""

import math

import numpy as np
import pytest

from saa.onboard.align import StateBuffer, euler_from_quaternion, wrap_pi


def _truth(tb):
    """A state that turns through +-pi: roll, pitch, yaw at boot time tb."""
    return 0.2 * math.sin(tb), 0.05 * math.cos(0.5 * tb), wrap_pi(3.0 + 0.4 * tb)


def _fill(buf, c, d_min, rng, hz=50.0, t_end=6.0):
    for k in range(int(t_end * hz)):
        tb = k / hz
        d = d_min + float(rng.exponential(0.01))
        if k == 10:
            d = d_min                      # one message at the smallest delay
        buf.add_attitude(tb, *_truth(tb), tb + c + d)


def test_offset_is_the_minimum_delay_estimate():
    rng = np.random.default_rng(1)
    buf = StateBuffer(link_latency_s=0.004)
    _fill(buf, c=1000.25, d_min=0.004, rng=rng)
    assert buf.offset_s == pytest.approx(1000.25, abs=1e-9)


def test_attitude_at_a_frame_is_interpolated_at_its_boot_time():
    rng = np.random.default_rng(2)
    c, cam = 500.0, 0.03
    buf = StateBuffer(camera_latency_s=cam, link_latency_s=0.002)
    _fill(buf, c=c, d_min=0.002, rng=rng)
    for t_local in (c + cam + 1.2345, c + cam + 3.9, c + cam + 5.0101):
        tb = t_local - cam - c
        k0 = math.floor(tb * 50)
        t0, t1 = k0 / 50, (k0 + 1) / 50
        a = (tb - t0) / (t1 - t0)
        r0, p0, y0 = _truth(t0)
        r1, p1, y1 = _truth(t1)
        yaw = wrap_pi(y0 + a * wrap_pi(y1 - y0))       # through the short way round
        att = buf.attitude_at(t_local)
        assert att.roll == pytest.approx(r0 + a * (r1 - r0), abs=1e-12)
        assert att.pitch == pytest.approx(p0 + a * (p1 - p0), abs=1e-12)
        assert wrap_pi(att.yaw - yaw) == pytest.approx(0.0, abs=1e-12)


def test_extrapolation_is_bounded_and_gaps_give_nothing():
    buf = StateBuffer(max_extrapolate_s=0.1, max_gap_s=0.5)
    for tb in (0.0, 0.1, 0.2):
        buf.add_attitude(tb, tb, 0.0, 0.0, tb + 10.0)
    assert buf.attitude_at(10.0 + 0.25).roll == pytest.approx(0.25)     # 50 ms past the last sample
    for tb in (1.5, 1.6):
        buf.add_attitude(tb, tb, 0.0, 0.0, tb + 10.0)
    assert buf.attitude_at(10.0 + 0.9) is None                           # inside the 1.3 s gap
    assert buf.attitude_at(10.0 - 0.1) is None                           # before the first sample
    assert buf.attitude_at(10.0 + 1.68).roll == pytest.approx(1.68)      # extrapolated 80 ms
    assert buf.attitude_at(10.0 + 1.75) is None                          # 150 ms past: stale


def test_reboot_starts_again():
    buf = StateBuffer()
    for tb in np.arange(0, 100, 0.5):
        buf.add_attitude(float(tb), 1.0, 0.0, 0.0, float(tb) + 7.0)
    buf.add_attitude(0.2, 2.0, 0.0, 0.0, 200.0)
    assert buf.reboots == 1 and buf.offset_s == pytest.approx(199.8)
    assert buf.attitude_at(200.01).roll == 2.0


def test_quaternion_to_euler_agrees_with_the_rotation_matrix():
    rng = np.random.default_rng(3)
    for _ in range(50):
        r, p, y = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
        # q = qz(y) qy(p) qx(r): the Z-Y-X (yaw, pitch, roll) body-to-NED rotation
        cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2),
                                  math.cos(y / 2), math.sin(y / 2))
        w = cr * cp * cy + sr * sp * sy
        x = sr * cp * cy - cr * sp * sy
        yq = cr * sp * cy + sr * cp * sy
        z = cr * cp * sy - sr * sp * cy
        assert euler_from_quaternion(w, x, yq, z) == pytest.approx((r, p, y), abs=1e-9)


def test_utc_follows_the_boot_clock():
    buf = StateBuffer()
    buf.add_time(10.0, 1.7e9, 110.0)
    buf.add_attitude(10.5, 0.0, 0.0, 0.0, 110.6)
    assert buf.utc_at(110.0 + 2.0) == pytest.approx(1.7e9 + 2.0)
