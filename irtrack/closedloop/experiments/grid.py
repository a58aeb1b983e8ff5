"""The grid of Tables I-II: every controller x omega x disturbed x seed, on a process pool.

``grid_scenarios(...)`` gives the Scenarios: per replicate r of ``seeds``, one seed per cell
(the same for every controller, so that controllers are compared on the same noise) and the
set-up seed r (calibration and identification shared by the replicate's runs, as one
experiment identifies once before its runs). ``run_grid(scenarios)`` identifies each set-up
once, runs the scenarios (forked worker processes, each run deterministic from its seeds) and
gives one CaseFigures dict per scenario, in order, optionally with the steady-window trace for
plots (``"_trace"``, see cases.steady_trace). ``map_runs(fn, jobs)`` is the pool itself (also
the fault campaign's).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable
from dataclasses import replace

from tqdm import tqdm

from irtrack.closedloop.experiments.cases import identification_for, run_case, steady_trace
from irtrack.closedloop.experiments.scenario import OMEGAS_RAD_S, Scenario
from synthetic_data.plant import PlantParams

GRID_CONTROLLERS = ("ff", "imndi", "imndi-paper", "indi", "pid")


def grid_scenarios(
    controllers=GRID_CONTROLLERS, omegas=OMEGAS_RAD_S, sensor: str = "model",
    seeds=(0,), base: Scenario | None = None,
) -> list[Scenario]:
    """Every seed x controller x omega x disturbed cell (replicate r: cell seeds r * 1000 +
    10 omega index + disturbed, set-up seed r). base: the other settings (e.g. duration_s,
    calibration) of every cell."""
    base = base or Scenario()
    out = []
    for r in seeds:
        for c in controllers:
            for wi, w in enumerate(omegas):
                for d in (False, True):
                    out.append(replace(base, controller=c, omega_rad_s=float(w), disturbed=d,
                                       sensor=sensor, seed=int(r) * 1000 + wi * 10 + int(d),
                                       setup_seed=int(r)))
    return out


def _run_figures(args) -> dict:
    scenario, params, ident, with_trace = args
    fig, result = run_case(scenario, params, ident=ident)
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
    jobs = [(s, params, identification_for(s, params), with_trace) for s in scenarios]
    return map_runs(_run_figures, jobs, processes, progress, "grid")


def map_runs(fn: Callable, jobs: list, processes: int | None = None, progress: bool = True,
             desc: str = "runs") -> list:
    """[fn(job) for job in jobs], in order, on ``processes`` forked worker processes (default
    one per core, at most one per job; 1 = in this process), with a progress bar. Forked: the
    workers inherit what this process identified and calibrated before the call; fn must be a
    module-level function."""
    n = processes if processes is not None else min(len(jobs), mp.cpu_count() or 1)
    bar = tqdm(total=len(jobs), desc=desc, unit="run", disable=not progress)
    out = []
    if n <= 1:
        for j in jobs:
            out.append(fn(j))
            bar.update()
    else:
        with mp.get_context("fork").Pool(n) as pool:
            for r in pool.imap(fn, jobs):
                out.append(r)
                bar.update()
    bar.close()
    return out
