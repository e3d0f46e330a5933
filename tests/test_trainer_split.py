"""Splits that do not leak, normalization from training pairs only, and left-right mirroring."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from app.sim.demonstrator import Demonstrator
from app.sim.geometry import DEFAULT_MOUNTS
from recorder.model import Observation, UwbReading
from recorder.reader import read_session
from tests.test_trainer_helpers import demo, make_tick, quick, reading, write_ticks
from trainer.config import TrainConfig
from trainer.dataset import Dataset, DatasetConfig, build_dataset
from trainer.features import mirror_features, mirror_targets, mounts_symmetric
from trainer.normalization import Normalization
from trainer.split import Split, chronological_split, random_split, shared_tick_count
from trainer.train import train, train_on


@pytest.fixture(scope="module")
def windows20() -> Dataset:
    return build_dataset([demo(), demo(seed=1, duration_s=30.0)], DatasetConfig(inputs="RA", window=20))


def test_chronological_split_keeps_a_window_between_train_and_test(windows20: Dataset) -> None:
    ds = windows20
    split = chronological_split(ds, 0.2)
    assert len(set(split.train) | set(split.test) | set(split.gap)) == len(ds)
    assert not set(split.train) & set(split.test)
    for s in (0, 1):
        train_rows = ds.row[split.train][ds.session[split.train] == s]
        test_rows = ds.row[split.test][ds.session[split.test] == s]
        n = (ds.session == s).sum()
        assert len(test_rows) == math.ceil(0.2 * n)  # the last fifth of each session's pairs
        assert train_rows.max() + 20 <= test_rows.min()  # a whole window between the parts
    assert shared_tick_count(ds, split.train, split.test) == 0
    assert 0 < len(split.gap) <= 2 * 20


def test_time_blocks_put_a_test_part_at_the_end_of_each_block(windows20: Dataset) -> None:
    ds = windows20
    split = chronological_split(ds, 0.2, blocks=4)
    assert shared_tick_count(ds, split.train, split.test) == 0
    mine = np.flatnonzero(ds.session == 0)  # in time order
    for block in np.array_split(mine, 4):  # each quarter of the session ends in its own test part
        n_test = math.ceil(0.2 * len(block))
        assert set(block[-n_test:]) <= set(split.test)
        assert not set(block[:-n_test]) & set(split.test)


def test_a_random_split_of_overlapping_windows_leaks(windows20: Dataset) -> None:
    """Random: nearly every test window shares ticks with training windows, and a model that only
    memorises (1-nearest-neighbour on the window's mean: windows a tick apart have nearly the same
    mean and nearly the same command) looks many times better than it is."""
    ds = windows20
    shuffled = random_split(ds, 0.2, seed=0)
    timed = chronological_split(ds, 0.2)
    assert shared_tick_count(ds, shuffled.train, shuffled.test) > 0.95 * len(shuffled.test)
    assert shared_tick_count(ds, timed.train, timed.test) == 0

    def nearest_neighbour_mse(split: Split) -> float:
        x = ds.windows(np.arange(len(ds))).mean(axis=1)
        x = (x - x[split.train].mean(0)) / x[split.train].std(0)
        a, b = x[split.train], x[split.test]
        d = (b**2).sum(1)[:, None] + (a**2).sum(1)[None, :] - 2 * b @ a.T
        pred = ds.target[split.train][d.argmin(1)]
        return float(((pred - ds.target[split.test]) ** 2).mean())

    leaky, honest = nearest_neighbour_mse(shuffled), nearest_neighbour_mse(timed)
    assert leaky < 0.2 * honest, (leaky, honest)


def test_normalization_is_fitted_on_the_training_pairs_only() -> None:
    # the leader drifts away: the test part's ranges are larger than anything in training
    ticks = [
        make_tick(i, radios=(reading(1.0 + 0.004 * i, 0.01), reading(1.1 + 0.004 * i, -0.01)))
        for i in range(1000)
    ]
    path = write_ticks("drift.mcap", ticks)
    result = train([path], TrainConfig(model="mlp", preset="paper", epochs=1))
    ds = build_dataset([path], DatasetConfig(inputs="RA", window=1))
    split = chronological_split(ds, 0.2)
    fitted = Normalization.fit(ds.windows(split.train), ds.target[split.train])
    assert result.artifact.normalization == fitted
    everything = Normalization.fit(ds.windows(np.arange(len(ds))), ds.target)
    assert result.artifact.normalization.x_mean[0] < everything.x_mean[0] - 0.3


def test_mirroring_swaps_the_radios_and_negates_angles_and_omega() -> None:
    x = np.array([[2.0, 2.5, 0.3, -0.1]])
    np.testing.assert_array_equal(mirror_features(x, "RA"), [[2.5, 2.0, 0.1, -0.3]])
    np.testing.assert_array_equal(mirror_features(x[:, :2], "R"), [[2.5, 2.0]])
    np.testing.assert_array_equal(mirror_features(x[:, 2:], "A"), [[0.1, -0.3]])
    np.testing.assert_array_equal(mirror_targets(np.array([[0.8, 0.4]])), [[0.8, -0.4]])
    windows = np.random.default_rng(0).normal(size=(5, 7, 4)).astype(np.float32)
    np.testing.assert_array_equal(mirror_features(mirror_features(windows, "RA"), "RA"), windows)


def test_a_mirrored_observation_is_what_the_radios_see_of_the_mirrored_world() -> None:
    one, two = DEFAULT_MOUNTS
    for px, py in [(2.0, 0.7), (1.5, -1.1), (3.0, 0.0)]:
        seen = [*one.measure(px, py), *two.measure(px, py)]  # (r1, a1, r2, a2)
        mirror = [*one.measure(px, -py), *two.measure(px, -py)]
        x = np.array([[seen[0], seen[2], seen[1], seen[3]]])
        np.testing.assert_allclose(
            mirror_features(x, "RA"), [[mirror[0], mirror[2], mirror[1], mirror[3]]], atol=1e-12
        )


def test_the_demonstrator_turns_the_other_way_in_a_mirrored_world() -> None:
    """Mirroring is a valid augmentation only if a mirrored demonstration is one: it is for ours."""
    arrays = read_session(demo(duration_s=30.0, seed=2))
    left, right = Demonstrator(mounts=DEFAULT_MOUNTS), Demonstrator(mounts=DEFAULT_MOUNTS)
    left.reset()
    right.reset()
    worst = 0.0
    for row in range(len(arrays)):
        obs = arrays.tick(row).observation
        a, b = obs.radios
        flipped = Observation(
            (
                UwbReading(b.range_m, -b.aoa_rad, b.range_valid, b.aoa_valid, b.age_s, b.stamp_ns),
                UwbReading(a.range_m, -a.aoa_rad, a.range_valid, a.aoa_valid, a.age_s, a.stamp_ns),
            ),
            obs.stamp_ns,
        )
        c, m = left.step(obs), right.step(flipped)
        worst = max(worst, abs(c.v - m.v), abs(c.omega + m.omega))
    assert worst < 1e-9


def test_mirroring_applies_to_the_fitted_part_only() -> None:
    plain = train([demo()], quick("mlp", mirror=False, epochs=2))
    mirrored = train([demo()], quick("mlp", mirror=True, epochs=2))
    assert mirrored.mirrored and not plain.mirrored
    assert mirrored.n_fit == 2 * plain.n_fit
    assert (mirrored.n_train, mirrored.n_test, mirrored.n_val) == (plain.n_train, plain.n_test, plain.n_val)
    norm = mirrored.artifact.normalization  # symmetric statistics: mirrored copies were fitted
    assert norm.x_mean[0] == pytest.approx(norm.x_mean[1], abs=1e-6)
    assert norm.x_mean[2] == pytest.approx(-norm.x_mean[3], abs=1e-6)
    assert norm.y_mean[1] == pytest.approx(0.0, abs=1e-6)


def test_lopsided_radio_mounts_are_not_mirrored() -> None:
    lopsided = '[{"x": 0.35, "y": 0.25, "yaw": 0.0}, {"x": 0.0, "y": -0.1, "yaw": 0.3}]'
    assert mounts_symmetric({"radio_mounts": lopsided}) is False
    assert mounts_symmetric({}) is None
    path = write_ticks("lopsided.mcap", [make_tick(i) for i in range(300)], mounts=lopsided)
    ds = build_dataset([path], quick("mlp").dataset_config())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = train_on(ds, quick("mlp", epochs=1))
    assert not result.mirrored
    assert any("not mirroring" in str(w.message) for w in caught)
