"""Every whole-wing controller on every spanwise reference, over seeds (irtrack-run --whole-wing).

``wing_scenarios(shapes, base, seeds)``: per replicate r of ``seeds`` and each shape and
disturbed flag one scenario (seed r * 1000 + 10 shape index + disturbed, set-up seed r: the
calibration and identification of replicate r shared by its runs, as one experiment
identifies once); every controller runs on the same scenario (the same noise and gust).
``run_wing_grid`` identifies each set-up once, then runs the (scenario, controller) jobs on
forked worker processes (grid.map_runs). ``aggregate_wing(rows)`` gives one cell per
(controller, shape, disturbed): for each metric its mean over seeds, sample std and 95 %
Student-t interval (over_seeds.mean_ci95); the per-station RMS means; for controllers other
than FF the paired improvement over FF (100 (rms_FF - rms) / rms_FF per seed); for the
multivariable law the paired gain over the decentralised ones (rms_dec - rms, mm, per seed;
against decentralised and decentralised-tuned);
the runs that diverged and the step time.
"""

from __future__ import annotations

import math

import numpy as np

from controller import improvement_percent
from irtrack.closedloop.experiments.grid import map_runs
from irtrack.closedloop.results.over_seeds import mean_ci95
from irtrack.closedloop.wing.case import run_wing_case, steady_error
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import SHAPES, WingScenario

CONTROLLER_ORDER = ("ff", "multivariable", "decentralised", "decentralised-tuned", "pid")
METRICS = ("rms_mm", "du_rms_deg", "at_limit_pct", "total_variation_deg_s",
           "reversals_per_s", "held_pct")


def wing_scenarios(shapes=SHAPES, base: WingScenario | None = None, seeds=(0,),
                   disturbed=(False, True)) -> list[WingScenario]:
    """The scenarios of the grid (module docstring), replicate by replicate."""
    base = base or WingScenario()
    return [base.with_(shape=s, disturbed=d, seed=int(r) * 1000 + 10 * SHAPES.index(s) + int(d),
                       setup_seed=int(r))
            for r in seeds for s in shapes for d in disturbed]


def _run_job(job) -> dict:
    scenario, controller, params, ident, with_trace = job
    fig, result = run_wing_case(scenario, params, ident, controller)
    out = fig.as_dict()
    if with_trace:
        t, err = steady_error(scenario, result)
        out["_trace"] = {"t_s": result.t_s, "z_ref_mm": result.z_ref_mm,
                         "z_measured_mm": result.z_measured_mm, "err_t_s": t, "err_mm": err}
    return out


def run_wing_grid(scenarios: list[WingScenario], controllers, params, processes=None,
                  progress: bool = True, with_trace: bool = False) -> list[dict]:
    """One WingFigures dict per (scenario, controller), scenario-major; with_trace adds the
    run's time series ("_trace") for plots."""
    jobs = [(s, c, params, wing_identification(s, params), with_trace)
            for s in scenarios for c in controllers]
    return map_runs(_run_job, jobs, processes, progress, "whole wing")


def _put(cell: dict, name: str, values) -> None:
    values = list(values)
    cell[name], cell[f"{name}_std"], cell[f"{name}_ci95"] = mean_ci95(values)


