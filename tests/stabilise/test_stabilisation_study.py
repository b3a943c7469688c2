"""The proof on saa.sim flights (slow): the issue's goals hold, each for the stated reason."""

from __future__ import annotations

import pytest

from saa.bench.stabilise import IMAGE_GOAL_PX, IMU_GOAL_PX, residual_study
from saa.stabilise import StabiliseConfig


@pytest.mark.slow
def test_goals_on_simulated_jitter():
    rows = {(r["sky"], r["method"]): r for r in residual_study(24, seed=1, source="sim")}
    none = rows[("cloudy", "none")]["rms_px"]
    assert none > 1.0  # the flight does jitter
    for m in ("prc", "flow", "auto"):  # image methods on clouds
        assert rows[("cloudy", m)]["rms_px"] < IMAGE_GOAL_PX
        assert rows[("cloudy", m)]["ok_frac"] == 1.0
    for m in ("prc", "flow"):  # blue sky: they say they cannot
        assert rows[("blue", m)]["ok_frac"] == 0.0
    for m in ("auto", "auto (FOG 0.005deg)"):  # fallback to inertial on every blue-sky frame
        assert set(rows[("blue", m)]["methods"]) == {"imu"}
        img = StabiliseConfig().auto_image
        assert set(rows[("cloudy", m)]["methods"]) <= {f"{img}+imu", img}
        assert rows[("cloudy", m)]["methods"].get(f"{img}+imu", 0) >= 0.5 * sum(rows[("cloudy", m)]["methods"].values())
    for sky in ("cloudy", "blue"):
        assert rows[(sky, "imu (FOG 0.005deg)")]["rms_px"] < IMU_GOAL_PX
        # the simulator's own IMU (0.02 deg white noise) is ~0.37 px per axis: worse than the FOG one
        assert rows[(sky, "imu")]["rms_px"] > rows[(sky, "imu (FOG 0.005deg)")]["rms_px"]
    # with cloud drift the image methods follow the clouds, the IMU the camera
    drift = {k[1].split(" (")[0]: v for k, v in rows.items() if "drift" in k[1]}
    assert drift["prc"]["rms_px"] < drift["prc"]["rms_att_px"]
    assert drift["imu"]["rms_att_px"] < drift["imu"]["rms_px"]


def test_fault_summary_counts_the_warnings_that_name_each_fault():
    from saa.bench.stabilise import fault_named, format_fault_summary

    def row(fault, warnings, rms):
        return {"fault": fault, "warnings": warnings, "rms_px": rms}

    s0 = [row("none", [], 0.1), row("bias", ["stabilise: IMU fault: bias: attitude drifting 0.71 deg/s"], 0.2)]
    s1 = [row("none", ["stabilise: IMU mounting (boresight) error of about 1.2 deg"], 0.3),
          row("bias", ["stabilise: IMU fault: disagrees with the image (cause not identified)"], 0.4)]
    assert [fault_named(r) for r in s0] == [True, True] and [fault_named(r) for r in s1] == [False, False]
    text = format_fault_summary({0: s0, 1: s1})
    assert "none                 1/2          0.200   0.300" in text
    assert "bias                 1/2          0.300   0.400" in text
