"""The whole wing's activity floor at the goal (benchmarks/wing_activity_floor.py): the least
total variation a linkage path can have within an RMS budget, and its cost through the play,
on small problems whose answers are known."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[4] / "benchmarks"
GAIN = np.array([[0.2, 0.04], [0.04, 0.2]])  # mm/deg, two coupled stations
T = np.arange(121) / 60.0
NOISE = 0.05


@pytest.fixture(scope="module")
def floor():
    sys.path.insert(0, str(BENCH))  # the script imports its neighbour wing_gust_budget
    try:
        spec = importlib.util.spec_from_file_location("wing_activity_floor",
                                                      BENCH / "wing_activity_floor.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(BENCH))
    return mod


def _reference() -> np.ndarray:
    """(121, 2) mm: a 1 mm, 0.5 Hz sine on station 0, station 1 held at 0."""
    return np.column_stack([np.sin(np.pi * T), np.zeros_like(T)])


def _tv(u: np.ndarray) -> float:
    return float(np.mean(np.abs(np.diff(u, axis=0)).sum(axis=0) / ((len(u) - 1) / 60.0)))


def test_the_least_path_spends_the_budget_and_moves_less_than_a_shrunk_exact_one(floor):
    """Budget 0.2 of the uncorrected error's measured RMS: the least path meets it (to the
    solver's 1e-3), spends it (RMS >= 0.99 of it) and moves no more than the exact path scaled
    down until it just meets the budget (a feasible path), which moves less than the exact."""
    ref = _reference()
    free = -ref
    budget = 0.2 * floor.measured_rms(free, NOISE)
    u = floor.least_tv_path(GAIN, free, NOISE, budget)
    rms = floor.measured_rms(u @ GAIN.T + free, NOISE)
    assert 0.99 * budget <= rms <= budget * (1 + floor.BUDGET_RTOL), (rms, budget)
    exact = ref @ np.linalg.inv(GAIN).T
    scales = np.linspace(0.0, 1.0, 2001)
    ok = [a for a in scales if floor.measured_rms(a * exact @ GAIN.T + free, NOISE) <= budget]
    shrunk = ok[0] * exact
    assert _tv(u) <= _tv(shrunk) + 1e-3 < _tv(exact), (_tv(u), _tv(shrunk), _tv(exact))


def test_a_budget_below_the_noise_has_no_path(floor):
    """The sensor's noise alone measures 0.05 mm: a budget of 0.04 mm is infeasible, and the
    play-aware search says so after one program."""
    free = -_reference()
    assert floor.least_tv_path(GAIN, free, NOISE, 0.04) is None
    assert floor.play_aware_path(GAIN, free, NOISE, 0.04, np.full(2, 6.0)) == (None, None, 1)


def test_through_a_perfect_play_inverse_each_reversal_costs_one_width(floor):
    """A linkage path up 10 deg and back down (20 deg in 2 s) through a 6 deg play: the servo
    moves 20 + 6 deg (one reversal), 13 deg/s; 10 deg/s without the play."""
    up = np.linspace(0.0, 10.0, 61)
    u = np.r_[up, up[-2::-1]][:, None]
    assert floor.through_play_tv(u, np.array([6.0])) == pytest.approx(26.0 / 2.0)
    assert floor.through_play_tv(u, np.array([0.0])) == pytest.approx(10.0)


def test_direction_patterns_and_their_runs(floor):
    """u = 0, 1, 1, 0, 0, 2: moves +1, 0, -1, 0, +2, so the pattern +1 +1 -1 -1 +1 (a hold takes
    the last move's direction) in three runs; a path that never moves: all +1, one run."""
    u = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [2.0, 0.0]])
    pattern = floor.direction_pattern(u)
    np.testing.assert_array_equal(pattern[:, 0], [1, 1, -1, -1, 1])
    np.testing.assert_array_equal(pattern[:, 1], [1, 1, 1, 1, 1])
    assert floor.runs(pattern) == [(0, 0, 2), (0, 2, 4), (0, 4, 5), (1, 0, 5)]
    snapped = floor.snap(np.array([[0.0], [1e-4], [2e-4], [1.0]]))
    np.testing.assert_array_equal(snapped[:, 0], [0.0, 0.0, 0.0, 1.0])


def test_the_play_aware_path_crosses_the_play_less_within_the_same_budget(floor):
    """Station 0 held at 1 mm but for two dips of 0.8 mm (0.5 s and 0.25 s), budget half the
    dips' measured RMS: the least path shaves both dips (two reversals each way); the
    play-aware path meets the same budget, costs less through a 6 deg play (measured 8.4
    against 9.9 deg/s) and its own linkage motion is no less than the least path's (the
    floor)."""
    ref = np.column_stack([np.ones_like(T), np.zeros_like(T)])
    ref[20:50, 0] -= 0.8
    ref[70:85, 0] -= 0.8
    free = -ref
    budget = 0.5 * floor.measured_rms(free - free.mean(axis=0), NOISE)
    width = np.full(2, 6.0)
    least, best, solves = floor.play_aware_path(GAIN, free, NOISE, budget, width, max_solves=30)
    assert 1 < solves <= 30
    assert floor.measured_rms(best @ GAIN.T + free, NOISE) <= budget * (1 + floor.BUDGET_RTOL)
    assert floor.through_play_tv(best, width) < 0.9 * floor.through_play_tv(least, width)
    assert _tv(best) >= _tv(least) - 1e-6
