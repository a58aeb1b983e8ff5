"""The uniqueness test of marker sets: symmetric sets refused with the reason, twins warned
with the distances, distinct sets passed."""

import numpy as np

from irtrack.bodies.uniqueness import check_set, check_sets
from irtrack.records.marker_set import MarkerSet
from synthetic_data.bodies import make_sets


def named(body, name="s", tol=1.0):
    return MarkerSet(name, tuple(f"m{i + 1}" for i in range(len(body))), np.asarray(body), tol,
                     True, np.zeros(3))


def test_a_rectangle_is_refused_as_symmetric_with_the_matching_distances():
    """4 markers on a 60 x 40 mm rectangle: a half turn about an axis in its plane maps it onto
    itself, so its pose has two answers; the report names the relabelling and the equal
    distances."""
    r = check_set(named([[0, 0, 0], [60, 0, 0], [60, 40, 0], [0, 40, 0]]))
    assert r.refused
    line = r.lines()[0]
    assert "symmetric" in line and "m1->m2" in line and "m1-m4 40.00 mm = m2-m3 40.00 mm" in line


def test_an_isosceles_triangle_is_refused_and_a_small_break_of_symmetry_is_not():
    """Legs 50 and 50 mm: refused; legs 50 and 53 mm (beyond the 2 x 1 mm tolerance): passed."""
    assert check_set(named([[0, 0, 0], [50, 0, 0], [0, 50, 0]])).refused
    assert check_set(named([[0, 0, 0], [50, 0, 0], [0, 53, 0]])).refused is False
    # within tolerance of symmetric is symmetric: 50 vs 50.8 mm with 1 mm per marker
    assert check_set(named([[0, 0, 0], [50, 0, 0], [0, 50.8, 0]])).refused


def test_the_scenario_sets_are_unique_and_the_twins_are_warned_with_distances():
    """The bodies scenario's sets: none symmetric; each twin pair shares its 4 markers
    (warned, naming the other set and the distances)."""
    reports = {r.name: r for r in check_sets(make_sets(4, 2))}
    assert not any(r.refused for r in reports.values())
    assert reports["body_1"].shared.get("body_2") == 4
    assert reports["body_3"].shared.get("body_4") == 4
    assert any("too like 'body_2'" in s and " mm vs " in s for s in reports["body_1"].similar)


def test_random_sets_are_not_symmetric():
    """Random 5-marker sets 30-45 mm across: not symmetric (a check that refused them would be
    useless)."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        d = rng.normal(size=(5, 3))
        body = 40 * d / np.linalg.norm(d, axis=1, keepdims=True)
        assert not check_set(named(body)).refused
