"""Command activity of a run (cases.command_activity, CaseFigures) through the over-seeds cells
and the printed tables."""

import math

import numpy as np
import pytest

from irtrack.closedloop.experiments.cases import CaseFigures, command_activity
from irtrack.closedloop.results.over_seeds import METRICS, aggregate
from irtrack.closedloop.results.tables import format_tables

DT_S = 1.0 / 60.0


def test_increment_rms_of_a_sampled_sine_is_the_closed_form():
    """u = A sin(w t) at 60 Hz: du[k] = 2 A sin(w dt / 2) cos(...), RMS sqrt(2) A sin(w dt / 2)
    = 0.7070 deg for A = 20 deg, w = 3 rad/s (a wrong window or a missing sqrt is off by >5 %)."""
    t = np.arange(6000) * DT_S
    u = np.column_stack([20.0 * np.sin(3.0 * t), 10.0 * np.sin(3.0 * t)])
    rms, at = command_activity(u, t, 0.0, 30.0)
    np.testing.assert_allclose(rms, np.sqrt(2) * np.array([20.0, 10.0]) * np.sin(1.5 * DT_S),
                               rtol=2e-3)
    assert at == 0.0


def test_share_at_the_limits_of_a_clipped_sine():
    """20 sin(w t) clipped to +-15 deg sits at a limit 1 - (2 / pi) asin(0.75) = 46.0 % of the
    time; the steady window (t >= from_s) and NaN samples are respected."""
    t = np.arange(12000) * DT_S
    u = np.clip(20.0 * np.sin(3.0 * t), -15.0, 15.0)[:, None].repeat(2, axis=1)
    u[: len(t) // 2] = 0.0  # before the window: no activity that could count
    u[-10:, 1] = np.nan
    rms, at = command_activity(u, t, t[len(t) // 2], 15.0)
    assert at == pytest.approx(100 * (1 - 2 / math.pi * math.asin(0.75)), abs=0.5)
    assert all(math.isfinite(r) and r > 0 for r in rms)


def _row(controller: str, seed: int, du: float, at: float) -> dict:
    fig = CaseFigures(controller, 3.0, False, 0.1, 11.0, 0.1, (0.1, 0.1), (11.0, 11.0),
                      (0.1, 0.1), 0.01, 0.012, 0.006, 0, seed, du_rms_deg=du,
                      du_rms_per_channel_deg=(du, du), at_limit_pct=at, du_rms_run_deg=2 * du,
                      at_limit_run_pct=at)
    return fig.as_dict()


def test_command_activity_reaches_the_cells_and_the_tables():
    rows = [_row("ff", s, 0.63, 0.0) for s in (0, 1, 2)] + [_row("imndi", s, 1.0 + s, 2.5)
                                                           for s in (0, 1, 2)]
    for name in ("du_rms_deg", "at_limit_pct", "du_rms_run_deg"):
        assert name in METRICS
    cells = {c["controller"]: c for c in aggregate(rows)}
    assert cells["imndi"]["du_rms_deg"] == pytest.approx(2.0)
    assert cells["imndi"]["du_rms_run_deg_ci95"][1] > 3.0
    text = format_tables(list(cells.values()), ("ff", "imndi"))
    lines = {line.split("  ")[0]: line for line in text.splitlines()}
    assert "2.00 +-" in lines["du RMS imndi (deg)"]
    assert "2.5 +-0.0" in lines["at limit imndi (%)"]
    assert "0.63" in lines["du RMS ff (deg)"] and "du run ff (deg)" in lines
    assert all(len(k) <= 26 for k in lines if k.startswith(("du ", "at limit")))
    assert "nan" not in text.lower()


def _increments(u_deg: np.ndarray, t_s: np.ndarray, from_s: float, to_s: float) -> np.ndarray:
    """The command increments per sample (deg) of samples with from_s <= t_s < to_s, finite."""
    du = np.diff(u_deg, axis=0)[(t_s[1:] >= from_s) & (t_s[1:] < to_s)]
    return du[np.isfinite(du)]


@pytest.mark.medium
def test_recommended_imndi_does_not_jump_across_the_play_on_one_sample_reversals():
    """Model sensor, omega 3 rad/s, disturbed from 4 s, seeds 0-2, servos 3 and 4: the backlash
    inverse's 2-sample persistence keeps the share of increments > 5 deg in the 3 s warm-up at
    13.4-15.1 % (flipping on the first sample: 27.4-36.0 %) and the increment RMS under the
    disturbance at 3.6-4.0 deg (6.5-7.2 deg) (measured); bounds 24 % and 5.0 deg."""
    from irtrack.closedloop.experiments.cases import run_case
    from irtrack.closedloop.experiments.scenario import Scenario

    for seed in range(3):
        _, res = run_case(Scenario(controller="imndi", omega_rad_s=3.0, sensor="model",
                                   seed=seed, disturbed=True, disturbance_on_s=4.0))
        u = res.u_deg[:, [2, 3]]
        warmup = _increments(u, res.t_s, 0.0, 3.0)
        disturbed = _increments(u, res.t_s, 4.0, np.inf)
        assert 100.0 * np.mean(np.abs(warmup) > 5.0) < 24.0
        assert np.sqrt(np.mean(disturbed ** 2)) < 5.0
