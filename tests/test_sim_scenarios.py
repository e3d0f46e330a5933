"""Leader scenarios: deterministic per seed, the paper's three experiments pinned, CSV paths validated."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from app.sim.path import PATH_SAMPLE_DT_S, LeaderPath, load_leader_csv
from app.sim.scenarios import (
    EIGHT_RADIUS_M,
    LINE_LENGTH_M,
    RANDOM_DURATION_S,
    SCENARIOS,
    SQUARE_SIDE_M,
    STAND_END_S,
    STAND_START_S,
    make_leader_path,
)
from app.sim.seeding import Stream, stream_rng


def arrays(path: LeaderPath) -> dict[str, np.ndarray]:
    t, x, y, h, v = path.arrays()
    return {"t": t, "x": x, "y": y, "h": h, "v": v}


def walking(a: dict[str, np.ndarray]) -> np.ndarray:
    return a["v"] > 1e-6


# --- determinism -------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SCENARIOS)
def test_same_seed_same_path(name: str):
    a = make_leader_path(name, 7).arrays()
    b = make_leader_path(name, 7).arrays()
    for u, w in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, w)


def test_random_differs_across_seeds():
    paths = [make_leader_path("random", seed) for seed in range(5)]
    ends = {(round(p.position(60.0)[0], 6), round(p.position(60.0)[1], 6)) for p in paths}
    assert len(ends) == 5


def test_corners_are_random_walks_joined_by_turns_in_place():
    paths = [make_leader_path("corners", seed, 120.0) for seed in range(3)]
    assert len({round(p.position(60.0)[0], 6) for p in paths}) == 3
    for path in paths:
        assert path.duration_s == pytest.approx(120.0)
        t = np.arange(0.0, 120.0, 0.02)
        speed = np.array([path.speed(x) for x in t])
        heading = np.unwrap([path.heading(x) for x in t])
        assert speed.max() <= 1.2 + 1e-9
        standing = speed < 1e-9
        # the heading changes only while standing (straight walks), by 45-135° a stop
        turning = np.abs(np.diff(heading)) > 1e-9
        assert not (turning & ~standing[1:]).any()
        edges = np.flatnonzero(np.diff(standing.astype(int)) != 0)
        turns = [abs(heading[b] - heading[a]) for a, b in zip(edges[1::2], edges[2::2], strict=False)]
        assert turns and all(math.radians(44.9) <= x <= math.radians(135.1) for x in turns)


def test_seed_streams_are_children_of_one_seed_sequence():
    children = np.random.SeedSequence(11).spawn(len(Stream))
    for stream in Stream:
        expected = np.random.Generator(np.random.PCG64(children[stream])).random(4)
        np.testing.assert_array_equal(stream_rng(11, stream).random(4), expected)
    with pytest.raises(ValueError, match="non-negative"):
        stream_rng(-1, Stream.SCENARIO)


# --- the pinned experiments --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["eight", "square", "line"])
def test_pinned_paths_start_ahead_of_the_chair_and_walk_at_one_metre_per_second(name: str):
    path = make_leader_path(name, 0)
    a = arrays(path)
    assert path.position(0.0) == pytest.approx((2.0, 0.0))
    assert a["h"][0] == 0.0
    assert a["v"].max() == pytest.approx(1.0, abs=1e-9)
    cruise = a["v"][walking(a)]
    assert np.median(cruise) == pytest.approx(1.0, abs=1e-9)
    # Standing at the start and at the end.
    assert a["v"][: round(STAND_START_S / PATH_SAMPLE_DT_S)].max() == 0.0
    assert a["v"][-round(STAND_END_S / PATH_SAMPLE_DT_S) :].max() == 0.0
    # The speed follows the path: the steps agree with the speeds.
    steps = np.hypot(np.diff(a["x"]), np.diff(a["y"])) / PATH_SAMPLE_DT_S
    assert np.abs(steps - 0.5 * (a["v"][1:] + a["v"][:-1])).max() < 0.03


def test_eight_is_two_loops_of_three_metres():
    path = make_leader_path("eight", 0, start_distance_m=2.0)
    a = arrays(path)
    assert path.length_m == pytest.approx(4 * math.pi * EIGHT_RADIUS_M, abs=1e-3)
    assert a["x"].min() == pytest.approx(2.0 - 3.0, abs=1e-3)
    assert a["x"].max() == pytest.approx(2.0 + 3.0, abs=1e-3)
    assert a["y"].min() == pytest.approx(-6.0, abs=1e-3)
    assert a["y"].max() == pytest.approx(6.0, abs=1e-3)
    # Every point lies on one of the two circles, centred at (2, 3) and (2, -3).
    on_left = np.abs(np.hypot(a["x"] - 2.0, a["y"] - 3.0) - 3.0)
    on_right = np.abs(np.hypot(a["x"] - 2.0, a["y"] + 3.0) - 3.0)
    assert np.minimum(on_left, on_right).max() < 1e-6
    # Left loop first (counter-clockwise: y goes up first), back at the start heading +x.
    assert a["y"][np.argmax(a["x"] > 4.0)] > 0.0
    assert path.position(path.duration_s) == pytest.approx((2.0, 0.0), abs=1e-6)
    assert path.duration_s == pytest.approx(STAND_START_S + 4 * math.pi * 3.0 + 1.0 + STAND_END_S, abs=0.05)


def test_square_has_eight_metre_sides_sharp_corners_and_pauses():
    path = make_leader_path("square", 0, start_distance_m=2.0)
    a = arrays(path)
    assert path.length_m == pytest.approx(4 * SQUARE_SIDE_M, abs=1e-6)
    assert (a["x"].min(), a["x"].max(), a["y"].min(), a["y"].max()) == pytest.approx((2, 10, 0, 8), abs=1e-6)
    # Every point is on the square's outline.
    on_edge = np.minimum.reduce(
        [np.abs(a["y"]), np.abs(a["x"] - 10.0), np.abs(a["y"] - 8.0), np.abs(a["x"] - 2.0)]
    )
    assert on_edge.max() < 1e-9
    # The leader stops and turns on the spot at the three corners: the heading changes only there.
    moving = walking(a)
    turning = np.abs(np.diff(np.unwrap(a["h"]))) > 1e-9
    assert not np.any(turning & moving[1:])
    for corner in [(10.0, 0.0), (10.0, 8.0), (2.0, 8.0)]:
        at = np.hypot(a["x"] - corner[0], a["y"] - corner[1]) < 1e-9
        assert at.sum() * PATH_SAMPLE_DT_S >= 1.0
    assert np.unwrap(a["h"])[-1] == pytest.approx(3 * math.pi / 2)


def test_line_is_thirty_metres_straight():
    path = make_leader_path("line", 0, start_distance_m=2.0)
    a = arrays(path)
    assert path.length_m == pytest.approx(LINE_LENGTH_M, abs=1e-6)
    assert np.abs(a["y"]).max() == 0.0
    assert a["x"][-1] == pytest.approx(32.0)
    assert path.duration_s == pytest.approx(STAND_START_S + LINE_LENGTH_M + 1.0 + STAND_END_S, abs=0.05)


def test_start_distance_moves_the_start():
    assert make_leader_path("line", 0, start_distance_m=3.5).position(0.0) == (3.5, 0.0)


# --- random ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_random_walks_like_the_papers_demonstrations(seed: int):
    path = make_leader_path("random", seed)
    a = arrays(path)
    assert path.duration_s == pytest.approx(RANDOM_DURATION_S)
    assert a["v"].min() >= 0.0
    assert a["v"].max() <= 1.4 + 1e-9
    assert path.position(0.0) == (2.0, 0.0)
    # Stops of at least a second happen.
    stopped = a["v"] < 1e-6
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], stopped.astype(int), [0]]))))[::2]
    assert runs.max() * PATH_SAMPLE_DT_S >= 1.0


def test_random_turns_both_ways_over_a_few_seeds():
    rates = np.concatenate([np.diff(np.unwrap(arrays(make_leader_path("random", s))["h"])) for s in range(4)])
    assert rates.max() > 0.0 > rates.min()


def test_random_duration_is_configurable():
    assert make_leader_path("random", 0, 30.0).duration_s == pytest.approx(30.0)


def test_duration_cuts_or_extends_a_pinned_path():
    line = make_leader_path("line", 0)
    short = make_leader_path("line", 0, 10.0)
    assert short.duration_s == pytest.approx(10.0)
    assert short.position(10.0) == pytest.approx(line.position(10.0))
    long = make_leader_path("line", 0, 60.0)
    assert long.duration_s == pytest.approx(60.0)
    assert long.position(59.0) == pytest.approx(line.position(line.duration_s))
    assert long.speed(50.0) == 0.0
    with pytest.raises(ValueError, match="positive"):
        make_leader_path("line", 0, 0.0)


def test_unknown_scenario_names_the_valid_ones():
    names = r"eight, line, random, spiral, square, stopgo, walk, weave"
    with pytest.raises(ValueError, match=rf"unknown scenario 'circle'.*{names}.*\.csv"):
        make_leader_path("circle", 0)


# --- interpolation -----------------------------------------------------------------------------------


def test_position_interpolates_and_holds_outside_the_path():
    path = LeaderPath.from_samples(
        "p", [0.0, 1.0, 1.0], [0.0, 0.0, 2.0], heading=[0.0, 0.0, math.pi / 2], speed=[1.0, 1.0, 0.0]
    )
    assert path.duration_s == pytest.approx(2 * PATH_SAMPLE_DT_S)
    assert path.position(-1.0) == (0.0, 0.0)
    assert path.position(0.5 * PATH_SAMPLE_DT_S) == pytest.approx((0.5, 0.0))
    assert path.position(1.5 * PATH_SAMPLE_DT_S) == pytest.approx((1.0, 1.0))
    assert path.position(10.0) == (1.0, 2.0)
    assert path.heading(1.5 * PATH_SAMPLE_DT_S) == pytest.approx(math.pi / 4)
    assert path.pose(10.0).yaw == pytest.approx(math.pi / 2)


def test_heading_interpolates_across_the_wrap():
    path = LeaderPath.from_samples(
        "p", [0.0, 0.0], [0.0, 0.0], heading=[math.pi - 0.1, -math.pi + 0.1], speed=[0.0, 0.0]
    )
    assert abs(path.heading(0.5 * PATH_SAMPLE_DT_S)) == pytest.approx(math.pi)


# --- CSV paths ---------------------------------------------------------------------------------------


def write(tmp_path: Path, text: str, name: str = "walk.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("header", ["t,x,y\n", "", "# a comment\nT, X, Y\n"])
def test_csv_path_loads_with_or_without_header(tmp_path: Path, header: str):
    file = write(tmp_path, header + "10.0,2.0,0.0\n11.0,3.0,0.0\n\n13.0,3.0,2.0\n")
    path = make_leader_path(str(file), 0)
    assert path.name == "walk"
    assert path.duration_s == pytest.approx(3.0)  # shifted to start at 0
    assert path.position(0.5) == pytest.approx((2.5, 0.0))
    assert path.position(2.0) == pytest.approx((3.0, 1.0))
    assert path.speed(0.5) == pytest.approx(1.0)
    assert path.speed(2.0) == pytest.approx(1.0)
    assert path.heading(2.0) == pytest.approx(math.pi / 2)
    assert path.length_m == pytest.approx(3.0)


def test_csv_heading_holds_through_a_stop(tmp_path: Path):
    path = load_leader_csv(write(tmp_path, "0,0,0\n1,0,0\n2,0,1\n3,0,1\n"))
    assert path.heading(0.5) == pytest.approx(math.pi / 2)  # before moving: the first direction walked
    assert path.heading(2.5) == pytest.approx(math.pi / 2)
    assert path.speed(2.5) == 0.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("t,x,y\n0,0,0\n0,1,0\n", r"walk\.csv:3: time 0 s does not increase"),
        ("0,0,0\n2,1,0\n1,2,0\n", r"walk\.csv:3: time 1 s does not increase"),
        ("0,0,0\n1,nan,0\n", r"walk\.csv:2: non-finite"),
        ("0,0,0\n1,inf,0\n", r"walk\.csv:2: non-finite"),
        ("0,0,0\n1,abc,0\n", r"walk\.csv:2: not a number"),
        ("0,0,0\n1,1\n", r"walk\.csv:2: expected 3 values"),
        ("0,0,0,4\n1,1,1,1\n", r"walk\.csv:1: expected 3 values"),
        ("time,x,y\n0,0,0\n1,1,1\n", r"walk\.csv:1: expected the header 't,x,y'"),
        ("t,x,y\n0,0,0\n", r"walk\.csv: a leader path needs at least 2 rows.*found 1"),
        ("", r"walk\.csv: a leader path needs at least 2 rows.*found 0"),
    ],
)
def test_csv_errors_name_the_file_and_the_line(tmp_path: Path, text: str, message: str):
    file = write(tmp_path, text)
    with pytest.raises(ValueError, match=message):
        make_leader_path(str(file), 0)


def test_csv_missing_file(tmp_path: Path):
    with pytest.raises(FileNotFoundError, match=r"nowhere\.csv does not exist"):
        make_leader_path(str(tmp_path / "nowhere.csv"), 0)
