"""The optimised controller steps give the commands of the unoptimised ones (fixture)."""

import numpy as np
import pytest

from ._reference_runs import FIXTURE, reference_runs


@pytest.fixture(scope="module")
def runs():
    return reference_runs()


@pytest.mark.parametrize("name", ["literal_2x2", "literal_3x2", "horizon_2x2"])
def test_commands_match_the_recorded_reference(runs, name):
    """Literal IM-NDI (N = 50, 2x2, NaN drops, delayed identification; N = 7, 3x2, SVD path)
    and horizon IM-NDI (warm-up then closed, NaN drops) over 1500-3000 seeded steps reproduce
    the commands recorded before the speed work. Measured max |du| = 0 on the recording
    machine (bit-identical); a changed law, regressor order or RLS step gives > 1e-3 deg."""
    expected = np.load(FIXTURE)[name]
    np.testing.assert_allclose(runs[name], expected, rtol=0, atol=1e-12)
