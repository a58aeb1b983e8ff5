"""The PNG figures: every text inside the canvas, no 'nan', one layout for every controller."""

import math

import matplotlib
import numpy as np
import pytest

from controller import backlash_metrics
from irtrack.closedloop.experiments.grid import GRID_CONTROLLERS
from irtrack.closedloop.experiments.scenario import AMPLITUDE_MM, OMEGAS_RAD_S
from irtrack.closedloop.results.plots import (
    NOT_DEFINED,
    error_figure,
    loop_figure,
    plot_error_distributions,
    plot_loops,
)

matplotlib.use("Agg")


def play(x: np.ndarray, width: float) -> np.ndarray:
    """Backlash (play operator) of width `width` on the samples x."""
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, len(x)):
        y[k] = min(max(y[k - 1], x[k] - width / 2), x[k] + width / 2)
    return y


def run_row(controller: str, omega: float, disturbed: bool, seed: int, width: float,
            offset: float = 0.0) -> dict:
    """A row of grid.run_grid with a trace: channel 3 a backlash loop of `width` (shifted by
    `offset`), channel 4 a slightly wider one; the figures computed from them as cases does."""
    t = np.arange(1000) / 250.0 + 6.0
    ref = AMPLITUDE_MM * np.sin(omega * t)
    meas = np.column_stack([play(ref, width) + offset, play(ref, 1.2 * width) + offset])
    rng = np.random.default_rng(seed)
    meas = meas + rng.normal(0.0, 0.02, meas.shape)
    refs = np.column_stack([ref, ref])
    w, lb = [], []
    for c in range(2):
        m = backlash_metrics(refs[:, c], meas[:, c], omega * t, AMPLITUDE_MM)
        w.append(m.W_b_mm)
        lb.append(m.L_b_mm)
    rms = float(np.mean(np.sqrt(np.mean((meas - refs) ** 2, axis=0))))
    return {"controller": controller, "omega": omega, "disturbed": disturbed, "seed": seed,
            "W_b_mm": float(np.mean(w)), "L_b_mm": float(np.mean(lb)), "rms_mm": rms,
            "W_b_per_channel_mm": tuple(w), "L_b_per_channel_mm": tuple(lb),
            "_trace": {"t_s": t, "ref_mm": refs, "meas_mm": meas}}


@pytest.fixture(scope="module")
def grid() -> list[dict]:
    """Every controller and cell; imndi-paper at omega 12 a loop that never crosses y = 0
    (W_b NaN, the case that read 'W_b = nan mm') going beyond the axes."""
    rows = []
    for i, c in enumerate(GRID_CONTROLLERS):
        for w in OMEGAS_RAD_S:
            for d in (False, True):
                offset = 6.0 if (c == "imndi-paper" and w == 12.0) else 0.0
                rows.append(run_row(c, w, d, seed=10 * i, width=0.5 + 0.4 * i, offset=offset))
    return rows


