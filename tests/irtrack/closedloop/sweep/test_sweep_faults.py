"""Campaigns with a fault axis: the built-in `faults` campaign is irtrack-run's fault campaign
over seeds, its rows (through Dask and the Parquet store) are irtrack-run --faults' rows, the
degradation is assembled against the nominal run of the same seed, and the report's table."""

import copy
import hashlib
import json
import math

import pyarrow.parquet as pq
import pytest

from irtrack.closedloop.experiments.fault_campaign import (
    CAMPAIGN,
    RUN_FIELDS,
    campaign_faults,
    run_campaign,
)
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.closedloop.results.over_seeds import mean_ci95
from irtrack.closedloop.sweep import fault_report
from irtrack.closedloop.sweep.campaign import Campaign, load_campaign, load_doc
from irtrack.closedloop.sweep.execute import run_sweep, submission_order
from irtrack.closedloop.sweep.fault_rows import with_degradation
from irtrack.closedloop.sweep.report import verify_rows, write_report
from irtrack.closedloop.sweep.store import ResultStore
from irtrack.closedloop.sweep.task import FAULT_COLUMNS, run_task
from irtrack.records.errors import ConfigError

# 2 faults x 1 seed, 5 s runs on the true rig (no calibration from wand frames): the faults
# start at settle_s + 2 = 4 s, as irtrack-run --faults places them
TINY = {"name": "tiny-faults", "replicates": 1,
        "scenario": {"settle_s": 2.0, "duration_s": 5.0, "calibration": "true"},
        "axes": {"controller": ["imndi"], "omega_rad_s": [6.0], "disturbed": [False],
                 "sensor": ["vision"], "fault": ["camera-bumped", "link-burst"]}}


def test_the_faults_campaign_is_irtrack_runs_fault_campaign_over_three_seeds():
    """Nominal + every fault of irtrack-run --faults all, on its default run (imndi, omega 3,
    the disturbance over the middle third), 3 seeds: 39 runs; a seed's runs share its seeds."""
    c = load_campaign("faults")
    default = Scenario()
    assert c.faults == ["none", *campaign_faults(default)] and len(c.faults) == len(CAMPAIGN) + 1
    assert c.n_runs == 3 * 13
    runs = [c.run(i) for i in range(c.n_runs)]
    assert len({r.key for r in runs}) == c.n_runs
    assert {(r.replicate, r.seed, r.setup_seed) for r in runs} == {(0, 1, 0), (1, 1001, 1),
                                                                   (2, 2001, 2)}
    assert [r.fault for r in runs[:2]] == [None, "camera-dark:cam1@8"]
    s = c.scenario(runs[1])
    third = default.total_s / 3  # irtrack-run's --disturbance middle
    assert (s.controller, s.omega_rad_s, s.sensor, s.disturbed, s.faults) == (
        "imndi", 3.0, "vision", True, ())
    assert (s.total_s, s.disturbance_on_s, s.disturbance_off_s) == (default.total_s, third,
                                                                     2 * third)


def test_runs_are_submitted_interleaved_over_their_set_ups():
    """The first tasks the workers take make different set-ups (a rig calibration each, shared
    through its file), not the same one at once; every run once."""
    c = load_campaign("faults")
    order = submission_order(c, list(range(c.n_runs)))
    assert sorted(order) == list(range(c.n_runs))
    assert [c.run(i).setup_seed for i in order[:6]] == [0, 1, 2, 0, 1, 2]
    assert submission_order(c, [5, 20, 21, 30]) == [5, 20, 30, 21]


def test_campaigns_without_a_fault_axis_keep_their_fingerprint():
    """Results files of the other campaigns still resume: their fingerprint is the one of
    [ROW_FORMAT, doc] as before the fault axis."""
    for name in ("smoke", "robustness"):
        doc, _ = load_doc(name)
        old = hashlib.sha256(json.dumps([2, doc], sort_keys=True, separators=(",", ":"))
                             .encode()).hexdigest()
        assert load_campaign(name).fingerprint == old
    tiny = Campaign.from_doc(TINY, "tiny")
    other = copy.deepcopy(TINY)
    other["axes"]["fault"] = ["camera-bumped:cam2@4", "link-burst@4"]  # the same specs, spelt out
    assert Campaign.from_doc(other, "other").faults == tiny.faults
    assert Campaign.from_doc(other, "other").fingerprint != tiny.fingerprint


