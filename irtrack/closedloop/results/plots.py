"""PNG figures of a grid (matplotlib, Agg backend).

Both take the CaseFigures dicts of grid.run_grid(..., with_trace=True) (one run per cell is
drawn: the last of the cell's seeds) and an output folder, and give the paths of the PNGs:
- ``plot_loops``: per controller, measurement vs reference of channel 3 (mm) per omega,
  undisturbed, with the ideal segment and where W_b and L_b are measured (like Sun et al.
  2022, Figs. 6c, 7c); each panel gives channel 3's W_b and L_b and the mean of channels 3
  and 4, the figure Tables I-II report;
- ``plot_error_distributions``: tracking-error histograms (mm) per omega, with and without
  the disturbance (like Fig. 13), with each run's RMS (mean of the two channels, as Table II).
``loop_figure`` and ``error_figure`` build the figures without writing them. Every loop
figure has one layout (size, panels, axis limits +-LOOP_LIMIT_FACTOR A), whatever its data;
constrained layout keeps every label inside the canvas; a figure that is not defined (NaN, a
loop that does not cross y = 0) reads "no steady cycle". Rows without a trace are skipped.

The PNGs are written as every output is (irtrack.io.files): each to a temporary file renamed
into place, an existing file kept as ``<name>.bak``, never over a link, a device or a
folder. Given ``outputs`` (a files.Outputs), they are staged in that set of the run's
outputs and committed with it; otherwise the PNGs of one call are written all or none.
"""

from __future__ import annotations

import contextlib
import math
import textwrap
from pathlib import Path

import numpy as np

from controller import ControllerError, loop_geometry, steady_cycle
from irtrack.closedloop.experiments.grid import GRID_CONTROLLERS
from irtrack.closedloop.experiments.scenario import AMPLITUDE_MM, OMEGAS_RAD_S
from irtrack.closedloop.results.tables import table_rows
from irtrack.io.files import Outputs

SHORT_NAMES = {  # figure titles (the long descriptions: factories.CONTROLLER_LABELS, README)
    "ff": "FF",
    "imndi": "IM-NDI (receding horizon, recommended)",
    "imndi-paper": "IM-NDI (literal eq. 23)",
    "indi": "INDI",
    "pid": "PID",
}
DPI = 110
PANEL_IN = 3.6  # width and height of one panel, inches
LOOP_LIMIT_FACTOR = 1.5  # loop axes span +-1.5 A
NOT_DEFINED = "no steady cycle"


