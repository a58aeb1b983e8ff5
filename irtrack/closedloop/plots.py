"""PNG figures of a grid (matplotlib, Agg backend).

Both functions take the CaseFigures dicts of grid.run_grid(..., with_trace=True) and an
output folder, and give the paths of the PNG files written:
- ``plot_loops``: per controller, measurement vs reference of channel 3 (mm) per omega,
  undisturbed, with the ideal segment and where W_b and L_b are measured (like Sun et al.
  2022, Figs. 6c, 7c);
- ``plot_error_distributions``: tracking-error histograms (mm) per omega, with and without
  the disturbance (like Fig. 13).
Rows without a trace are skipped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller import loop_geometry, steady_cycle
from irtrack.closedloop.factories import CONTROLLER_LABELS
from irtrack.closedloop.grid import GRID_CONTROLLERS
from irtrack.closedloop.scenario import AMPLITUDE_MM, OMEGAS_RAD_S
from irtrack.closedloop.tables import table_rows


def _pyplot():
    """matplotlib.pyplot on the file-only Agg backend (imported on first use: plots are
    optional output)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_loops(grid: list[dict], out_dir, controllers=GRID_CONTROLLERS) -> list:
    """One PNG per controller: measurement vs reference (channel 3) per omega, undisturbed,
    with the ideal segment and where W_b and L_b are measured (like Sun et al. Figs. 6c, 7c)."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    idx = table_rows(grid)
    written = []
    a = AMPLITUDE_MM
    for c in controllers:
        rows = [idx.get((c, w, False)) for w in OMEGAS_RAD_S]
        if not any(r and "_trace" in r for r in rows):
            continue
        fig, axes = plt.subplots(1, len(OMEGAS_RAD_S), figsize=(4.2 * len(OMEGAS_RAD_S), 4.4))
        for ax, w, row in zip(np.atleast_1d(axes), OMEGAS_RAD_S, rows, strict=True):
            if not row or "_trace" not in row:
                ax.set_visible(False)
                continue
            tr = row["_trace"]
            ax.plot(tr["ref_mm"][:, 0], tr["meas_mm"][:, 0], ".", ms=1.5, color="0.6",
                    label="measured frames")
            theta, x, y = steady_cycle(tr["ref_mm"][:, 0], tr["meas_mm"][:, 0], w * tr["t_s"])
            ax.plot(np.append(x, x[0]), np.append(y, y[0]), "-", color="C0", lw=1.5,
                    label="steady cycle")
            ax.plot([-a, a], [-a, a], "k--", lw=1, label="ideal")
            g = loop_geometry(x, y, theta, a)
            ax.plot([g["x_fall_mm"], g["x_rise_mm"]], [0, 0], "-", color="C3", lw=3,
                    label=f"W_b = {row['W_b_per_channel_mm'][0]:.2f} mm")
            lo, hi = g["s_lo_mm"] / np.sqrt(2), g["s_hi_mm"] / np.sqrt(2)
            ax.plot([lo, hi], [lo, hi], "-", color="C2", lw=3, alpha=0.6,
                    label=f"L_b = {row['L_b_per_channel_mm'][0]:.2f} mm")
            ax.set_title(f"omega = {w:g} rad/s")
            ax.set_xlabel("reference z3 [mm]")
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper left")
        np.atleast_1d(axes)[0].set_ylabel("measured z3 [mm]")
        fig.suptitle(f"{c}: measurement against reference, undisturbed (channel 3)\n"
                     f"{CONTROLLER_LABELS[c]}", fontsize=9)
        fig.tight_layout()
        path = out_dir / f"loops_{c}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def plot_error_distributions(grid: list[dict], out_dir, controllers=("ff", "imndi")) -> list:
    """Tracking-error histograms per omega, with and without disturbance (like Sun et al.
    Fig. 13), for the given controllers."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    idx = table_rows(grid)
    fig, axes = plt.subplots(2, len(OMEGAS_RAD_S), figsize=(4.2 * len(OMEGAS_RAD_S), 7),
                             sharex=True)
    bins = np.linspace(-4.5, 4.5, 181)
    drew = False
    for j, w in enumerate(OMEGAS_RAD_S):
        for i, d in enumerate((False, True)):
            ax = axes[i, j]
            for k, c in enumerate(controllers):
                row = idx.get((c, w, d))
                if not row or "_trace" not in row:
                    continue
                err = (row["_trace"]["meas_mm"] - row["_trace"]["ref_mm"]).ravel()
                ax.hist(err, bins=bins, density=True, histtype="stepfilled", alpha=0.45,
                        color=f"C{k}", label=f"{c}: RMS {row['rms_mm']:.2f} mm")
                drew = True
            ax.set_title(f"omega = {w:g} rad/s, {'disturbed' if d else 'undisturbed'}")
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
            if i == 1:
                ax.set_xlabel("tracking error, measured - reference [mm]")
    if not drew:
        plt.close(fig)
        return []
    fig.suptitle("Tracking-error distributions (channels 3 and 4, steady window)")
    fig.tight_layout()
    path = out_dir / "error_distributions.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