def aggregate_wing(rows: list[dict]) -> list[dict]:
    """One cell per (controller, shape, disturbed), in CONTROLLER_ORDER (module docstring)."""
    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        cells.setdefault((r["controller"], r["shape"], bool(r["disturbed"])), []).append(r)
    by_seed = {(r["controller"], r["shape"], bool(r["disturbed"]), r["seed"]): r["rms_mm"]
               for r in rows}
    order = {c: i for i, c in enumerate(CONTROLLER_ORDER)}
    out = []
    for (controller, shape, disturbed), runs in sorted(
            cells.items(), key=lambda kv: (SHAPES.index(kv[0][1]), kv[0][2],
                                           order.get(kv[0][0], 99))):
        cell = {"controller": controller, "shape": shape, "disturbed": disturbed,
                "n_seeds": len(runs), "seeds": [int(r["seed"]) for r in runs]}
        for name in METRICS:
            _put(cell, name, [r[name] for r in runs])
        per_station = np.array([r["rms_per_station_mm"] for r in runs], dtype=float)
        cell["rms_per_station_mm"] = np.nanmean(per_station, axis=0).tolist()
        if controller == "ff":
            cell["rms_improvement_pct"] = cell["rms_improvement_pct_ci95"] = None
        else:
            ff = [by_seed.get(("ff", shape, disturbed, r["seed"])) for r in runs]
            _put(cell, "rms_improvement_pct",
                 [improvement_percent(f, r["rms_mm"]) for f, r in zip(ff, runs, strict=True)
                  if f is not None and math.isfinite(f) and f > 0])
        for other in ("decentralised", "decentralised-tuned"):
            if controller != "multivariable":
                break
            dec = [by_seed.get((other, shape, disturbed, r["seed"])) for r in runs]
            if any(d is not None for d in dec):
                _put(cell, f"rms_gain_over_{other.replace('-', '_')}_mm",
                     [d - r["rms_mm"] for d, r in zip(dec, runs, strict=True) if d is not None])
        cell["diverged_runs"] = sum(bool(r["diverged"]) for r in runs)
        cell["step_ms_p50"] = float(np.median([r["step_ms_p50"] for r in runs]))
        cell["step_ms_p99"] = float(np.median([r["step_ms_p99"] for r in runs]))
        out.append(cell)
    return out


def step_times(rows: list[dict]) -> dict:
    """Per controller: the median over its runs of each run's step time P50 and P99, ms."""
    out = {}
    for c in dict.fromkeys(r["controller"] for r in rows):
        mine = [r for r in rows if r["controller"] == c]
        out[c] = {"p50_ms": float(np.median([r["step_ms_p50"] for r in mine])),
                  "p99_ms": float(np.median([r["step_ms_p99"] for r in mine])),
                  "runs": len(mine)}
    return out


def _ci(cell: dict, name: str, digits: int) -> str:
    v, ci = cell.get(name), cell.get(f"{name}_ci95")
    if v is None or not math.isfinite(v):
        return "n/a"
    if ci and all(math.isfinite(x) for x in ci):
        return f"{v:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
    return f"{v:.{digits}f}"


def format_wing_table(cells: list[dict]) -> str:
    """The grid as text: RMS (mm) and its 95 % interval, the improvement over FF (%), the
    multivariable law's gain over the decentralised one (mm), command activity."""
    head = (f"{'shape':8s} {'gust':4s} {'controller':19s} {'RMS mm [95% CI]':26s}"
            f" {'vs FF % [95% CI]':22s} {'TV deg/s':>9s} {'rev/s':>6s} {'limit%':>6s}"
            f" {'held%':>5s} {'div':>3s}")
    lines = [head, "-" * len(head)]
    for c in cells:
        imp = "-" if c["controller"] == "ff" else _ci(c, "rms_improvement_pct", 1)
        lines.append(
            f"{c['shape']:8s} {'yes' if c['disturbed'] else 'no':4s} {c['controller']:19s}"
            f" {_ci(c, 'rms_mm', 3):26s} {imp:22s} {c['total_variation_deg_s']:9.1f}"
            f" {c['reversals_per_s']:6.2f} {c['at_limit_pct']:6.1f} {c['held_pct']:5.1f}"
            f" {c['diverged_runs']:3d}")
        for other in ("decentralised", "decentralised_tuned"):
            if f"rms_gain_over_{other}_mm" in c:
                lines.append(f"{'':28s}gain over {other.replace('_', '-')}, mm: "
                             f"{_ci(c, f'rms_gain_over_{other}_mm', 3)}")
    return "\n".join(lines)
