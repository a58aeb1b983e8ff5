"""Tables I and II of Sun et al. 2022 with ours beside them (SPEC.md section 4).

``format_tables(grid)`` takes the CaseFigures dicts of grid.run_grid and gives the text of
Table I (W_b, L_b in mm, undisturbed, mean of channels 3 and 4) and Table II (RMS tracking
error, ours in mm and the paper's in its unit, and the improvement over FF in %), with the
paper's rows (``PAPER_TABLE_I``, ``PAPER_TABLE_II``) and the ideal values.
"""

from __future__ import annotations

import math

import numpy as np

from controller import improvement_percent
from irtrack.closedloop.factories import CONTROLLER_LABELS
from irtrack.closedloop.grid import GRID_CONTROLLERS
from irtrack.closedloop.scenario import AMPLITUDE_MM, OMEGAS_RAD_S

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


def table_rows(grid: list[dict]) -> dict:
    """Index the grid: (controller, omega, disturbed) -> row."""
    return {(r["controller"], float(r["omega"]), bool(r["disturbed"])): r for r in grid}


def format_tables(grid: list[dict], controllers=GRID_CONTROLLERS) -> str:
    """Table I (W_b, L_b, undisturbed) and Table II (RMS, improvement vs FF) with the paper's
    values beside ours."""
    idx = table_rows(grid)
    lines = ["Controllers:"] + [f"  {c:12s} {CONTROLLER_LABELS[c]}" for c in controllers]
    head = "omega [rad/s]".ljust(26) + "".join(f"{w:>10g}" for w in OMEGAS_RAD_S)
    lines += ["", "Table I: backlash metrics, mm (undisturbed; mean of channels 3 and 4)", head]
    for metric in ("W_b", "L_b"):
        for c in controllers:
            vals = [idx.get((c, w, False), {}).get(f"{metric}_mm", np.nan) for w in OMEGAS_RAD_S]
            lines.append(f"{metric} {c} (ours)".ljust(26) + "".join(f"{v:10.3f}" for v in vals))
        for c in ("ff", "imndi"):
            lines.append(f"{metric} {c} (paper)".ljust(26)
                         + "".join(f"{v:10.3f}" for v in PAPER_TABLE_I[metric][c]))
        lines.append(f"{metric} ideal".ljust(26) + "".join(
            f"{(0.0 if metric == 'W_b' else 2 * math.sqrt(2) * AMPLITUDE_MM):10.3f}"
            for _ in OMEGAS_RAD_S))
    cells = [(w, d) for w in OMEGAS_RAD_S for d in (False, True)]
    lines += ["", "Table II: RMS tracking error (ours mm; paper in its unit) and improvement vs FF",
              "omega/disturbed".ljust(26) + "".join(f"{f'{w:g}/' + ('y' if d else 'n'):>9s}"
                                                   for w, d in cells)]
    for c in controllers:
        vals = [idx.get((c, w, d), {}).get("rms_mm", np.nan) for w, d in cells]
        lines.append(f"RMS {c} (ours)".ljust(26) + "".join(f"{v:9.3f}" for v in vals))
    for c in controllers:
        if c == "ff":
            continue
        vals = []
        for w, d in cells:
            ff, other = idx.get(("ff", w, d)), idx.get((c, w, d))
            vals.append(improvement_percent(ff["rms_mm"], other["rms_mm"]) if ff and other
                        else np.nan)
        lines.append(f"improv. {c} % (ours)".ljust(26) + "".join(f"{v:9.1f}" for v in vals))
    lines.append("RMS FF (paper)".ljust(26) + "".join(
        f"{PAPER_TABLE_II[cell][0]:9.2f}" for cell in cells))
    lines.append("RMS IM-NDI (paper)".ljust(26) + "".join(
        f"{PAPER_TABLE_II[cell][1]:9.2f}" for cell in cells))
    lines.append("improv. % (paper)".ljust(26) + "".join(
        f"{PAPER_TABLE_II[cell][2]:9.1f}" for cell in cells))
    return "\n".join(lines)