def check_texts(fig) -> list[str]:
    """The texts of a drawn figure: titles, labels, legends and annotations each inside the
    canvas (to half a pixel), and everything drawn, tick labels included, inside it too
    (Figure.get_tightbbox: the ticks outside the view, which are not drawn, left out)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width, height = fig.canvas.get_width_height()
    drawn = fig.get_tightbbox(renderer)  # inches
    w_in, h_in = fig.get_size_inches()
    assert drawn.x0 >= -0.01 and drawn.y0 >= -0.01 and drawn.x1 <= w_in + 0.01 \
        and drawn.y1 <= h_in + 0.01, (drawn, w_in, h_in)
    ticks = {id(t) for ax in fig.axes for t in (*ax.get_xticklabels(), *ax.get_yticklabels())}
    texts = []
    for t in fig.findobj(matplotlib.text.Text):
        if not t.get_visible() or not t.get_text().strip():
            continue
        texts.append(t.get_text())
        if id(t) in ticks:
            continue
        box = t.get_window_extent(renderer)
        assert box.x0 >= -0.5 and box.y0 >= -0.5, (t.get_text(), box)
        assert box.x1 <= width + 0.5 and box.y1 <= height + 0.5, (t.get_text(), box)
    return texts


@pytest.mark.medium
def test_the_undefined_W_b_reads_no_steady_cycle(grid):
    """imndi-paper at omega 12 (W_b NaN): 'no steady cycle', no 'nan', texts inside."""
    from irtrack.closedloop.results.tables import table_rows

    idx = table_rows(grid)
    fig = loop_figure([idx[("imndi-paper", 12.0, False)]], "imndi-paper", omegas=(12.0,))
    texts = check_texts(fig)
    matplotlib.pyplot.close(fig)
    assert any(f"W_b: {NOT_DEFINED}" in t for t in texts)
    assert not any("nan" in t.lower() for t in texts)


@pytest.mark.slow
def test_every_loop_figure_has_one_layout_and_its_labels_inside(grid):
    """Five controllers, one layout: the same canvas and the same panel positions (to 1 px);
    every text inside the canvas; the W_b that is not defined reads 'no steady cycle'."""
    from irtrack.closedloop.results.tables import table_rows

    idx = table_rows(grid)
    layouts, all_texts = [], {}
    for c in GRID_CONTROLLERS:
        fig = loop_figure([idx[(c, w, False)] for w in OMEGAS_RAD_S], c)
        texts = check_texts(fig)
        all_texts[c] = texts
        assert not any("nan" in t.lower().split() or "nan mm" in t.lower() for t in texts)
        for ax in fig.axes:
            assert ax.get_ylabel() and ax.get_xlabel()
        layouts.append((fig.canvas.get_width_height(),
                        np.array([ax.get_position().bounds for ax in fig.axes])))
        matplotlib.pyplot.close(fig)
    size0, boxes0 = layouts[0]
    for size, boxes in layouts[1:]:
        assert size == size0
        np.testing.assert_allclose(boxes, boxes0, atol=1.0 / size0[0])
    assert any(NOT_DEFINED in t for t in all_texts["imndi-paper"])
    assert any("(mean of 3, 4)" in t for t in all_texts["ff"])
    assert all(len(max(all_texts[c], key=len).splitlines()[0]) < 80 for c in GRID_CONTROLLERS)


@pytest.mark.slow
def test_error_figure_has_y_labels_and_its_labels_inside(grid):
    fig = error_figure(grid)
    texts = check_texts(fig)
    assert all(ax.get_ylabel() for ax in fig.axes)
    assert not any("nan" in t.lower() for t in texts)
    matplotlib.pyplot.close(fig)


@pytest.mark.slow
def test_plot_files_are_written_one_per_controller(grid, tmp_path):
    """plot_loops + plot_error_distributions: one PNG per controller asked for and the
    histograms, the loop PNGs of one size (the NaN case among them)."""
    from PIL import Image

    controllers = ("ff", "imndi-paper")
    paths = plot_loops(grid, tmp_path, controllers) + plot_error_distributions(grid, tmp_path)
    assert sorted(p.name for p in paths) == sorted(
        [f"loops_{c}.png" for c in controllers] + ["error_distributions.png"])
    sizes = {Image.open(p).size for p in paths if p.name.startswith("loops_")}
    assert len(sizes) == 1
    assert not math.isnan(sum(next(iter(sizes))))


def _small_grid() -> list[dict]:
    """FF's four undisturbed cells and FF's one disturbed cell at omega 3: enough for one loop
    figure and the histograms."""
    rows = [run_row("ff", w, False, seed=1, width=0.5) for w in OMEGAS_RAD_S]
    return rows + [run_row("ff", 3.0, True, seed=1, width=0.5)]


def _left(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.medium
def test_an_existing_png_is_kept_as_a_backup_and_no_temporary_is_left(tmp_path):
    """Written again over the same folder: the old files as .bak, the new ones whole PNGs."""
    grid = _small_grid()
    (tmp_path / "loops_ff.png").write_bytes(b"old figure")
    paths = plot_loops(grid, tmp_path, ("ff",)) + plot_error_distributions(grid, tmp_path)
    assert _left(tmp_path) == ["error_distributions.png", "loops_ff.png", "loops_ff.png.bak"]
    assert (tmp_path / "loops_ff.png.bak").read_bytes() == b"old figure"
    assert all(p.read_bytes().startswith(b"\x89PNG\r\n\x1a\n") for p in paths)


@pytest.mark.medium
def test_a_link_or_a_folder_in_the_way_is_never_replaced(tmp_path):
    from irtrack.records.errors import OutputError

    target = tmp_path / "elsewhere.png"
    target.write_bytes(b"not ours")
    (tmp_path / "loops_ff.png").symlink_to(target)
    with pytest.raises(OutputError, match="symbolic link"):
        plot_loops(_small_grid(), tmp_path, ("ff",))
    (tmp_path / "error_distributions.png").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        plot_error_distributions(_small_grid(), tmp_path)
    assert target.read_bytes() == b"not ours" and (tmp_path / "loops_ff.png").is_symlink()
    assert _left(tmp_path) == ["elsewhere.png", "error_distributions.png", "loops_ff.png"]


@pytest.mark.medium
def test_ctrl_c_while_saving_leaves_nothing_behind(tmp_path, monkeypatch):
    """Interrupted while the second PNG of a call is saved: none of its PNGs written, no
    temporary left."""
    import matplotlib.figure

    grid = _small_grid() + [run_row("pid", 3.0, False, seed=2, width=0.9)]
    real, calls = matplotlib.figure.Figure.savefig, []

    def savefig(self, *args, **kwargs):
        calls.append(args[0])
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    with pytest.raises(KeyboardInterrupt):
        plot_loops(grid, tmp_path / "figs", ("ff", "pid"))
    assert len(calls) == 2
    assert _left(tmp_path) == []  # the folder made for them removed again


@pytest.mark.medium
def test_pngs_staged_in_a_run_s_outputs_appear_with_them(tmp_path):
    """With outputs=: nothing on disk until the set is committed, then every file at once."""
    from irtrack.io.files import Outputs

    grid = _small_grid()
    with Outputs() as out:
        paths = plot_loops(grid, tmp_path, ("ff",), outputs=out)
        paths += plot_error_distributions(grid, tmp_path, outputs=out)
        assert not any(p.exists() for p in paths)
    assert all(p.is_file() for p in paths)
    assert not [n for n in _left(tmp_path) if ".tmp" in n]
