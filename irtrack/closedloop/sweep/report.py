"""The report of a results file (``irtrack-sweep --report results.parquet``).

Each run of a controller other than FF is paired with FF's run of the same cell (same plant,
sensor, omega, disturbance and seed): improvement = 100 (rms_FF - rms) / rms_FF (%). A plant's
improvement is the mean over its cells. Tables (means with 95 % t intervals over the runs):

- by controller: runs; RMS, W_b, L_b; improvement mean, median and 10th percentile over runs;
  share of runs and of plants where the controller beats FF (improvement > 0);
- by controller, omega and disturbance: RMS, W_b, L_b, improvement.

Written beside the results file (``<stem>.report.md``, ``<stem>.report.json``) with PNG plots
of each plant's improvement against backlash width and servo bandwidth when those vary
(``<stem>.improvement_vs_backlash.png``, ``<stem>.improvement_vs_servo_hz.png``), the
idealisations of the simulation stated in both. A campaign with a fault axis has its own
tables and plot (fault_report), a whole-wing campaign the whole-wing table (wing_rows).
``verify`` re-runs a seeded sample of rows through task.run_task and compares every figure
with the file's.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from irtrack.closedloop.results.over_seeds import mean_ci95
from irtrack.closedloop.sweep import fault_report, wing_rows
from irtrack.closedloop.sweep.campaign import Campaign
from irtrack.closedloop.sweep.store import read_results
from irtrack.closedloop.sweep.task import figures_of, run_task
from irtrack.io.files import write_json
from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import atomic_write

IDEALISATIONS = (
    "Simulation, not the wing: synthetic_data/plant.py (second-order rate-limited servos with a "
    "deadband, a play operator per servo, a linear TRIC map with mild stiffening, skin coupling "
    "to the neighbouring modules, one lightly damped flap mode per station; 1.5 kHz). Model "
    "sensor: true z plus Gaussian noise after a fixed delay (+-0.5 ms jitter), every 250 FPS "
    "frame; 60 Hz link with zero-order hold, no packet loss. FF's map and the backlash width "
    "identified through the same sensor before each set-up's runs. Improvement: paired with FF "
    "on the same plant, cell and seed.")
PLOTS = (("backlash_deg", "backlash width of module 2's servos [deg]", "improvement_vs_backlash"),
         ("servo_natural_frequency_hz", "servo natural frequency [Hz]",
          "improvement_vs_servo_hz"))


def _improvements(rows: list[dict]) -> dict[int, float]:
    """index -> improvement over FF's run of the same cell (%), for rows that have one."""
    ff = {r["cell"]: r["rms_mm"] for r in rows if r["controller"] == "ff"}
    out = {}
    for r in rows:
        base = ff.get(r["cell"])
        if r["controller"] != "ff" and base and base > 0 and math.isfinite(r["rms_mm"]):
            out[r["index"]] = 100.0 * (base - r["rms_mm"]) / base
    return out


def _stat(values) -> dict:
    mean, std, ci = mean_ci95(values)
    return {"mean": mean, "ci95": ci, "n": sum(1 for v in values if math.isfinite(v))}


