"""The optimised controller steps give the commands of the unoptimised ones (fixture)."""

import numpy as np
import pytest

from controller import ImndiController

from ._reference_runs import FIXTURE, reference_runs


@pytest.fixture(scope="module")
def runs():
    return reference_runs()


@pytest.mark.parametrize("name", ["literal_2x2", "literal_3x2", "horizon_2x2"])
def test_commands_match_the_recorded_reference(runs, name):
    """Literal IM-NDI in the implicit reading (N = 50, 2x2, NaN drops, delayed identification;
    N = 7, 3x2, SVD path) and horizon IM-NDI (warm-up then closed, NaN drops) over 1500-3000
    seeded steps reproduce the recorded commands. These loops are stable: a 1e-14 relative
    change of one measurement moves the commands by at most 7e-11 deg (measured), so 1e-7 deg
    holds across library builds, while a changed law, regressor order, RLS step or forgetting
    factor moves them by > 1e-3 deg (measured: the a-priori RLS error with its sign flipped,
    48-54 deg; forgetting set to 1.0 in the class and the pure function, 0.007-0.018 deg)."""
    expected = np.load(FIXTURE)[name]
    np.testing.assert_allclose(runs[name], expected, rtol=0, atol=1e-7)


@pytest.mark.parametrize(
    "g11",
    [
        [[0.06, 0.012], [0.012, 0.06]],  # well conditioned: closed form
        [[-0.001, 0.0], [0.3, 0.01]],  # diagonal below the bound: sign-preserving bound
        [[0.05, 0.05], [0.05, 0.05]],  # singular after the bound: SVD path
        [[0.0, 0.0], [0.0, 0.0]],  # zero: bound to 0.02 I
    ],
)
def test_fast_2x2_law_equals_the_array_law(g11):
    """The float fast path for p = m = 2 gives the same command as the general array path
    (bound, safe inverse incl. its SVD branch, exploration noise) bit for bit, 20 steps."""
    rng = np.random.default_rng(7)
    fast, general = ImndiController(), ImndiController()
    general._fast_2x2 = False
    for ctrl in (fast, general):
        ctrl.model.theta[ctrl.model.n_y : ctrl.model.n_y + 2] = np.array(g11).T
    for _ in range(20):
        y, y_ref = rng.normal(0.0, 2.0, 2), rng.normal(0.0, 2.0, 2)
        np.testing.assert_array_equal(fast.step(y, y_ref), general.step(y, y_ref))