@pytest.mark.parametrize("change, match", [
    (lambda a: a.update(sensor=["model"]), r"set sensor = \[\"vision\"\]"),
    (lambda a: a.pop("sensor"), r"set sensor = \[\"vision\"\]"),
    (lambda a: a.update(fault=["smoke"]), "unknown"),
    (lambda a: a.update(fault=["led-dead:te99@4"]), "no LED 'te99'"),
    (lambda a: a.update(fault=["camera-dark:cam9@4"]), "no camera 'cam9'"),
    (lambda a: a.update(fault=["link-burst@x"]), "fault 'link-burst@x'"),
    (lambda a: a.update(fault=["none"]), "nominal run is the first run"),
    (lambda a: a.update(fault=["all", "link-burst"]), "link-burst@4 twice"),
    (lambda a: a.update(fault=[]), "non-empty list"),
    (lambda a: a.update(fault=3), "non-empty list"),
])
def test_a_bad_fault_axis_is_one_line_naming_it(change, match):
    doc = copy.deepcopy(TINY)
    change(doc["axes"])
    with pytest.raises(ConfigError, match=match) as info:
        Campaign.from_doc(doc, "bad.toml")
    assert "\n" not in str(info.value) and str(info.value).startswith("campaign bad.toml:")


def _synthetic_rows(campaign: Campaign, figures) -> list[dict]:
    """Complete task rows of every run, the figures from figures(run) over defaults."""
    rows = []
    for i in range(campaign.n_runs):
        run = campaign.run(i)
        row = {n: {"str": "", "int": 0, "float": 0.0, "bool": False}[k.rstrip("?")]
               for n, k in FAULT_COLUMNS}
        row.update(index=i, key=run.key, cell=run.cell, controller=run.controller,
                   seed=run.seed, replicate=run.replicate, fault=run.fault or "none",
                   name=run.fault or "nominal", command_limit_deg=30.0,
                   command_step_limit_deg=5.0, labeled_share=1.0, detected=None,
                   detect_delay_s=None, error=None)
        row.update(figures(run))
        rows.append(row)
    return rows


def test_degradation_is_against_the_nominal_run_of_the_same_seed():
    c = Campaign.from_doc(dict(TINY, replicates=2), "tiny")
    rms = {(0, None): 0.2, (0, "camera-bumped:cam2@4"): 0.3, (0, "link-burst@4"): 0.21,
           (1, None): 0.4, (1, "camera-bumped:cam2@4"): 0.5, (1, "link-burst@4"): 0.44}
    rows = _synthetic_rows(c, lambda r: {"rms_mm": rms[r.replicate, r.fault]})
    out = with_degradation(rows)
    assert [r["nominal_rms_mm"] for r in out] == [0.2] * 3 + [0.4] * 3
    assert [round(r["degradation_pct"], 9) for r in out] == [0.0, 50.0, 5.0, 0.0, 25.0, 10.0]
    alone = with_degradation(rows[1:3])  # the nominal run not (yet) there
    assert all(math.isnan(r["degradation_pct"]) for r in alone)


