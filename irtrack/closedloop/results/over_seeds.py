"""Results over seeds: the mean of each metric with its 95 % confidence interval.

``aggregate(rows)`` takes one CaseFigures dict per run (grid.run_grid) and gives one dict per
cell (controller, omega, disturbed), in the order the cells first appear: for each metric M
of ``METRICS``, ``M`` (the mean over seeds), ``M_std`` (sample standard deviation) and
``M_ci95`` ([low, high], Student's t interval of the mean; NaN from fewer than
``MIN_RUNS_FOR_CI`` runs, where it says nothing useful), plus ``n_seeds`` and ``seeds``;
the metrics are the tracking figures and the command activity (cases.CaseFigures).
Cells of a controller other than FF also give ``rms_improvement_pct`` and its
``rms_improvement_pct_ci95``: the improvement over FF of the same seed and cell (paired),
100 (rms_FF - rms) / rms_FF, averaged over seeds. Runs whose metric is NaN (no steady
cycle) are left out of that metric's mean; ``M_n`` counts the runs that have it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from controller import improvement_percent

METRICS = ("W_b_mm", "L_b_mm", "rms_mm", "du_rms_deg", "at_limit_pct", "du_rms_run_deg")
MIN_RUNS_FOR_CI = 3  # from 2 runs the t interval is +-12.7 standard errors: not reported


def mean_ci95(values) -> tuple[float, float, list[float]]:
    """(mean, sample std, [low, high] 95 % t interval) of the finite values; NaN when there
    are none (std NaN for a single value, the interval NaN below MIN_RUNS_FOR_CI values)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return math.nan, math.nan, [math.nan, math.nan]
    mean = float(v.mean())
    if v.size == 1:
        return mean, math.nan, [math.nan, math.nan]
    std = float(v.std(ddof=1))
    if v.size < MIN_RUNS_FOR_CI:
        return mean, std, [math.nan, math.nan]
    half = float(stats.t.ppf(0.975, v.size - 1)) * std / math.sqrt(v.size)
    return mean, std, [mean - half, mean + half]


def _cell_key(row: dict) -> tuple:
    return row["controller"], float(row["omega"]), bool(row["disturbed"])


def _seed_key(row: dict) -> tuple:
    return float(row["omega"]), bool(row["disturbed"]), int(row["seed"])


def _put(cell: dict, name: str, values: list) -> None:
    cell[name], cell[f"{name}_std"], cell[f"{name}_ci95"] = mean_ci95(values)
    cell[f"{name}_n"] = sum(1 for v in values if v is not None and math.isfinite(v))


def aggregate(rows: list[dict]) -> list[dict]:
    """One dict per cell with means, standard deviations and 95 % intervals (module doc)."""
    cells: dict[tuple, list[dict]] = {}
    for row in rows:
        cells.setdefault(_cell_key(row), []).append(row)
    ff_rms = {_seed_key(r): r["rms_mm"] for r in rows if r["controller"] == "ff"}
    out = []
    for (controller, omega, disturbed), runs in cells.items():
        cell = {"controller": controller, "omega": omega, "disturbed": disturbed,
                "n_seeds": len(runs), "seeds": [int(r["seed"]) for r in runs]}
        for name in METRICS:
            _put(cell, name, [r[name] for r in runs])
        if controller != "ff":
            pairs = [(ff_rms.get(_seed_key(r)), r["rms_mm"]) for r in runs]
            _put(cell, "rms_improvement_pct",
                 [improvement_percent(f, v) for f, v in pairs
                  if f is not None and math.isfinite(f) and f > 0 and math.isfinite(v)])
        out.append(cell)
    return out
