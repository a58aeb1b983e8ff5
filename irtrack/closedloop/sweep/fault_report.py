"""The report of a campaign with a fault axis (``irtrack-sweep --report faults.parquet``).

Each run is measured against the nominal run of its cell and controller (same plant, sensor,
omega, disturbance and seeds; fault_rows.with_degradation). One table row per fault (and
controller, when there are several), over its runs (the seeds, and any other axis): runs;
true RMS and degradation against the nominal run (%), means with 95 % t intervals
(over_seeds.mean_ci95, the crashed runs left out); the share of runs crashed, within the command
limits (no crash, |u| within the servo limit and every step within the controller's bound: the
fault campaign's goals) and of markers labeled; for a fault that must be detected, the share of
runs that reported it and the mean delay (s). Then the goals missed (fault_campaign.GOALS:
which goal, in how many of the fault's runs) and a PNG of the degradation per fault with its
interval (``<stem>.degradation_by_fault.png``, written atomically beside the results file).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from irtrack.closedloop.experiments.fault_campaign import (
    DETECT_GOAL_S,
    GOALS,
    TRANSIENT_GOAL_PCT,
    missed_goals,
)
from irtrack.closedloop.results.over_seeds import mean_ci95
from irtrack.closedloop.sweep.campaign import NO_FAULT
from irtrack.closedloop.sweep.fault_rows import with_degradation
from irtrack.records.file_safety import atomic_write

IDEALISATIONS = (
    "Simulation, not the wing: synthetic_data/plant.py (rate-limited servos with play, the TRIC "
    "map, skin coupling, one flap mode per station), the five cameras rendered, detected and "
    "reconstructed by irtrack (its own calibration from rendered wand frames unless the "
    "campaign names another), 5-7 ms host processing drawn from the seed, a 60 Hz link. Faults "
    "are applied where they happen (irtrack.closedloop.sim.faults), each from 2 s into the steady "
    "window. RMS: the true trailing edge against the reference over the steady window; "
    "degradation: against the nominal run of the same seed.")
PLOT_NAME = "degradation_by_fault"


def _stat(values) -> dict:
    mean, _, ci = mean_ci95(values)
    return {"mean": mean, "ci95": ci, "n": sum(1 for v in values if v is not None
                                             and math.isfinite(v))}


def _within_limits(r: dict) -> bool:
    return not r["crashed"] and not any(goal in ("command", "step")
                                        for goal, _ in missed_goals(r))


def summarise(rows: list[dict]) -> dict:
    """The report's table and goals as a JSON-ready dict (see the module docstring)."""
    rows = with_degradation(rows)
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in sorted(rows, key=lambda r: r["index"]):
        groups.setdefault((r["controller"], r["fault"]), []).append(r)
    several = len({c for c, _ in groups}) > 1
    table, missed = [], []
    for (controller, fault), runs in groups.items():
        entry = {
            "fault": fault, "controller": controller, "transient": bool(runs[0]["transient"]),
            "runs": len(runs), "seeds": sorted({int(r["seed"]) for r in runs}),
            "rms_mm": _stat([r["rms_mm"] for r in runs]),
            "degradation_pct": _stat([r["degradation_pct"] for r in runs]),
            "crashed_share": float(np.mean([r["crashed"] for r in runs])),
            "within_limits_share": float(np.mean([_within_limits(r) for r in runs])),
            "labeled_share": _stat([r["labeled_share"] for r in runs]),
            "detected_share": None, "detect_delay_s": None,
        }
        judged = [r for r in runs if r["detected"] is not None]
        if judged:
            entry["detected_share"] = float(np.mean([bool(r["detected"]) for r in judged]))
            entry["detect_delay_s"] = _stat([r["detect_delay_s"] for r in judged
                                             if r["detected"]])
        counts: dict[str, int] = {}
        for r in runs:
            for goal, _ in missed_goals(r):
                counts[goal] = counts.get(goal, 0) + 1
        entry["goals_missed"] = counts
        for goal, k in counts.items():
            label = f"{fault} ({controller})" if several else fault
            missed.append(f"{label}: {GOALS[goal]} in {k} of {len(runs)} runs")
        table.append(entry)
    nominal = [r for r in rows if r["fault"] == NO_FAULT]
    return {"runs": len(rows), "nominal_rms_mm": _stat([r["rms_mm"] for r in nominal]),
            "by_fault": table, "goals_missed": missed,
            "goals": {"transient_degradation_pct": TRANSIENT_GOAL_PCT,
                      "detect_delay_s": DETECT_GOAL_S},
            "idealisations": IDEALISATIONS}


def _several_controllers(summary: dict) -> bool:
    return len({e["controller"] for e in summary["by_fault"]}) > 1


