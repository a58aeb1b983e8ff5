"""Campaigns: the built-ins, the run list (keys, seeds, draws), validation of the TOML with
one-line errors, a run as a pure task, the Parquet store."""

import copy
import math

import pyarrow.parquet as pq
import pytest

from irtrack.closedloop.experiments.cases import run_case
from irtrack.closedloop.experiments.grid import grid_scenarios
from irtrack.closedloop.sweep.build import plant_and_sensor
from irtrack.closedloop.sweep.campaign import Campaign, builtin_names, load_campaign
from irtrack.closedloop.sweep.store import ResultStore
from irtrack.closedloop.sweep.task import COLUMNS, run_task
from irtrack.records.errors import ConfigError

REQUIRED = {"controller", "omega_rad_s", "disturbed", "seed", "backlash_deg", "rms_mm", "W_b_mm",
            "L_b_mm"}

TINY = {"name": "tiny", "replicates": 2,
        "scenario": {"settle_s": 1.0, "duration_s": 2.0},
        "axes": {"controller": ["ff", "pid"], "omega_rad_s": [12.0], "disturbed": [False, True],
                 "backlash_deg": [4.0, 8.0]}}


def test_builtins_load_and_smoke_is_small_with_the_columns_asked_for():
    assert {"smoke", "paper", "robustness", "multirate"} <= set(builtin_names())
    for name in builtin_names():
        assert load_campaign(name).n_runs > 0
    smoke = load_campaign("smoke")
    assert 16 <= smoke.n_runs <= 32
    assert REQUIRED <= {name for name, _ in COLUMNS}
    assert load_campaign("robustness").n_runs == 2000  # 100 draws x 5 controllers x 2 x 2


def test_keys_are_unique_and_controllers_of_a_cell_share_its_seeds():
    c = load_campaign("robustness")
    runs = [c.run(i) for i in range(0, c.n_runs, 7)] + [c.run(c.n_runs - 1)]
    assert len({r.key for r in runs}) == len(runs)
    cells = {}
    for i in range(50):
        r = c.run(i)
        cells.setdefault(r.cell, set()).add((r.seed, r.setup_seed, r.parameters))
    assert all(len(v) == 1 for v in cells.values())  # 5 controllers, one seed and plant per cell
    assert len(cells) == 10
    with pytest.raises(ConfigError, match="out of range"):
        c.run(c.n_runs)


def test_paper_campaign_runs_are_the_table_grid_over_seeds():
    """The paper campaign's (controller, omega, disturbed, seed, set-up seed) are those of
    irtrack-run --table --seeds 10, so that its rows can be checked against the table."""
    c = load_campaign("paper")
    ours = {(r.controller, r.omega_rad_s, r.disturbed, r.seed, r.setup_seed)
            for r in map(c.run, range(c.n_runs))}
    grid = {(s.controller, s.omega_rad_s, s.disturbed, s.seed, s.setup)
            for s in grid_scenarios(seeds=range(10))}
    assert ours == grid and len(ours) == 400


def test_a_plant_draw_depends_on_its_seed_and_index_only():
    doc = copy.deepcopy(TINY)
    doc["axes"].pop("backlash_deg")
    doc["draws"] = {"n": 3, "seed": 5, "backlash_deg": [2.0, 10.0], "delay_ms": [3.0, 12.0]}
    few = Campaign.from_doc(doc, "few")
    doc["draws"]["n"] = 9
    many = Campaign.from_doc(doc, "many")
    draws = [dict(many.run(i).parameters) for i in range(0, many.n_runs, 8)]
    assert [dict(few.run(i).parameters) for i in range(0, few.n_runs, 8)] == draws[:3]
    assert all(2 <= d["backlash_deg"] <= 10 and 3 <= d["delay_ms"] <= 12 for d in draws)
    assert len({d["backlash_deg"] for d in draws}) == 9