@pytest.mark.medium
def test_the_report_table_over_seeds_on_a_synthetic_results_file(tmp_path):
    """3 seeds: the bumped camera found after 0.1 s, crashed, missed; the link burst costing
    10, 30 and 50 % (mean 30 %, the t interval of mean_ci95), over its 20 % goal twice, once
    with a command beyond the servo limit."""
    c = Campaign.from_doc(dict(TINY, replicates=3), "tiny")
    burst = {0: 0.11, 1: 0.13, 2: 0.15}
    bumped = {0: (True, 0.1), 2: (False, None)}

    def figures(run):
        if run.fault is None:
            return {"rms_mm": 0.1}
        if run.fault.startswith("link-burst"):
            return {"rms_mm": burst[run.replicate], "transient": True,
                    "max_abs_command_deg": 31.0 if run.replicate == 2 else 20.0}
        if run.replicate == 1:
            return {"rms_mm": math.nan, "crashed": True, "error": "boom", "detected": False}
        found, delay = bumped[run.replicate]
        return {"rms_mm": 0.1, "detected": found, "detect_delay_s": delay}

    rows = _synthetic_rows(c, figures)
    out = tmp_path / "f.parquet"
    store = ResultStore(out, c, flush_s=0.0)
    for row in rows:
        store.add(row)
    store.flush()
    back = pq.read_table(out).to_pylist()
    assert [r["degradation_pct"] for r in back if r["fault"] == "link-burst@4"] == pytest.approx(
        [10.0, 30.0, 50.0])
    assert back[1]["detected"] is True and back[2]["detected"] is None

    summary = fault_report.summarise(back)
    by = {e["fault"]: e for e in summary["by_fault"]}
    assert list(by) == ["none", "camera-bumped:cam2@4", "link-burst@4"]
    lb = by["link-burst@4"]
    mean, _, ci = mean_ci95([10.0, 30.0, 50.0])
    assert lb["degradation_pct"]["mean"] == pytest.approx(30.0)
    assert lb["degradation_pct"]["ci95"] == pytest.approx(ci) and ci[0] < 0 < 60 < ci[1]
    assert lb["within_limits_share"] == pytest.approx(2 / 3) and lb["crashed_share"] == 0.0
    assert lb["detected_share"] is None
    cb = by["camera-bumped:cam2@4"]
    assert cb["crashed_share"] == pytest.approx(1 / 3) and cb["degradation_pct"]["n"] == 2
    assert cb["detected_share"] == pytest.approx(1 / 3)  # seed 0 only (1 crashed, 2 missed)
    assert cb["detect_delay_s"]["mean"] == pytest.approx(0.1)
    assert summary["goals_missed"] == [
        "camera-bumped:cam2@4: crashed in 1 of 3 runs",
        "camera-bumped:cam2@4: not detected within 1 s in 1 of 3 runs",
        "link-burst@4: a transient fault costing more than 20 % RMS in 2 of 3 runs",
        "link-burst@4: commanded beyond the servo limit in 1 of 3 runs"]

    paths, text, verified = write_report(out, verify=0)
    assert sorted(p.name for p in paths) == ["f.degradation_by_fault.png", "f.report.json",
                                             "f.report.md"]
    assert (tmp_path / "f.degradation_by_fault.png").read_bytes()[:4] == b"\x89PNG"
    assert verified is None and "| link-burst@4 | yes | 3 |" in text
    assert "30.0 [" in text and "MISSED" in text
    doc = json.loads((tmp_path / "f.report.json").read_text())
    assert doc["by_fault"][2]["degradation_pct"]["mean"] == pytest.approx(30.0)


def _close(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-9
    return a == b


@pytest.mark.slow
def test_a_sweep_fault_row_is_irtrack_runs_fault_campaign_row(tmp_path):
    """The tiny campaign on a one-worker LocalCluster (task, Dask, the Parquet store) against
    run_campaign (what irtrack-run --faults runs) in this process on the same seeds: every
    figure of every row equal to 1e-9 (measured: bit for bit), degradation included; a row run
    again is the same; a second sweep redoes nothing; the report re-runs a row identically."""
    path = tmp_path / "tiny.toml"
    path.write_text('name = "tiny-faults"\n[scenario]\nsettle_s = 2.0\nduration_s = 5.0\n'
                    'calibration = "true"\n[axes]\ncontroller = ["imndi"]\nomega_rad_s = [6.0]\n'
                    'disturbed = [false]\nsensor = ["vision"]\n'
                    'fault = ["camera-bumped", "link-burst"]\n')
    c = load_campaign(path)
    assert c.n_runs == 3
    out = tmp_path / "f.parquet"
    summary = run_sweep(c, out, workers=1, dashboard="127.0.0.1:0", progress=False,
                        log=lambda s: None)
    assert summary.n_new == 3 and not summary.failures
    rows = pq.read_table(out).to_pylist()

    base = c.scenario(c.run(0))
    doc = run_campaign(base, names=["camera-bumped", "link-burst"], processes=1,
                       progress=False)
    expected = [dict(doc["nominal"], nominal_rms_mm=doc["nominal"]["rms_mm"],
                     degradation_pct=0.0)] + doc["faults"]
    assert [r["name"] for r in rows] == ["nominal", "camera-bumped:cam2@4", "link-burst@4"]
    for row, ref in zip(rows, expected, strict=True):
        for name in (*RUN_FIELDS, "nominal_rms_mm", "degradation_pct"):
            assert _close(row[name], ref[name]), (row["name"], name, row[name], ref[name])
    assert rows[1]["detected"] is True and 0 < rows[1]["detect_delay_s"] <= 1.0
    assert rows[0]["seed"] == base.seed == 0 and not rows[1]["crashed"]

    again = run_task(c, 2)
    assert all(_close(again[k], v) for k, v in rows[2].items() if k in again)
    second = run_sweep(c, out, progress=False, log=lambda s: None)
    assert second.n_new == 0 and second.workers == 0
    assert verify_rows(c, rows, 1)["ok"]
