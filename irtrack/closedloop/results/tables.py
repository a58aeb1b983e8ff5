"""Tables I and II of Sun et al. 2022 with ours beside them (SPEC.md section 4).

``format_tables(cells)`` takes the cells of over_seeds.aggregate (means over seeds, with 95 %
intervals) and gives the text of Table I (W_b, L_b in mm, undisturbed, mean of channels 3 and
4) and Table II (RMS tracking error, ours in mm and the paper's in its unit, and the
improvement over FF in %, paired per seed), with the paper's rows (``PAPER_TABLE_I``,
``PAPER_TABLE_II``) and the ideal values, then the command activity of every controller
(cases.CaseFigures: increment RMS per sample, samples at the limits). With more than one seed a
value reads "mean +-h": h is the half-width of its 95 % interval.
"""

from __future__ import annotations

import math

from irtrack.closedloop.experiments.factories import CONTROLLER_LABELS
from irtrack.closedloop.experiments.grid import GRID_CONTROLLERS
from irtrack.closedloop.experiments.scenario import AMPLITUDE_MM, OMEGAS_RAD_S

# Sun et al. 2022, Tables I and II (SPEC.md section 4); W_b, L_b in mm, RMS in the paper's unit.
PAPER_TABLE_I = {
    "W_b": {"ff": (2.5050, 3.3850, 4.5000, 5.6000), "imndi": (0.6250, 1.3550, 1.9750, 2.0750)},
    "L_b": {"ff": (10.0409, 10.1399, 10.1823, 10.1116),
            "imndi": (11.0592, 11.0309, 10.9743, 10.8187)},
}
PAPER_TABLE_II = {  # (omega, disturbed) -> (FF, IM-NDI, improvement %)
    (3.0, False): (1.17, 0.34, 71.06), (3.0, True): (1.76, 0.62, 64.78),
    (6.0, False): (1.55, 0.55, 64.40), (6.0, True): (2.19, 0.74, 66.34),
    (9.0, False): (1.95, 0.73, 62.61), (9.0, True): (2.43, 0.86, 64.69),
    (12.0, False): (2.37, 0.84, 64.69), (12.0, True): (2.98, 0.87, 70.82),
}


def table_rows(cells: list[dict]) -> dict:
    """Index the cells: (controller, omega, disturbed) -> cell."""
    return {(r["controller"], float(r["omega"]), bool(r["disturbed"])): r for r in cells}


def _value(cell: dict | None, name: str, width: int, digits: int) -> str:
    """'mean +-h' (h: half-width of the 95 % interval) or the mean alone; 'n/a' if none."""
    if cell is None or cell.get(name) is None or not math.isfinite(cell[name]):
        return f"{'n/a':>{width}}"
    ci = cell.get(f"{name}_ci95") or [math.nan, math.nan]
    text = f"{cell[name]:.{digits}f}"
    if all(c is not None and math.isfinite(c) for c in ci):
        text += f" +-{(ci[1] - ci[0]) / 2:.{digits}f}"
    return f"{' ' + text:>{width}}"


def format_tables(cells: list[dict], controllers=GRID_CONTROLLERS) -> str:
    """Table I (W_b, L_b, undisturbed) and Table II (RMS, improvement vs FF) with the paper's
    values beside ours."""
    idx = table_rows(cells)
    controllers = [c for c in controllers if any(k[0] == c for k in idx)]
    omegas = sorted({k[1] for k in idx})
    n = max((c.get("n_seeds", 1) for c in cells), default=1)
    paper_w = [OMEGAS_RAD_S.index(w) if w in OMEGAS_RAD_S else None for w in omegas]
    lines = ["Controllers:"] + [f"  {c:12s} {CONTROLLER_LABELS[c]}" for c in controllers]
    lines.append(f"mean over {n} seed(s)" + (", +-: half-width of the 95 % interval"
                                             if n > 1 else ""))
    head = "omega [rad/s]".ljust(26) + "".join(f"{w:>15g}" for w in omegas)
    lines += ["", "Table I: backlash metrics, mm (undisturbed; mean of channels 3 and 4; L_b in "
              "the reach form of SPEC.md section 4)", head]
    for metric in ("W_b", "L_b"):
        for c in controllers:
            lines.append(f"{metric} {c} (ours)".ljust(26) + "".join(
                _value(idx.get((c, w, False)), f"{metric}_mm", 15, 3) for w in omegas))
        for c in ("ff", "imndi"):
            lines.append(f"{metric} {c} (paper)".ljust(26) + "".join(
                f"{'':>15}" if i is None else f"{PAPER_TABLE_I[metric][c][i]:15.3f}"
                for i in paper_w))
        lines.append(f"{metric} ideal".ljust(26) + "".join(
            f"{(0.0 if metric == 'W_b' else 2 * math.sqrt(2) * AMPLITUDE_MM):15.3f}"
            for _ in omegas))
    table = [(w, d) for w in omegas for d in (False, True)]
    head_ii = "omega/disturbed".ljust(26) + "".join(f"{f'{w:g}/' + ('y' if d else 'n'):>14s}"
                                                    for w, d in table)
    lines += ["", "Table II: RMS tracking error (ours mm; paper in its unit) and improvement vs FF",
              head_ii]
    for c in controllers:
        lines.append(f"RMS {c} (ours)".ljust(26) + "".join(
            _value(idx.get((c, w, d)), "rms_mm", 14, 3) for w, d in table))
    for c in controllers:
        if c != "ff":
            lines.append(f"improv. {c} % (ours)".ljust(26) + "".join(
                _value(idx.get((c, w, d)), "rms_improvement_pct", 14, 1) for w, d in table))
    for label, col in (("RMS FF (paper)", 0), ("RMS IM-NDI (paper)", 1),
                       ("improv. % (paper)", 2)):
        lines.append(label.ljust(26) + "".join(
            f"{PAPER_TABLE_II[cell][col]:14.2f}" if cell in PAPER_TABLE_II else f"{'':>14}"
            for cell in table))
    lines += ["", "Command activity, servos 3 and 4 (ours): RMS of the increment per 60 Hz sample"
              " (deg) and samples at the servo limits (%) over the steady window; du run: that RMS"
              " over the whole run, warm-up included", head_ii]
    for label, name, digits in (("du RMS {} (deg)", "du_rms_deg", 2),
                                ("at limit {} (%)", "at_limit_pct", 1),
                                ("du run {} (deg)", "du_rms_run_deg", 2)):
        for c in controllers:
            lines.append(label.format(c).ljust(26) + "".join(
                _value(idx.get((c, w, d)), name, 14, digits) for w, d in table))
    return "\n".join(lines)