def _pyplot():
    """matplotlib.pyplot on the file-only Agg backend (imported on first use: plots are
    optional output)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _mm(value, digits: int = 2) -> str:
    """'0.05 mm', or NOT_DEFINED for NaN / None."""
    if value is None or not math.isfinite(value):
        return NOT_DEFINED
    return f"{value:.{digits}f} mm"


def _pair(name: str, channel3, mean) -> str:
    """'W_b 0.05 mm (ch. 3), 0.04 mm (mean of 3, 4)': channel 3 as drawn, the mean as the
    tables give it; 'W_b: no steady cycle' when neither is defined."""
    if not any(v is not None and math.isfinite(v) for v in (channel3, mean)):
        return f"{name}: {NOT_DEFINED}"
    return f"{name} {_mm(channel3)} (ch. 3), {_mm(mean)} (mean of 3, 4)"


def _name(controller: str) -> str:
    return SHORT_NAMES.get(controller, controller)


def _loop_panel(ax, w: float, row: dict | None, a: float, lim: float) -> None:
    """One omega: frames, steady cycle, ideal, W_b and L_b of channel 3, the metrics box."""
    ax.set_title(f"\u03c9 = {w:g} rad/s" + (f", seed {row['seed']}" if row else ""), fontsize=9)
    ax.set_xlabel("reference z3 [mm]")
    ax.set_ylabel("measured z3 [mm]")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    if not row or "_trace" not in row:
        ax.text(0.5, 0.5, "not run", transform=ax.transAxes, ha="center", va="center")
        return
    tr = row["_trace"]
    ref, meas = tr["ref_mm"][:, 0], tr["meas_mm"][:, 0]
    ax.plot(ref, meas, ".", ms=1.5, color="0.65", zorder=1)
    outside = np.nanmax(np.abs(np.r_[ref, meas])) > lim if len(ref) else False
    try:
        theta, x, y = steady_cycle(ref, meas, w * tr["t_s"])
    except ControllerError:
        theta = None
    if theta is not None:
        ax.plot(np.append(x, x[0]), np.append(y, y[0]), "-", color="C0", lw=1.5, zorder=2)
        g = loop_geometry(x, y, theta, a)
        if math.isfinite(g["x_rise_mm"]) and math.isfinite(g["x_fall_mm"]):
            ax.plot([g["x_fall_mm"], g["x_rise_mm"]], [0, 0], "-", color="C3", lw=3, zorder=4)
        lo, hi = g["s_lo_mm"] / np.sqrt(2), g["s_hi_mm"] / np.sqrt(2)
        if hi > lo:
            ax.plot([lo, hi], [lo, hi], "-", color="C2", lw=5, alpha=0.45, zorder=3)
    ax.plot([-a, a], [-a, a], "--", color="k", lw=1.2, zorder=5)  # ideal, over the L_b line
    text = "\n".join(_pair(name, row[f"{name}_per_channel_mm"][0], row[f"{name}_mm"])
                     for name in ("W_b", "L_b"))
    if outside:
        text += f"\nnot shown: beyond \u00b1{lim:g} mm"
    ax.text(0.97, 0.03, text, transform=ax.transAxes, ha="right", va="bottom", fontsize=6.5,
            bbox={"facecolor": "white", "edgecolor": "0.8", "alpha": 0.9, "pad": 2}, zorder=6)


def _loop_legend(fig, n_panels: int) -> None:
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], ls="", marker=".", color="0.65", label="measured frames"),
        Line2D([], [], color="C0", lw=1.5, label="steady cycle (channel 3)"),
        Line2D([], [], color="k", ls="--", lw=1.2, label="ideal"),
        Line2D([], [], color="C3", lw=3, label="W_b: width at y = 0"),
        Line2D([], [], color="C2", lw=5, alpha=0.45, label="L_b: reach along the ideal"),
    ]
    fig.legend(handles=handles, loc="outside lower center", fontsize=8, frameon=False,
               ncols=len(handles) if n_panels >= 3 else 1)


def loop_figure(rows: list[dict | None], controller: str, omegas=OMEGAS_RAD_S,
                amplitude_mm: float = AMPLITUDE_MM):
    """The loop figure of one controller: rows[i] is its undisturbed run at omegas[i] (or
    None). Returns the matplotlib Figure (the caller closes it)."""
    plt = _pyplot()
    n = len(omegas)
    fig, axes = plt.subplots(1, n, figsize=(PANEL_IN * n, PANEL_IN + 1.0), dpi=DPI,
                             layout="constrained", squeeze=False)
    lim = LOOP_LIMIT_FACTOR * amplitude_mm
    for ax, w, row in zip(axes[0], omegas, rows, strict=True):
        _loop_panel(ax, w, row, amplitude_mm, lim)
    title = f"{_name(controller)}: measured against reference, undisturbed"
    fig.suptitle(textwrap.fill(title, width=int(30 * n)))
    _loop_legend(fig, n)
    return fig


def _staged(outputs: Outputs | None):
    """The set the PNGs are staged in: `outputs`, or a set of their own committed on leaving."""
    return contextlib.nullcontext(outputs) if outputs is not None else Outputs()


def _save(fig, path: Path, out: Outputs) -> None:
    """Stage `fig` as the PNG `path` in `out` (the figure is closed in any case)."""
    plt = _pyplot()
    try:
        # the format named: the temporary file's name does not end in .png
        out.write(path, lambda tmp: fig.savefig(tmp, dpi="figure", format="png"), "plot")
    finally:
        plt.close(fig)


def plot_loops(grid: list[dict], out_dir, controllers=GRID_CONTROLLERS,
               outputs: Outputs | None = None) -> list[Path]:
    """One PNG per controller, ``loops_<controller>.png`` (see loop_figure), in `out_dir`
    (created); outputs: stage them in this set (see the module docstring)."""
    out_dir = Path(out_dir)
    idx = table_rows(grid)
    written = []
    with _staged(outputs) as out:
        for c in controllers:
            rows = [idx.get((c, float(w), False)) for w in OMEGAS_RAD_S]
            if not any(r and "_trace" in r for r in rows):
                continue
            path = out_dir / f"loops_{c}.png"
            _save(loop_figure(rows, c), path, out)
            written.append(path)
    return written


def error_figure(grid: list[dict], controllers=("ff", "imndi"), omegas=OMEGAS_RAD_S):
    """Tracking-error histograms per omega (columns), undisturbed and disturbed (rows), one
    colour per controller; None when no row has a trace."""
    plt = _pyplot()
    idx = table_rows(grid)
    fig, axes = plt.subplots(2, len(omegas), figsize=(PANEL_IN * len(omegas), 6.4), dpi=DPI,
                             layout="constrained", sharex=True, squeeze=False)
    bins = np.linspace(-4.5, 4.5, 181)
    drew = False
    for j, w in enumerate(omegas):
        for i, d in enumerate((False, True)):
            ax = axes[i, j]
            seeds = []
            for k, c in enumerate(controllers):
                row = idx.get((c, float(w), d))
                if not row or "_trace" not in row:
                    continue
                err = (row["_trace"]["meas_mm"] - row["_trace"]["ref_mm"]).ravel()
                ax.hist(err[np.isfinite(err)], bins=bins, density=True, histtype="stepfilled",
                        alpha=0.45, color=f"C{k}", label=f"{_name(c).split(' ')[0]}: RMS "
                        f"{_mm(row['rms_mm'])}")
                seeds.append(row["seed"])
                drew = True
            seed = f", seed {seeds[0]}" if seeds and len(set(seeds)) == 1 else ""
            ax.set_title(f"\u03c9 = {w:g} rad/s, {'disturbed' if d else 'undisturbed'}{seed}",
                         fontsize=9)
            ax.set_ylabel("probability density [1/mm]")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7, loc="upper left")
            ax.grid(alpha=0.3)
            if i == 1:
                ax.set_xlabel("measured - reference [mm]")
    if not drew:
        plt.close(fig)
        return None
    fig.suptitle("Tracking error, channels 3 and 4, steady window (RMS: mean of the two "
                 "channels, as Table II)")
    return fig


def plot_error_distributions(grid: list[dict], out_dir, controllers=("ff", "imndi"),
                             outputs: Outputs | None = None) -> list[Path]:
    """``error_distributions.png`` (see error_figure) in `out_dir`, or nothing when no row has
    a trace; outputs: stage it in this set (see the module docstring)."""
    fig = error_figure(grid, controllers)
    if fig is None:
        return []
    path = Path(out_dir) / "error_distributions.png"
    with _staged(outputs) as out:
        _save(fig, path, out)
    return [path]
