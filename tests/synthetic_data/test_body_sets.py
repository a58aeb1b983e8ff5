"""The bodies scenario's marker sets: every seed makes its sets, twins as the docstring says."""

import numpy as np
import pytest

from synthetic_data.bodies import (
    MIN_DISTANCE_GAP_MM,
    MIN_MARKER_GAP_MM,
    TWIN_SHIFT_MM,
    make_sets,
)


@pytest.mark.parametrize("seed", [0, 26, 32, 54])
@pytest.mark.medium
def test_seeds_with_a_set_that_has_no_twin_still_make_their_sets(seed):
    """Seeds 0, 26, 32, 54 draw, among their first 4 sets, one that no 10 mm shift of its last
    marker keeps well spread (the search ran > 150 000 shifts for seed 0, the CLI's default):
    4 sets, each twin its partner with only the last marker moved 10 mm (1e-9), every set's
    markers >= 18 mm apart and its 10 distances >= 3 mm apart."""
    sets = make_sets(4, seed)
    assert len(sets) == 4
    for first, twin in zip(sets[::2], sets[1::2], strict=True):
        assert np.array_equal(first.body_mm[:-1], twin.body_mm[:-1])
        shift = np.linalg.norm(twin.body_mm[-1] - first.body_mm[-1])
        assert abs(shift - TWIN_SHIFT_MM) < 1e-9
    for s in sets:
        iu = np.triu_indices(len(s), 1)
        d = np.sort(np.linalg.norm(s.body_mm[:, None] - s.body_mm[None], axis=-1)[iu])
        assert d[0] >= MIN_MARKER_GAP_MM and np.diff(d).min() >= MIN_DISTANCE_GAP_MM