def _ci(s: dict | None, digits: int) -> str:
    if s is None or not math.isfinite(s["mean"]):
        return "-"
    lo, hi = s["ci95"]
    if not math.isfinite(lo):
        return f"{s['mean']:.{digits}f}"
    return f"{s['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _pct(share: float | None) -> str:
    return "-" if share is None else f"{100 * share:.0f} %"


def render_text(summary: dict, campaign: str) -> str:
    """The table and the goals in Markdown."""
    several = _several_controllers(summary)
    seeds = max((len(e["seeds"]) for e in summary["by_fault"]), default=0)
    out = [f"# Fault campaign {campaign}: {summary['runs']} runs, {seeds} seeds", "",
           f"Nominal RMS {_ci(summary['nominal_rms_mm'], 4)} mm (true trailing edge against the"
           " reference over the steady window). Degradation: RMS against the nominal run of the "
           "same seed (%). Means with 95 % intervals over the runs; within limits: no crash, "
           "|u| within the servo limit and every step within the controller's bound.", "",
           ("| controller " if several else "") + "| fault | transient | runs | RMS [mm] | "
           "degradation [%] | crashed | within limits | labeled | detected | delay [s] |",
           "|---" * (11 if several else 10) + "|"]
    for e in summary["by_fault"]:
        trans = "-" if e["fault"] == NO_FAULT else ("yes" if e["transient"] else "no")
        labeled = "-" if not math.isfinite(e["labeled_share"]["mean"]) else (
            f"{100 * e['labeled_share']['mean']:.1f} %")
        out.append(("| " + e["controller"] + " " if several else "")
                   + f"| {e['fault']} | {trans} | {e['runs']} | {_ci(e['rms_mm'], 4)} | "
                   f"{_ci(e['degradation_pct'], 1)} | {_pct(e['crashed_share'])} | "
                   f"{_pct(e['within_limits_share'])} | {labeled} | "
                   f"{_pct(e['detected_share'])} | {_ci(e['detect_delay_s'], 3)} |")
    goals = (f"Goals (no crash, |u| and du within their limits, transient faults <= "
             f"{TRANSIENT_GOAL_PCT:g} % RMS, a bumped camera reported within {DETECT_GOAL_S:g} s"
             "), in every run:")
    if summary["goals_missed"]:
        out += ["", goals + " MISSED", ""] + [f"- {m}" for m in summary["goals_missed"]]
    else:
        out += ["", goals + " all met"]
    out += ["", f"Idealisations: {summary['idealisations']}", ""]
    return "\n".join(out)


def plot_degradation(summary: dict, rows: list[dict], path: Path) -> bool:
    """Mean degradation per fault with its 95 % interval (and each run as a dot), transient
    faults filled, lasting ones hollow, the transient goal dashed; False (nothing written)
    when no fault has a degradation."""
    entries = [e for e in summary["by_fault"] if e["fault"] != NO_FAULT
               and math.isfinite(e["degradation_pct"]["mean"])]
    if not entries:
        return False
    from irtrack.closedloop.results.plots import _pyplot

    plt = _pyplot()
    rows = with_degradation(rows)
    controllers = list(dict.fromkeys(e["controller"] for e in entries))
    faults = list(dict.fromkeys(e["fault"] for e in entries))
    fig, ax = plt.subplots(figsize=(8, 1.6 + 0.38 * len(faults)))
    for k, c in enumerate(controllers):
        offset = 0.25 * (k - (len(controllers) - 1) / 2)
        for j, e in enumerate(e for e in entries if e["controller"] == c):
            y = faults.index(e["fault"]) + offset
            mean, (lo, hi) = e["degradation_pct"]["mean"], e["degradation_pct"]["ci95"]
            xerr = [[mean - lo], [hi - mean]] if math.isfinite(lo) else None
            ax.errorbar([mean], [y], xerr=xerr, fmt="o", color=f"C{k}", capsize=3,
                        mfc=f"C{k}" if e["transient"] else "white",
                        label=c if j == 0 else None)
            each = [r["degradation_pct"] for r in rows if r["controller"] == c
                    and r["fault"] == e["fault"] and math.isfinite(r["degradation_pct"])]
            ax.scatter(each, [y] * len(each), s=8, color="0.5", zorder=0)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axvline(TRANSIENT_GOAL_PCT, color="C3", lw=0.8, ls="--",
               label=f"transient goal ({TRANSIENT_GOAL_PCT:g} %)")
    ax.set_yticks(range(len(faults)), faults, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("RMS degradation against the nominal run of the same seed [%]\n"
                  "(mean, 95 % interval; grey: each run; filled: transient, hollow: lasting)")
    seeds = max(len(e["seeds"]) for e in entries)
    ax.set_title(f"Cost of each fault over {seeds} seeds")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()

    def save(tmp: Path) -> None:
        fig.savefig(tmp, dpi=120, format="png")

    atomic_write(path, save, "report plot")
    plt.close(fig)
    return True
