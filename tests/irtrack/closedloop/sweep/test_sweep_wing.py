"""A whole-wing campaign (a shape axis): the built-in one is the table's grid, bad ones are
refused in one line, a row is the run of irtrack-run --whole-wing and the report its table."""

import copy

import pytest

from irtrack.closedloop.sweep.build import plant_and_sensor
from irtrack.closedloop.sweep.campaign import Campaign, load_campaign
from irtrack.closedloop.sweep.task import WING_COLUMNS, run_task
from irtrack.closedloop.sweep.wing_rows import summarise
from irtrack.closedloop.wing.case import run_wing_case
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.table import CONTROLLER_ORDER, wing_scenarios
from irtrack.records.errors import ConfigError
from synthetic_data.plant import PlantParams

TINY = {"name": "tiny-wing", "replicates": 1,
        "scenario": {"settle_s": 5.0, "duration_s": 6.0},
        "axes": {"controller": ["ff", "multivariable"], "omega_rad_s": [3.0],
                 "shape": ["twist"], "disturbed": [True]},
        "plant": {"neighbour_coupling": 0.4, "neighbour_coupling_far": 0.15}}


def test_the_builtin_campaign_is_the_whole_wing_table_over_five_seeds():
    c = load_campaign("whole_wing")
    assert c.is_wing and c.n_runs == 5 * 4 * 2 * len(CONTROLLER_ORDER)
    runs = [c.run(i) for i in range(c.n_runs)]
    assert len({r.key for r in runs}) == c.n_runs
    table = {(s.shape, s.disturbed, s.seed, s.setup_seed)
             for s in wing_scenarios(seeds=range(5))}
    assert {(r.shape, r.disturbed, r.seed, r.setup_seed) for r in runs} == table
    assert {r.controller for r in runs} == set(CONTROLLER_ORDER)
    params, _ = plant_and_sensor(dict(runs[0].parameters))
    assert params == PlantParams.from_toml("synthetic_data/plant_strong_skin.toml")
    s = c.scenario(runs[-1])
    assert (s.shape, s.disturbed, s.sensor, s.seed) == ("step", True, "model", 4031)


@pytest.mark.parametrize("change, match", [
    (lambda d: d["axes"].update(shape=["spiral"]), "shape must list distinct shapes"),
    (lambda d: d["axes"].update(controller=["ff", "imndi"]), "neither a whole-wing controller"),
    (lambda d: d.update(controllers={"mv": {"controller": "multivariable", "bogus": 1}}),
     r"\[controllers.mv\] options .* not accepted by multivariable"),
    (lambda d: d.update(controllers={"mv": {"controller": "multivariable",
                                             "backlash": {"backlash_lead_steps": 2}}}),
     "do not apply to backlash_source 'play'"),
    (lambda d: d.update(controllers={"mv": {"controller": "multivariable", "backlash": {
        "backlash_source": "plan", "backlash_scale": 0.6, "backlash_overdrive": 1.5}}}),
     "apply to backlash_source 'play' only"),
    (lambda d: d.update(controllers={"mv": {"controller": "imndi"}}),
     r"\[controllers.mv\] needs controller = one of ff, "),
    (lambda d: d.update(controllers={"pid": {"controller": "multivariable"}}), "shadows"),
    (lambda d: d["axes"].update(fault="all"), "cannot have it"),
    (lambda d: d["plant"].update(noise_mm=0.1), "noise_mm"),
    (lambda d: d["scenario"].update(gust_mm=9.0), r"\[scenario\] at omega 3: .*gust_mm"),
    (lambda d: d["scenario"].update(shape="wave"), "per-run key 'shape'"),
])
def test_a_bad_whole_wing_campaign_is_one_line_naming_the_key(change, match):
    doc = copy.deepcopy(TINY)
    change(doc)
    with pytest.raises(ConfigError, match=match) as err:
        Campaign.from_doc(doc, "t.toml")
    assert "\n" not in str(err.value)


@pytest.mark.slow
def test_a_whole_wing_row_is_the_run_of_irtrack_run_and_the_report_pairs_it_with_ff():
    c = Campaign.from_doc(TINY, "tiny")
    rows = [run_task(c, i) for i in range(c.n_runs)]
    assert [n for n, _ in WING_COLUMNS] == list(rows[0])
    run = c.run(1)
    params, _ = plant_and_sensor(dict(run.parameters))
    scenario = c.scenario(run)
    fig, _ = run_wing_case(scenario, params, wing_identification(scenario, params),
                           "multivariable")
    assert rows[1]["rms_mm"] == fig.rms_mm and rows[1]["rms_z12_mm"] == fig.rms_per_station_mm[11]
    cell = next(x for x in summarise(rows)["cells"] if x["controller"] == "multivariable")
    want = 100 * (rows[0]["rms_mm"] - rows[1]["rms_mm"]) / rows[0]["rms_mm"]
    assert cell["rms_improvement_pct"] == pytest.approx(want, rel=1e-12)


@pytest.mark.slow
def test_a_whole_wing_variant_runs_its_factory_with_its_options():
    """[controllers.mv-plan] = the multivariable law with the planned-direction backlash
    inverse at 0.6 and penalty 0.03: its row is run_wing_case with those options (and differs
    from the default law's), labelled with the variant and its options."""
    doc = copy.deepcopy(TINY)
    doc["controllers"] = {"mv-plan": {"controller": "multivariable", "du_penalty": 0.03,
                                      "backlash": {"backlash_source": "plan",
                                                   "backlash_scale": 0.6}}}
    doc["axes"]["controller"] = ["multivariable", "mv-plan"]
    c = Campaign.from_doc(doc, "tiny")
    rows = [run_task(c, i) for i in range(c.n_runs)]
    assert [r["controller"] for r in rows] == ["multivariable", "mv-plan"]
    assert '"du_penalty": 0.03' in rows[1]["controller_options"]
    run = c.run(1)
    params, _ = plant_and_sensor(dict(run.parameters))
    scenario = c.scenario(run)
    fig, _ = run_wing_case(scenario, params, wing_identification(scenario, params),
                           "multivariable", options=dict(run.options))
    assert rows[1]["rms_mm"] == fig.rms_mm
    assert rows[1]["rms_mm"] != rows[0]["rms_mm"]