def summarise(rows: list[dict]) -> dict:
    """The report's tables as a JSON-ready dict (see the module docstring)."""
    imp = _improvements(rows)
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    by_controller, by_cell = [], []
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        entry = {"controller": c, "runs": len(mine),
                 **{m: _stat([r[m] for r in mine]) for m in ("rms_mm", "W_b_mm", "L_b_mm")}}
        values = [imp[r["index"]] for r in mine if r["index"] in imp]
        if c != "ff" and values:
            plants: dict[str, list[float]] = {}
            for r in mine:
                if r["index"] in imp:
                    plants.setdefault(r["plant"], []).append(imp[r["index"]])
            per_plant = [float(np.mean(v)) for v in plants.values()]
            entry.update({
                "improvement_pct": _stat(values),
                "improvement_median_pct": float(np.median(values)),
                "improvement_p10_pct": float(np.percentile(values, 10)),
                "beats_ff_share_runs": float(np.mean(np.asarray(values) > 0)),
                "plants": len(per_plant),
                "beats_ff_share_plants": float(np.mean(np.asarray(per_plant) > 0)),
                "plant_improvement_median_pct": float(np.median(per_plant)),
                "plant_improvement_p10_pct": float(np.percentile(per_plant, 10)),
            })
        by_controller.append(entry)
        for w in sorted({r["omega_rad_s"] for r in mine}):
            for d in (False, True):
                cell = [r for r in mine if r["omega_rad_s"] == w and r["disturbed"] == d]
                if not cell:
                    continue
                e = {"controller": c, "omega_rad_s": w, "disturbed": d, "runs": len(cell),
                     **{m: _stat([r[m] for r in cell]) for m in ("rms_mm", "W_b_mm", "L_b_mm")}}
                if c != "ff":
                    e["improvement_pct"] = _stat([imp[r["index"]] for r in cell
                                                  if r["index"] in imp])
                by_cell.append(e)
    return {"runs": len(rows), "by_controller": by_controller, "by_cell": by_cell,
            "idealisations": IDEALISATIONS}


def _ci(s: dict, digits: int = 2) -> str:
    if not math.isfinite(s["mean"]):
        return "-"
    lo, hi = s["ci95"]
    if not math.isfinite(lo):
        return f"{s['mean']:.{digits}f}"
    return f"{s['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def render_text(summary: dict, campaign: str) -> str:
    """The tables in Markdown."""
    out = [f"# Campaign {campaign}: {summary['runs']} runs", "",
           "Means with 95 % intervals over the runs; improvement = RMS reduction against FF on "
           "the same plant, cell and seed (%).", "",
           "| controller | runs | RMS [mm] | W_b [mm] | L_b [mm] | improvement [%] | median | "
           "p10 | beats FF (runs) | beats FF (plants) | plant median / p10 [%] |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in summary["by_controller"]:
        if "improvement_pct" in e:
            extra = (f"{_ci(e['improvement_pct'], 1)} | {e['improvement_median_pct']:.1f} | "
                     f"{e['improvement_p10_pct']:.1f} | {100 * e['beats_ff_share_runs']:.0f} % |"
                     f" {100 * e['beats_ff_share_plants']:.0f} % of {e['plants']} | "
                     f"{e['plant_improvement_median_pct']:.1f} / "
                     f"{e['plant_improvement_p10_pct']:.1f}")
        else:
            extra = "- | - | - | - | - | -"
        out.append(f"| {e['controller']} | {e['runs']} | {_ci(e['rms_mm'])} | "
                   f"{_ci(e['W_b_mm'])} | {_ci(e['L_b_mm'])} | {extra} |")
    out += ["", "| controller | omega [rad/s] | disturbed | runs | RMS [mm] | W_b [mm] | "
            "L_b [mm] | improvement [%] |", "|---|---|---|---|---|---|---|---|"]
    for e in summary["by_cell"]:
        imp = _ci(e["improvement_pct"], 1) if "improvement_pct" in e else "-"
        dist = "yes" if e["disturbed"] else "no"
        out.append(f"| {e['controller']} | {e['omega_rad_s']:g} | {dist} | {e['runs']} | "
                   f"{_ci(e['rms_mm'])} | {_ci(e['W_b_mm'])} | {_ci(e['L_b_mm'])} | {imp} |")
    out += ["", f"Idealisations: {summary['idealisations']}", ""]
    return "\n".join(out)


def plot_improvement(rows: list[dict], column: str, label: str, path: Path) -> bool:
    """Each plant's mean improvement over FF against ``column``, one colour per controller;
    False (nothing written) when the column does not vary."""
    imp = _improvements(rows)
    if len({r[column] for r in rows}) < 2 or not imp:
        return False
    from irtrack.closedloop.results.plots import _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5.6))
    for k, c in enumerate(dict.fromkeys(r["controller"] for r in rows if r["index"] in imp)):
        plants: dict[str, list] = {}
        for r in rows:
            if r["controller"] == c and r["index"] in imp:
                plants.setdefault(r["plant"], [r[column], []])[1].append(imp[r["index"]])
        x = np.array([v[0] for v in plants.values()])
        y = np.array([np.mean(v[1]) for v in plants.values()])
        ax.scatter(x, np.clip(y, -200, 100), s=14, color=f"C{k}", alpha=0.7,
                   label=f"{c} (median {np.median(y):.0f} %)")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel(label)
    ax.set_ylabel("RMS improvement over FF [%]\n(mean over the plant's cells; clipped at -200)")
    ax.set_title("Improvement over FF per plant")
    ax.legend(fontsize=8, loc="lower left")
    fig.text(0.01, 0.005, "\n".join(_wrap(IDEALISATIONS, 150)), fontsize=5.5, va="bottom")
    fig.subplots_adjust(bottom=0.22, left=0.12)

    def save(tmp: Path) -> None:
        fig.savefig(tmp, dpi=120, format="png")

    atomic_write(path, save, "report plot")
    plt.close(fig)
    return True


