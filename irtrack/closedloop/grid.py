"""The grid of Tables I-II: every controller x omega x disturbed, run over a process pool.

``grid_scenarios(...)`` gives the Scenarios (one seed per cell, the same for every
controller); ``run_grid(scenarios)`` runs them (forked worker processes, each run
deterministic from its seed) and gives one CaseFigures dict per scenario, in order,
optionally with the steady-window trace for plots (``"_trace"``, see cases.steady_trace).
"""

from __future__ import annotations

import multiprocessing as mp

from tqdm import tqdm

from irtrack.closedloop.cases import run_case, steady_trace
from irtrack.closedloop.identification import identified_backlash_deg, identified_static_map
from irtrack.closedloop.scenario import OMEGAS_RAD_S, Scenario
from synthetic_data.plant import PlantParams

GRID_CONTROLLERS = ("ff", "imndi", "imndi-paper", "indi", "pid")


def grid_scenarios(
    controllers=GRID_CONTROLLERS, omegas=OMEGAS_RAD_S, sensor: str = "model", seed: int = 0,
) -> list[Scenario]:
    """Every controller x omega x disturbed cell; seeds differ per cell, fixed by ``seed``."""
    out = []
    for c in controllers:
        for wi, w in enumerate(omegas):
            for d in (False, True):
                cell_seed = seed * 1000 + wi * 10 + int(d)  # same noise for every controller
                out.append(Scenario(controller=c, omega_rad_s=float(w), disturbed=d,
                                    sensor=sensor, seed=cell_seed))
    return out


def _run_figures(args) -> dict:
    scenario, params, with_trace = args
    fig, result = run_case(scenario, params)
    out = fig.as_dict()
    if with_trace:
        out["_trace"] = steady_trace(scenario, result)
    return out


def run_grid(
    scenarios: list[Scenario], params: PlantParams | None = None, processes: int | None = None,
    progress: bool = True, with_trace: bool = False,
) -> list[dict]:
    """Run scenarios (in parallel over processes; each deterministic from its seed).

    Returns one CaseFigures dict per scenario, in order; with_trace adds "_trace" (see
    cases.steady_trace) for plots."""
    params = params or PlantParams.from_toml()
    identified_static_map(params)  # identify once before forking
    identified_backlash_deg(params)
    jobs = [(s, params, with_trace) for s in scenarios]
    n = processes if processes is not None else min(len(jobs), mp.cpu_count() or 1)
    bar = tqdm(total=len(jobs), desc="grid", unit="run", disable=not progress)
    out = []
    if n <= 1:
        for j in jobs:
            out.append(_run_figures(j))
            bar.update()
    else:
        with mp.get_context("fork").Pool(n) as pool:
            for r in pool.imap(_run_figures, jobs):
                out.append(r)
                bar.update()
    bar.close()
    return out
