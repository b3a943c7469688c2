"""The proof on saa.sim flights (slow): the issue's goals hold, each for the stated reason."""

from __future__ import annotations

import pytest

from saa.bench.stabilise import IMAGE_GOAL_PX, IMU_GOAL_PX, residual_study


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
        assert set(rows[("cloudy", m)]["methods"]) <= {"prc+imu", "prc"}
        assert rows[("cloudy", m)]["methods"].get("prc+imu", 0) >= 0.5 * sum(rows[("cloudy", m)]["methods"].values())
    for sky in ("cloudy", "blue"):
        assert rows[(sky, "imu (FOG 0.005deg)")]["rms_px"] < IMU_GOAL_PX
        # the simulator's own IMU (0.02 deg white noise) is ~0.37 px per axis: worse than the FOG one
        assert rows[(sky, "imu")]["rms_px"] > rows[(sky, "imu (FOG 0.005deg)")]["rms_px"]
    # with cloud drift the image methods follow the clouds, the IMU the camera
    drift = {k[1].split(" (")[0]: v for k, v in rows.items() if "drift" in k[1]}
    assert drift["prc"]["rms_px"] < drift["prc"]["rms_att_px"]
    assert drift["imu"]["rms_att_px"] < drift["imu"]["rms_px"]