def _wrap(text: str, width: int) -> list[str]:
    lines, line = [], ""
    for word in text.split():
        if len(line) + len(word) + 1 > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return lines + [line]


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a)
                      and math.isnan(b))


def verify_rows(campaign: Campaign, rows: list[dict], n: int, seed: int = 0) -> dict:
    """Run n rows (a seeded sample) again; every figure must equal the file's (NaN = NaN)."""
    rng = np.random.default_rng(seed)
    pick = sorted(rng.choice(len(rows), size=min(n, len(rows)), replace=False).tolist())
    worst, bad = 0.0, []
    for i in pick:
        old = rows[i]
        new = run_task(campaign, old["index"])
        for name in figures_of(campaign):
            a, b = old[name], new[name]
            if not _same(a, b):
                bad.append(f"{old['key']}: {name} {a!r} -> {b!r}")
                if isinstance(a, float) and isinstance(b, float) and math.isfinite(a - b):
                    worst = max(worst, abs(a - b))
    indices = [rows[i]["index"] for i in pick]
    if bad:
        message = (f"re-ran {len(pick)} rows {indices}: {len(bad)} figures differ (largest "
                   f"|diff| {worst:.3g}; first: {bad[0]})")
    else:
        message = f"re-ran {len(pick)} of {len(rows)} rows {indices}: every figure identical"
    return {"ok": not bad, "indices": indices, "message": message, "differences": bad}


def write_report(path: str | Path, verify: int = 3) -> tuple[list[Path], str, dict | None]:
    """Tables and plots beside ``path``; returns (paths written, Markdown, verification)."""
    path = Path(path)
    table, doc = read_results(path)
    if doc is None or table.num_rows == 0:
        raise ConfigError(f"{path} holds no irtrack-sweep rows; give the --out of a sweep")
    rows = table.to_pylist()
    campaign = Campaign.from_doc(doc, str(path))
    faults, wing = campaign.has_faults, campaign.is_wing
    kind = fault_report if faults else wing_rows if wing else None
    summary = kind.summarise(rows) if kind else summarise(rows)
    verified = verify_rows(campaign, rows, verify) if verify else None
    if verified is not None:
        summary["verification"] = verified
    text = (kind.render_text if kind else render_text)(summary, campaign.name)
    stem = path.with_suffix("")
    written = []
    md = Path(f"{stem}.report.md")

    def write_md(tmp: Path) -> None:
        tmp.write_text(text + ("" if verified is None else f"\n{verified['message']}\n"))

    atomic_write(md, write_md, "report", inputs=[path])
    written.append(md)
    js = Path(f"{stem}.report.json")
    write_json(js, {"campaign": campaign.name, "results": str(path), **summary}, "report",
               inputs=[path])
    written.append(js)
    if faults:
        png = Path(f"{stem}.{fault_report.PLOT_NAME}.png")
        if fault_report.plot_degradation(summary, rows, png):
            written.append(png)
        return written, text, verified
    if wing:
        return written, text, verified
    for column, label, name in PLOTS:
        png = Path(f"{stem}.{name}.png")
        if plot_improvement(rows, column, label, png):
            written.append(png)
    return written, text, verified