@pytest.mark.parametrize("change, match", [
    (lambda d: d.update(colour="red"), "unknown key 'colour'; expected one of"),
    (lambda d: d["axes"].update(omega=[3.0]), r"\[axes\] unknown axis 'omega'"),
    (lambda d: d["axes"].update(controller=["fff"]), "controller 'fff' is neither"),
    (lambda d: d["axes"].update(omega_rad_s=[]), "must be a non-empty list"),
    (lambda d: d["axes"].update(disturbed=[0, 1]), "disturbed must list true / false"),
    (lambda d: d.update(plant={"backlash_deg": 3.0}), "set in both"),
    (lambda d: d.update(plant={"servo_natural_frequency_hz": -1.0}), "must be > 0"),
    (lambda d: d.update(draws={"n": 5, "seed": 1, "delay_ms": [9.0, 3.0]}), "low <= high"),
    (lambda d: d.update(draws={"n": 5, "delay_ms": [3.0, 9.0]}), "needs seed"),
    (lambda d: d.update(scenario={"seed": 3}), "per-run key 'seed'"),
    (lambda d: d.update(scenario={"duration_s": 1.0}), "duration_s 1 must cover"),
    (lambda d: d.update(controllers={"p": {"controller": "imndi-paper", "kd_form": "x"}}),
     r"\[controllers.p\] options .* not accepted"),
    (lambda d: d.update(controllers={"p": {"controller": "imndi-paper", "speed": 1}}),
     r"\[controllers.p\] options"),
    (lambda d: d["axes"].update(sensor=["vision"], noise_mm=[0.1]), "model sensor only"),
    (lambda d: d.update(replicates=0), "replicates must be an integer"),
])
def test_a_bad_campaign_is_one_line_naming_the_key_and_the_fix(change, match):
    doc = copy.deepcopy(TINY)
    change(doc)
    with pytest.raises(ConfigError, match=match) as info:
        Campaign.from_doc(doc, "bad.toml")
    assert "\n" not in str(info.value) and str(info.value).startswith("campaign bad.toml:")


def test_campaign_files_and_names(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('name = "c"\n[axes]\ncontroller = ["ff"]\nomega_rad_s = [3.0]\n'
                    'sensor = ["model"]\n[plant]\nbacklash_ch4_deg = 9.0\n')
    c = load_campaign(path)
    assert c.n_runs == 1 and dict(c.run(0).parameters) == {"backlash_ch4_deg": 9.0}
    params, _ = plant_and_sensor({"backlash_ch4_deg": 9.0})
    assert params.backlash_per_servo_deg()[[2, 3]].tolist() == [6.0, 9.0]
    with pytest.raises(ConfigError, match="neither a built-in"):
        load_campaign("smok")
    with pytest.raises(ConfigError, match="does not exist"):
        load_campaign(tmp_path / "missing.toml")


def test_a_model_sensor_row_is_the_run_of_irtrack_run():
    """A campaign's FF run on the nominal plant is run_case's (the same sensor, seeds and
    identification): RMS equal bit for bit; the row has every column, typed."""
    doc = copy.deepcopy(TINY)
    doc["axes"].pop("backlash_deg")
    c = Campaign.from_doc(doc, "tiny")
    run = c.run(2)  # replicate 0, disturbed, ff (the controller is the innermost level)
    assert (run.controller, run.disturbed, run.replicate) == ("ff", True, 0)
    row = run_task(c, 2)
    fig, _ = run_case(c.scenario(run))
    assert row["rms_mm"] == fig.rms_mm and row["W_b_mm"] == fig.W_b_mm
    assert list(row) == [n for n, _ in COLUMNS]
    assert row["disturbed"] is True and row["controller"] == "ff" and row["backlash_deg"] == 6.0
    assert row == run_task(c, 2)  # pure: again, the same row


@pytest.mark.medium
def test_store_keeps_each_run_once_and_refuses_another_campaign(tmp_path):
    c = Campaign.from_doc(copy.deepcopy(TINY), "tiny")
    rows = [run_task(c, i) for i in (0, 1)]
    out = tmp_path / "r.parquet"
    store = ResultStore(out, c, flush_s=0.0)
    assert store.add(rows[1]) and store.add(rows[0]) and not store.add(rows[0])
    assert store.flush()
    table = pq.read_table(out)
    assert table.column("index").to_pylist() == [0, 1]  # sorted by run index
    again = ResultStore(out, c)
    assert again.done == {0, 1}
    back = again.rows[1]
    assert all(back[k] == v or (isinstance(v, float) and math.isnan(v)) for k, v in
               rows[1].items())
    other = copy.deepcopy(TINY)
    other["name"] = "other"
    with pytest.raises(ConfigError, match="holds campaign 'tiny'.*give another --out"):
        ResultStore(out, Campaign.from_doc(other, "other"))
    (tmp_path / "junk.parquet").write_text("not parquet")
    with pytest.raises(ConfigError, match="not a readable Parquet file"):
        ResultStore(tmp_path / "junk.parquet", c)


def test_the_campaign_vocabulary_names_every_scalar_plant_parameter():
    from dataclasses import fields

    from irtrack.closedloop.sweep.campaign import PLANT_FIELDS
    from synthetic_data.plant import PlantParams

    scalar = {f.name for f in fields(PlantParams)} - {"rate_hz", "backlash_widths_deg"}
    assert set(PLANT_FIELDS) == scalar
