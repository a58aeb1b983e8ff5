"""One tracking case (irtrack.closedloop.cases): determinism and the controllers' figures."""

import numpy as np

from irtrack.closedloop.cases import run_case
from irtrack.closedloop.scenario import Scenario


def test_loop_is_deterministic_from_its_seed():
    a, _ = run_case(Scenario(controller="imndi", omega_rad_s=12.0, duration_s=7.0, seed=5))
    b, _ = run_case(Scenario(controller="imndi", omega_rad_s=12.0, duration_s=7.0, seed=5))
    assert a == b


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


def test_recommended_imndi_reaches_the_paper_L_b_at_omega_12():
    """omega = 12 rad/s, undisturbed, the table's seed (30): L_b 10.98 mm, W_b 0.38 mm
    (measured; paper 10.82 / 2.08). Switching earlier (planned reversal > 0.3 deg, ZV-split
    jump) turns the output back before the tip: L_b 10.07 mm (measured), below the paper."""
    sc = Scenario(controller="imndi", omega_rad_s=12.0, seed=30)
    im, _ = run_case(sc)
    assert im.L_b_mm >= 10.8187
    assert im.W_b_mm <= 2.075
    early, _ = run_case(sc, controller_overrides={
        "backlash_threshold_deg": 0.3, "backlash_shaper": ((0.62, 0), (0.38, 2))})
    assert early.L_b_mm < 10.8187
