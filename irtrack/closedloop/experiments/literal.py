"""Why the literal eq. (23) falls short (``irtrack-run --why-literal``; SPEC.md section 5).

``analyse_literal(omega_rad_s)`` runs imndi-paper (Sun et al. 2022, eq. 23) with several lower
bounds on |G11| (mm/deg) on the undisturbed case and gives one dict per bound: the identified
one-step effectiveness against the static gain (mm/deg), the share of samples where the bound
is active, the share of sign alternations of du (a period-2 limit cycle at the Nyquist rate
gives ~1), the share of saturated commands, RMS, W_b and L_b (mm); then one dict for the
recommended law on the same case (its model's one-step G11 and its step gain over the
horizon).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from irtrack.closedloop.experiments.cases import figures, identification_for, run_with
from irtrack.closedloop.experiments.factories import make_imndi, make_imndi_paper
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.closedloop.sim.loop import CONTROLLED
from synthetic_data.plant import PlantParams


def analyse_literal(
    omega_rad_s: float = 3.0, bounds_mm_per_deg=(0.005, 0.02, 0.05), seed: int = 0,
    params: PlantParams | None = None, base: Scenario | None = None,
) -> list[dict]:
    """Run the literal eq. (23) (imndi-paper) with several lower bounds on |G11| and measure
    what the identified model and the loop do over the steady window: the identified one-step
    effectiveness |diag G11| (median, mm/deg) against the static gain, the share of samples
    where the bound is active, the share of sign alternations of du (a period-2 limit cycle at
    the Nyquist rate gives ~1), the share of saturated commands, RMS and W_b/L_b. The
    recommended law's G11 and its one-step vs H-step effectiveness are given for comparison.
    base: the sensor settings of the runs (default the measurement model); the static gain and
    the controllers' identification are measured through that sensor."""
    params = params or PlantParams.from_toml()
    base = replace(base or Scenario(), omega_rad_s=omega_rad_s, seed=seed, disturbed=False)
    ident = identification_for(base, params)
    k_static = ident.static_gain_mm_per_deg
    rows = []
    for bound in bounds_mm_per_deg:
        scenario = replace(base, controller="imndi-paper")
        ctrl = make_imndi_paper(params, ident, seed, g11_min_mm_per_deg=bound)
        g11_log = []
        step = ctrl.step

        def logged_step(y, y_ref, preview=None, _step=step, _ctrl=ctrl, _log=g11_log):
            u = _step(y, y_ref, preview)
            _log.append(np.diag(_ctrl.last_g11).copy())
            return u

        ctrl.step = logged_step
        result = run_with(scenario, params, ctrl)
        fig = figures(scenario, result)
        steady = result.t_s[result.fresh] >= scenario.settle_s
        g11 = np.abs(np.array(g11_log))[steady]
        u = result.u_deg[result.fresh][steady][:, list(CONTROLLED)]
        du = np.diff(u, axis=0)
        alternation = float(np.mean(np.signbit(du[1:]) != np.signbit(du[:-1])))
        rows.append({
            "g11_min_mm_per_deg": bound,
            "median_abs_g11_mm_per_deg": float(np.median(g11)),
            "static_gain_mm_per_deg": float(np.mean(np.diag(k_static))),
            "bound_active_share": float(np.mean(g11 < bound)),
            "du_sign_alternation_share": alternation,
            "saturated_share": float(np.mean(np.abs(u) >= params.servo_limit_deg - 1e-6)),
            "rms_mm": fig.rms_mm, "W_b_mm": fig.W_b_mm, "L_b_mm": fig.L_b_mm,
        })
    # the recommended law on the same case: its model's one-step G11
    scenario = replace(base, controller="imndi")
    ctrl = make_imndi(params, ident, seed)
    result = run_with(scenario, params, ctrl)
    fig = figures(scenario, result)
    inner = ctrl.inner if hasattr(ctrl, "inner") else ctrl
    _, s = inner.predict_responses(np.zeros(inner.model.p))
    h, m = inner.config.horizon, inner.m
    # a unit increment du[t] is a 1 deg step held from t on: its effect on y[t+1..t+H]
    step_gain = np.array([s[k * inner.p, 0] for k in range(h)])
    rows.append({
        "controller": "imndi",
        "median_abs_g11_mm_per_deg": float(np.mean(np.abs(np.diag(inner.model.G[:2, :m])))),
        "static_gain_mm_per_deg": float(np.mean(np.diag(k_static))),
        "step_gain_by_horizon_mm_per_deg": step_gain.tolist(),
        "rms_mm": fig.rms_mm, "W_b_mm": fig.W_b_mm, "L_b_mm": fig.L_b_mm,
    })
    return rows
