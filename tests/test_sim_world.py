"""The simulated world: one clock for leader, chair and radios, and its adapters to the loop's ports."""

from __future__ import annotations

import math

import pytest

from app.core.ports import Base, GroundTruthSource, UwbSource
from app.sim.path import LeaderPath
from app.sim.uwb import UwbSensorConfig
from app.sim.world import SimBase, SimConfig, SimUwbSource, SimWorld
from recorder.model import TICK_PERIOD_S, Command, GroundTruth


def standing_leader(x: float, y: float, seconds: float = 60.0) -> LeaderPath:
    n = round(seconds / 0.02) + 1
    return LeaderPath.from_samples("still", [x] * n, [y] * n, heading=[0.0] * n, speed=[0.0] * n)


def ideal_world(leader: LeaderPath | None = None, **kwargs: object) -> SimWorld:
    config = SimConfig(scenario="line", sensor=UwbSensorConfig.ideal(), **kwargs)  # type: ignore[arg-type]
    return SimWorld(config, leader)


def test_the_world_starts_with_the_chair_at_the_origin_and_the_leader_ahead():
    world = SimWorld(SimConfig(scenario="eight", seed=1))
    truth = world.ground_truth()
    assert isinstance(truth, GroundTruth)
    assert (truth.chair.x, truth.chair.y, truth.chair.yaw) == (0.0, 0.0, 0.0)
    assert (truth.leader.x, truth.leader.y) == pytest.approx((2.0, 0.0))
    assert world.leader_distance() == pytest.approx(2.0)
    assert world.time_s == 0.0
    assert world.leader_path.name == "eight"


def test_advance_is_idempotent_and_never_goes_back():
    world = SimWorld(SimConfig(scenario="line"))
    world.command(Command(0.5, 0.2))
    world.advance_to(1.0)
    state = world.chair
    world.advance_to(1.0)
    assert world.chair == state
    assert world.observe(1.0) is world.observe(1.0)
    with pytest.raises(ValueError, match="backwards"):
        world.advance_to(0.5)
    with pytest.raises(ValueError, match="backwards"):
        world.observe(0.9)


def test_observe_gives_each_radios_latest_reading_and_its_age():
    world = ideal_world(standing_leader(3.0, 0.0))
    assert not world.observe(0.0).radios[0].range_valid  # nothing sampled yet
    obs = world.observe(0.5)
    for reading in obs.radios:
        assert reading.range_valid and reading.aoa_valid
        assert 0.0 <= reading.age_s < 0.02 + 1e-9
        assert reading.stamp_ns == round((0.5 - reading.age_s) * 1e9)
    assert obs.stamp_ns == round(0.5e9)
    assert obs.r1 == pytest.approx(math.hypot(3.0 - 0.35, 0.25))
    assert obs.a1 == pytest.approx(math.atan2(-0.25, 2.65))
    assert obs.a2 == pytest.approx(-obs.a1)


def test_readings_do_not_depend_on_how_the_loop_steps_time():
    def run(step: float) -> list[tuple[float, float, float, float]]:
        world = SimWorld(SimConfig(scenario="line", seed=5), standing_leader(2.5, 0.4))
        out = []
        t = 0.0
        for k in range(1, round(10.0 / step) + 1):
            t = k * step
            obs = world.observe(t)
            if k % round(0.1 / step) == 0:
                out.append((obs.r1, obs.a1, obs.r2, obs.a2))
        return out

    fine, coarse = run(0.005), run(0.05)
    assert len(fine) == len(coarse)
    for a, b in zip(fine, coarse, strict=True):
        assert a == pytest.approx(b, nan_ok=True)


def test_radio_samples_see_the_leader_at_their_own_time():
    world = ideal_world()
    # The line: the leader walks along +x; a radio's range is the distance at its sample time.
    t = 10.0
    obs = world.observe(t)
    path = world.leader_path
    for reading, mount in zip(obs.radios, world.config.radios, strict=True):
        ts = t - reading.age_s
        lx, ly = path.position(ts)
        assert reading.range_m == pytest.approx(math.hypot(lx - mount.x, ly - mount.y), abs=1e-9)


def test_the_chair_moves_under_the_last_command():
    world = ideal_world(standing_leader(10.0, 0.0))
    world.command(Command(1.0, 0.0))
    world.advance_to(5.0)
    truth = world.ground_truth()
    assert truth.chair.x > 3.5
    assert truth.chair.y == pytest.approx(0.0)
    assert world.chair.v == pytest.approx(1.0, abs=1e-3)
    assert world.leader_distance() == pytest.approx(10.0 - truth.chair.x)
    world.command(Command(math.nan, 0.0))
    world.advance_to(8.0)
    assert world.chair.v == pytest.approx(0.0, abs=1e-3)


def test_the_world_is_done_when_the_path_ends():
    world = SimWorld(SimConfig(scenario="line", duration_s=2.0))
    assert not world.done
    world.advance_to(2.0)
    assert world.done


def test_same_seed_same_session():
    def session(seed: int) -> list[float]:
        world = SimWorld(SimConfig(scenario="random", seed=seed, duration_s=20.0))
        ranges = []
        for k in range(1000):
            t = k * TICK_PERIOD_S
            obs = world.observe(t)
            world.command(Command(0.6, 0.1 * math.sin(t)))
            ranges.append(obs.r1)
        return ranges

    assert session(2) == pytest.approx(session(2), nan_ok=True)
    assert session(2) != pytest.approx(session(3), nan_ok=True)


def test_adapters_implement_the_loop_ports():
    world = SimWorld(SimConfig(scenario="line", sensor=UwbSensorConfig.ideal()))
    source: UwbSource = SimUwbSource(world)
    base: Base = SimBase(world)
    truth: GroundTruthSource = world
    obs = source.read(0.5)
    assert world.time_s == 0.5
    assert obs.radios[0].range_valid
    base.apply(Command(1.0, 0.0), 1.0)  # the world first runs to 1.0 under the old (zero) command
    assert world.time_s == 1.0 and world.chair.x == 0.0
    source.read(2.0)
    assert world.chair.x > 0.2
    gt = truth.ground_truth()
    assert gt is not None and gt.chair.x == world.chair.x
    source.close()
    base.close()


def test_a_hardware_seed_keeps_the_radios_and_changes_only_the_run() -> None:
    """The same chair over runs: device constants from the hardware seed, noise from the run's seed."""
    own = SimWorld(SimConfig(scenario="line", seed=5))
    same = SimWorld(SimConfig(scenario="line", seed=5, hardware_seed=5))
    other_run = SimWorld(SimConfig(scenario="line", seed=6, hardware_seed=5))
    for a, b, c in zip(own.radios, same.radios, other_run.radios, strict=True):
        assert (a.bias_m, a.noise_std_m, a.aoa_offset_rad) == (b.bias_m, b.noise_std_m, b.aoa_offset_rad)
        assert (c.bias_m, c.noise_std_m, c.aoa_offset_rad) == (a.bias_m, a.noise_std_m, a.aoa_offset_rad)
    plain = SimWorld(SimConfig(scenario="line", seed=6))
    assert plain.radios[0].bias_m != other_run.radios[0].bias_m
    # hardware_seed == seed is the very same world, reading for reading
    for t in (0.5, 1.0, 3.0):
        own.advance_to(t)
        same.advance_to(t)
        assert own.observe(t) == same.observe(t)
