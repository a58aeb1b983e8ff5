"""PNG figures of the whole wing (matplotlib, Agg backend), written as closedloop.plots writes.

Both take the rows of table.run_wing_grid(..., with_trace=True) (the first seed of each cell
is drawn) and give the paths of the PNGs:
- ``plot_spanwise``: per shape and disturbed flag, ``wing_<shape>[_gust].png``: heat maps of
  the spanwise shape over time (station 1..12 vertical, time horizontal, z in mm on one colour
  scale): the reference, then what each controller's loop measured;
- ``plot_station_error``: ``wing_station_error.png``: the RMS error per station (mm, mean over
  seeds) of each controller, one panel per shape (undisturbed and with the gust).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from irtrack.closedloop.results.plots import _pyplot, _save, _staged
from irtrack.closedloop.wing.scenario import N_STATIONS, SHAPES
from irtrack.io.files import Outputs

DPI = 110


def _first(rows: list[dict], controller: str, shape: str, disturbed: bool) -> dict | None:
    for r in rows:
        if (r["controller"], r["shape"], bool(r["disturbed"])) == (controller, shape, disturbed) \
                and "_trace" in r:
            return r
    return None


def spanwise_figure(rows: list[dict], shape: str, disturbed: bool, controllers):
    """Heat maps station vs time of the reference and each controller's measurement."""
    plt = _pyplot()
    runs = [(c, _first(rows, c, shape, disturbed)) for c in controllers]
    runs = [(c, r) for c, r in runs if r is not None]
    fig, axes = plt.subplots(len(runs) + 1, 1, figsize=(9.0, 1.7 * (len(runs) + 1)),
                             sharex=True, constrained_layout=True, dpi=DPI)
    tr = runs[0][1]["_trace"]
    lim = float(np.nanmax(np.abs(tr["z_ref_mm"]))) * 1.2
    extent = (float(tr["t_s"][0]), float(tr["t_s"][-1]), N_STATIONS + 0.5, 0.5)
    panels = [("reference", tr["z_ref_mm"])] + [(f"measured, {c}", r["_trace"]["z_measured_mm"])
                                                for c, r in runs]
    for ax, (title, z) in zip(axes, panels, strict=True):
        im = ax.imshow(np.asarray(z, float).T, aspect="auto", extent=extent, cmap="coolwarm",
                       vmin=-lim, vmax=lim, interpolation="nearest")
        ax.set_title(title, fontsize=9, loc="left")
        ax.set_ylabel("station")
    axes[-1].set_xlabel("time [s]")
    fig.colorbar(im, ax=axes, label="z [mm]", shrink=0.8)
    fig.suptitle(f"whole wing, {shape}{' with the gust' if disturbed else ''}: spanwise shape"
                 " over time", fontsize=10)
    return fig


def station_error_figure(cells: list[dict], controllers):
    """RMS error per station (mm) of each controller, per shape, from the aggregated cells."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(SHAPES), figsize=(3.2 * len(SHAPES), 5.6), sharey=True,
                             constrained_layout=True, dpi=DPI)
    stations = np.arange(1, N_STATIONS + 1)
    for row, disturbed in enumerate((False, True)):
        for col, shape in enumerate(SHAPES):
            ax = axes[row, col]
            for c in controllers:
                cell = next((x for x in cells if (x["controller"], x["shape"],
                                                  x["disturbed"]) == (c, shape, disturbed)),
                            None)
                if cell is not None:
                    ax.plot(stations, cell["rms_per_station_mm"], marker="o", ms=3, label=c)
            ax.set_title(f"{shape}{', gust' if disturbed else ''}", fontsize=9)
            ax.set_xlabel("station")
            ax.set_yscale("log")
    axes[0, 0].set_ylabel("RMS error [mm]")
    axes[1, 0].set_ylabel("RMS error [mm]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=8)
    return fig


def plot_spanwise(rows: list[dict], out_dir, controllers, outputs: Outputs | None = None
                  ) -> list[Path]:
    """``wing_<shape>[_gust].png`` per shape and flag with a trace (module docstring)."""
    written = []
    with _staged(outputs) as out:
        for shape in SHAPES:
            for disturbed in (False, True):
                if not any(_first(rows, c, shape, disturbed) for c in controllers):
                    continue
                path = Path(out_dir) / f"wing_{shape}{'_gust' if disturbed else ''}.png"
                _save(spanwise_figure(rows, shape, disturbed, controllers), path, out)
                written.append(path)
    return written


def plot_station_error(cells: list[dict], out_dir, controllers,
                       outputs: Outputs | None = None) -> list[Path]:
    """``wing_station_error.png`` (module docstring)."""
    path = Path(out_dir) / "wing_station_error.png"
    with _staged(outputs) as out:
        _save(station_error_figure(cells, controllers), path, out)
    return [path]
