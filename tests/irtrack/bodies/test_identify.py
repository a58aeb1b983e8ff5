"""Identification with no prior: the known sets among unlabeled points, with markers missing,
reflections added, several bodies at once and near-identical sets."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from irtrack.bodies.identify import SetIndex, identify
from synthetic_data.bodies import make_sets

SEEDS = range(30, 40)  # the scenario's seeds for tuning were 0-9


def scene(seed, n_bodies=4, drop=0, reflections=0, noise_mm=0.03, placed=None, keep_last=True):
    """Bodies `placed` (default all) 150 mm apart, `drop` markers missing each (never the
    last, the one that tells twins apart, unless keep_last is False): (points (m, 3)
    shuffled, true R, true t, true point index of each marker (-1 unseen), sets)."""
    rng = np.random.default_rng(seed)
    sets = make_sets(n_bodies, seed)
    pts, owner, R, t = [], [], {}, {}
    for b, s in enumerate(sets):
        if placed is not None and b not in placed:
            continue
        Rb = Rotation.random(random_state=rng).as_matrix()
        tb = np.array([150.0 * b, 40.0 * (b % 2), 0.0])
        pool = len(s) - 1 if keep_last else len(s)
        keep = np.sort(np.concatenate([rng.permutation(pool)[: pool - drop],
                                       [len(s) - 1] if keep_last else []])).astype(int)
        pts.append(s.body_mm[keep] @ Rb.T + tb + rng.normal(0, noise_mm, (len(keep), 3)))
        owner += [(b, int(k)) for k in keep]
        R[b], t[b] = Rb, tb
    P = np.concatenate(pts + [rng.uniform([-100, -100, -100], [600, 100, 100],
                                          (reflections, 3))])
    order = rng.permutation(len(P))
    truth = {b: np.full(len(s), -1) for b, s in enumerate(sets)}
    for new, old in enumerate(order):
        if old < len(owner):
            b, k = owner[old]
            truth[b][k] = new
    return P[order], R, t, truth, sets


@pytest.mark.parametrize("seed", SEEDS)
def test_four_bodies_found_with_a_marker_dropped_and_reflections_added(seed):
    """4 bodies (two near-identical pairs) with one of 5 markers missing each (not the one
    that tells twins apart) and 20 strays: every body found, each marker on its own point,
    pose within 0.1 mm / 0.25 deg (noise 0.03 mm per axis, 4 markers 28-45 mm from the
    origin; measured <= 0.05 mm, <= 0.12 deg)."""
    P, R, t, truth, sets = scene(seed, drop=1, reflections=20)
    found = {m.set_index: m for m in identify(P, SetIndex(sets))}
    assert sorted(found) == [0, 1, 2, 3]
    for b, m in found.items():
        assert np.array_equal(m.point_of_marker, truth[b]), (b, m.point_of_marker, truth[b])
        assert np.linalg.norm(m.t_mm - t[b]) < 0.1
        angle = Rotation.from_matrix(m.R_world_from_body @ R[b].T).magnitude()
        assert np.degrees(angle) < 0.25


@pytest.mark.parametrize("seed", SEEDS)
def test_distinct_bodies_from_three_markers_among_strays(seed):
    """Two bodies with distinct sets (the first of each pair), any 3 of 5 markers each, 10
    strays: both found, every marker right (3 markers is the fewest that pin a pose)."""
    P, R, t, truth, sets = scene(seed, n_bodies=4, drop=2, reflections=10, placed=(0, 2),
                                 keep_last=False)
    found = {m.set_index: m for m in identify(P, SetIndex(sets))}
    for b in (0, 2):
        assert b in found and np.array_equal(found[b].point_of_marker, truth[b])


def test_a_twin_seen_without_its_distinguishing_marker_is_reported_ambiguous():
    """Body 2 (body 1's set with one marker moved 10 mm) shows only the 4 markers they
    share: one match, flagged ambiguous with the other set (the tracker decides by its
    prediction)."""
    P, R, t, truth, sets = scene(7, n_bodies=2, placed=(1,), keep_last=False)
    P = P[np.isin(np.arange(len(P)), truth[1][:4])]
    (m,) = identify(P, SetIndex(sets))
    assert m.n_markers == 4 and {m.set_index, *m.ambiguous_with} == {0, 1}


def test_points_that_fit_no_set_find_nothing():
    """40 uniform random points in a 300 mm cube, 100 draws: no body of >= 4 markers, and a
    chance triangle in at most 2 draws (a triangle within 1 mm per marker is refused unless
    it fits within a tenth of that; measured: 1 of 200 draws)."""
    rng = np.random.default_rng(5)
    index = SetIndex(make_sets(4, 5))
    found = [identify(rng.uniform(-150, 150, (40, 3)), index) for _ in range(100)]
    assert not any(m.n_markers >= 4 for f in found for m in f)
    assert sum(bool(f) for f in found) <= 2


def test_a_marker_beyond_tolerance_is_not_used():
    """One marker moved 3 mm (tolerance 1 mm): the body is found from the other four, and
    the moved marker's point is left unclaimed."""
    P, R, t, truth, sets = scene(3, n_bodies=1)
    moved = truth[0][2]
    P[moved] += [3.0, 0.0, 0.0]
    (m,) = identify(P, SetIndex(sets))
    assert m.point_of_marker[2] == -1 and m.n_markers == 4
