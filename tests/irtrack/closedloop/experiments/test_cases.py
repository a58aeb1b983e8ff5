"""One tracking case (irtrack.closedloop.experiments.cases): determinism and the controllers'
figures."""

import numpy as np
import pytest

from irtrack.closedloop.experiments.cases import run_case
from irtrack.closedloop.experiments.scenario import Scenario


@pytest.mark.medium
def test_loop_is_deterministic_from_its_seed():
    a, _ = run_case(Scenario(controller="imndi", omega_rad_s=12.0, duration_s=7.0, seed=5))
    b, _ = run_case(Scenario(controller="imndi", omega_rad_s=12.0, duration_s=7.0, seed=5))
    assert a == b


@pytest.mark.medium
def test_recommended_imndi_beats_ff_and_the_literal_law():
    """omega = 6 rad/s, undisturbed, seed 0: RMS FF 1.43 mm, IM-NDI (recommended) 0.16 mm,
    literal eq. (23) 4.1 mm (measured). IM-NDI must cut the error by > 64.4 % (the paper's)."""
    ff, _ = run_case(Scenario(controller="ff", omega_rad_s=6.0))
    im, res = run_case(Scenario(controller="imndi", omega_rad_s=6.0))
    lit, _ = run_case(Scenario(controller="imndi-paper", omega_rad_s=6.0))
    assert im.rms_mm < (1 - 0.644) * ff.rms_mm
    assert im.W_b_mm < 1.355
    assert lit.rms_mm > im.rms_mm
    eps = res.rls_error_mm[res.fresh & (res.t_s > 6)]
    assert np.sqrt(np.nanmean(eps**2)) < 0.2  # the online model predicts one step well


@pytest.mark.slow
def test_recommended_imndi_reaches_the_paper_L_b_at_omega_12():
    """omega = 12 rad/s, undisturbed, seeds 40-49: L_b 10.97-11.13 mm, mean 11.048 (reach
    form; paper 10.82, FF 10.30), W_b <= 0.42 mm (paper 2.08) (measured). The mean must reach
    the paper's: the 8 Hz warm-up excitation keeps the model that reaches it (a 2 Hz band gave
    a mean about 0.1 mm lower)."""
    lb = []
    for seed in range(40, 50):
        im, _ = run_case(Scenario(controller="imndi", omega_rad_s=12.0, seed=seed))
        assert im.W_b_mm <= 2.075
        lb.append(im.L_b_mm)
    assert np.mean(lb) >= 10.8187
