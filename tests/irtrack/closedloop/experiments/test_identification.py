"""The open-loop identification run (irtrack.closedloop.experiments.identification)."""

import numpy as np
import pytest

from irtrack.closedloop.experiments.identification import run_identification


@pytest.mark.medium
def test_identification_error_is_bounded_and_starts_at_1_5_s():
    """Open-loop 20 deg sweep 0.2 pi .. 4 pi rad/s, RLS on at 1.5 s: no update before 1.5 s,
    RMS one-step error 0.14-0.23 mm afterwards (measured; dy per sample up to ~1 mm)."""
    res = run_identification(duration_s=20.0)
    assert np.all(np.isnan(res.eps_mm[res.t_s < 1.5]))
    for t0, t1 in ((1.5, 3.0), (3.0, 5.0), (5.0, 10.0), (15.0, 20.0)):
        assert res.rms_error_mm(t0, t1) < 0.4
