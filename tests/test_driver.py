"""Driver model: follows speed traces, anti-windup, holds the car at standstill."""

from __future__ import annotations

import numpy as np
import pytest

from virtual_bench.driver import DriverGains, SpeedFollower
from virtual_bench.plant.parameters import PlantParameters
from virtual_bench.profile import Profile
from virtual_bench.scenario import Scenario
from virtual_bench.simulator import Simulator


def test_follows_speed_steps_up_and_down() -> None:
    speed = Profile(
        [0.0, 5.0, 15.0, 25.0, 30.0], [40 / 3.6, 40 / 3.6, 70 / 3.6, 70 / 3.6, 50 / 3.6]
    )
    scenario = Scenario(name="follow", duration=45.0, speed=speed, initial_speed=40 / 3.6)
    tr = Simulator(scenario).run()
    ref = np.array([speed(t) for t in tr["t"]])
    err = tr["vehicle_speed"] - ref
    assert np.abs(err[tr["t"] < 4.0]).max() < 0.05  # bumpless start (preview 0.5 s)
    assert np.abs(err).max() < 1.5  # within 5.4 km/h while accelerating, shifting, braking
    settled = tr["t"] > 38.0
    assert np.abs(err[settled]).max() < 0.1
    assert tr["brake_torque"].max() > 0.0  # it braked to slow down


def test_anti_windup_limits_overshoot_after_saturation() -> None:
    # A reference the car cannot follow (0 -> 100 km/h in 2 s) saturates the throttle.
    speed = Profile([0.0, 2.0], [0.0, 100 / 3.6])
    scenario = Scenario(name="windup", duration=30.0, speed=speed)
    tr = Simulator(scenario).run()
    assert tr["throttle"][(tr["t"] > 1.0) & (tr["t"] < 4.0)].max() == pytest.approx(100.0)
    overshoot = tr["vehicle_speed"].max() - 100 / 3.6
    assert overshoot < 1.0  # < 3.6 km/h: the integrator did not wind up


def test_holds_car_at_standstill() -> None:
    follower = SpeedFollower(Profile.constant(0.0), PlantParameters(), DriverGains())
    throttle, brake = follower.command(0.0, 0.0, 0.05, 0.015, 1)
    assert throttle == 0.0 and brake > 0.0
    scenario = Scenario(
        name="hold", duration=5.0, speed=Profile.constant(0.0), grade=Profile.constant(0.05)
    )
    tr = Simulator(scenario).run()
    assert np.abs(tr["vehicle_speed"]).max() < 0.05


def test_feed_forward_raises_throttle_with_the_load() -> None:
    follower = SpeedFollower(Profile.constant(60 / 3.6), PlantParameters(), DriverGains())
    flat = follower.command(0.0, 60 / 3.6, 0.0, 0.015, 3)[0]
    follower.integral = 0.0
    hill = follower.command(0.0, 60 / 3.6, 0.05, 0.015, 3)[0]
    assert hill > flat + 10.0
