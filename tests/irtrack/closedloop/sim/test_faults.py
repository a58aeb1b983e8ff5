"""Faults of a run: the spec language, seeded schedules, where each is applied (camera frames,
host latency, link, controller input), and the campaign's rows."""

import json

import numpy as np
import pytest

from irtrack.cli import run as run_cli
from irtrack.closedloop.experiments.fault_campaign import (
    CAMPAIGN,
    _row,
    campaign_faults,
    format_table,
    goals_missed,
)
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.closedloop.sim.fault_frames import add_reflections, blank
from irtrack.closedloop.sim.faults import KINDS, FaultSchedule, check_faults, parse_fault
from irtrack.closedloop.sim.loop import LoopConfig, ModelSensor, run_loop
from irtrack.detect.object_frame import detect_object_frame
from irtrack.records.errors import ConfigError
from irtrack.records.frames import ObjectFrame
from synthetic_data.plant import MorphingPlant, PlantParams
from synthetic_data.smartx_rig import bumped_rig, default_rig
from synthetic_data.wing import default_layout


def test_a_spec_names_the_fault_its_parameter_start_and_duration():
    f = parse_fault("camera-dark:cam3@8.5+1.5")
    assert (f.name, f.param, f.start_s, f.duration_s, f.end_s) == ("camera-dark", "cam3", 8.5,
                                                                   1.5, 10.0)
    d = parse_fault("link-loss@6")  # the kind's defaults: 10 % to the end of the run
    assert d.param == 0.1 and d.duration_s == np.inf and d.active(1e6) and not d.active(5.9)
    assert parse_fault("cameras-dark@8").param == 2.0 and parse_fault("link-burst@8").end_s == 8.2
    assert set(KINDS) >= {"camera-dark", "cameras-dark", "occlusion", "led-dead", "ghosts",
                          "camera-bumped", "link-loss", "link-burst", "measurement-nan",
                          "processing-spike", "frame-drop"}


@pytest.mark.parametrize("spec, match", [
    ("camera-dark:cam1", "no @START"), ("smoke@3", "unknown fault 'smoke'"),
    ("link-loss:2@3", "share of the packets lost"), ("occlusion:abc@3", "share of the LEDs"),
    ("ghosts@-1", "START '-1'"), ("ghosts@nan", "START"), ("link-burst@3+0", "DURATION"),
    ("link-burst:5@3", "takes no PARAM"), ("camera-dark@x", "numbers of seconds"),
])
def test_a_bad_spec_is_one_error_naming_the_problem(spec, match):
    with pytest.raises(ConfigError, match=match):
        parse_fault(spec)


def test_faults_naming_cameras_or_leds_the_rig_lacks_are_refused():
    rig, layout = default_rig(), default_layout()
    with pytest.raises(ConfigError, match="no camera 'cam9'"):
        check_faults((parse_fault("camera-bumped:cam9@1"),), rig.names, layout.names)
    with pytest.raises(ConfigError, match="no LED 'te13'"):
        check_faults((parse_fault("led-dead:te13@1"),), rig.names, layout.names)
    with pytest.raises(ConfigError, match="need the cameras"):
        ModelSensor(faults=FaultSchedule(["ghosts@1"]))


def test_the_draws_are_a_pure_function_of_seed_and_frame():
    """Occlusion hides round(0.1 x 27) = 3 LEDs per frame set, a different three per frame;
    the same (seed, frame) gives the same ones whatever was asked before; link-loss drops
    ~10 % of 2000 ticks (measured 9.6 %); a burst drops every packet of its 0.2 s."""
    names = default_layout().names
    a = FaultSchedule(["occlusion@0", "link-loss@0", "link-burst@50"], seed=3)
    b = FaultSchedule(["occlusion@0", "link-loss@0", "link-burst@50"], seed=3)
    hidden = [a.hidden_leds(f, 1.0, names) for f in range(20)]
    assert all(h.sum() == 3 for h in hidden)
    assert len({tuple(np.flatnonzero(h)) for h in hidden}) > 15
    np.testing.assert_array_equal(b.hidden_leds(7, 1.0, names), hidden[7])
    lost = np.mean([a.packet_lost(k, 1.0) for k in range(2000)])
    assert 0.07 < lost < 0.13
    assert all(a.packet_lost(k, 50.0 + k / 60.0) for k in range(12))
    c = FaultSchedule(["occlusion@0"], seed=4)
    assert any((c.hidden_leds(f, 1.0, names) != hidden[f]).any() for f in range(20))


def test_dark_frames_bumped_cameras_and_spikes():
    """cameras-dark keeps 2 of 5 cameras (the same two for the whole fault); a processing
    spike takes 50 ms once; a bumped camera keeps its centre and turns 0.5 deg."""
    rig = default_rig()
    s = FaultSchedule(["cameras-dark@1+1", "processing-spike@2", "camera-bumped:cam2@3"], seed=0)
    dark = s.dark_cameras(10, 1.5, rig.names)
    assert len(dark) == 3 and s.dark_cameras(11, 1.9, rig.names) == dark
    assert not s.dark_cameras(12, 2.0, rig.names)
    assert s.processing_spike_s(1.9) is None and s.processing_spike_s(2.1) == 0.05
    assert s.processing_spike_s(2.2) is None
    moved = bumped_rig(rig, s.bumped(3.5))
    np.testing.assert_allclose(moved["cam2"].center_world_mm, rig["cam2"].center_world_mm,
                               atol=1e-9)
    turn = moved["cam2"].R_camera_from_world @ rig["cam2"].R_camera_from_world.T
    assert np.degrees(np.arccos((np.trace(turn) - 1) / 2)) == pytest.approx(0.5, abs=1e-9)
    assert not s.bumped(2.9)


def test_reflections_are_blobs_the_detector_finds_and_a_dark_frame_has_none():
    """Three spots added to an empty 64 x 64 object frame (one on a tile edge) come back as
    three detections within 0.05 px of where they were drawn (measured 0.002 px)."""
    frame = ObjectFrame("cam0", (64, 64), 8, np.zeros((0, 2), np.int32),
                        np.zeros((0, 8, 8), np.uint8), 8.0)
    uv = np.array([[12.3, 20.7], [40.0, 31.5], [55.2, 8.9]])
    out = add_reflections(frame, uv, np.array([150.0, 120.0, 180.0]), np.full(3, 1.6))
    det = detect_object_frame(out)
    assert len(det) == 3
    d = np.linalg.norm(det.uv_px[:, None] - uv[None], axis=2).min(axis=0)
    assert d.max() < 0.05
    assert len(detect_object_frame(blank(out))) == 0


def _model_loop(faults, duration_s=3.0):
    from controller import FeedForward
    sensor = ModelSensor(seed=1, faults=FaultSchedule(faults, seed=0))
    ctrl = FeedForward(np.diag([0.19, 0.19]))
    return run_loop(MorphingPlant(PlantParams()), sensor, ctrl,
                    lambda t: np.repeat((2.0 * np.sin(3.0 * np.atleast_1d(t)))[:, None], 2, 1),
                    LoopConfig(duration_s=duration_s))


@pytest.mark.slow
def test_link_and_measurement_faults_are_applied_by_the_loop():
    """A 0.2 s burst: the 12 ticks in it carry no sample and the controller is stepped on a
    missing one (FF holds); measurement-nan: the controller's input is NaN for 0.5 s while the
    camera frames are measured as usual."""
    res = _model_loop(["link-burst@1", "measurement-nan@2"])
    burst = (res.t_s >= 1.0) & (res.t_s < 1.2)
    assert burst.sum() == 12 and not res.fresh[burst].any() and res.held[burst].all()
    nan = (res.t_s >= 2.0) & (res.t_s < 2.5)
    assert np.isnan(res.z_measured_mm[nan]).all() and res.held[nan].all()
    frames = (res.frame_t_mid_s >= 2.0) & (res.frame_t_mid_s < 2.5)
    assert np.isfinite(res.frame_z_measured_mm[frames]).all()
    assert np.isfinite(res.z_measured_mm[res.fresh & ~nan]).all()


def test_the_campaign_lists_every_kind_and_judges_its_rows():
    sc = Scenario()
    specs = campaign_faults(sc)
    assert len(specs) == len(CAMPAIGN) >= 10
    assert {parse_fault(s).name for s in specs} == set(KINDS)
    assert "camera-bumped:cam2@8" in specs and "link-loss@8+4" in specs
    transient = {s for s in specs if parse_fault(s).transient(sc.total_s)}
    assert transient == set(specs) - {"led-dead:te05@8", "led-dead:box_tip@8",
                                      "camera-bumped:cam2@8"}
    assert not parse_fault("link-loss@6").transient(sc.total_s)
    assert campaign_faults(sc, ["led-dead"]) == ["led-dead:te05@8", "led-dead:box_tip@8"]
    with pytest.raises(ConfigError, match="unknown"):
        campaign_faults(sc, ["smoke"])
    params = PlantParams()
    nominal = {"crashed": False, "rms_mm": 0.2}
    run = {"crashed": False, "rms_mm": 0.22, "max_abs_command_deg": 12.0,
           "max_command_step_deg": 3.0, "labeled_share": 0.99, "held_samples": 0,
           "camera_events": [{"camera": "cam2", "reported_s": 8.3}]}
    row = _row("camera-bumped:cam2@8", run, nominal, sc, params, 6.67)
    assert row.detected and row.detect_delay_s == pytest.approx(0.3)
    assert row.degradation_pct == pytest.approx(10.0) and not row.transient
    other = _row("link-burst@8", dict(run, camera_events=[]), nominal, sc, params, 6.67)
    assert other.detected is None and other.transient
    missed = _row("camera-bumped:cam2@8", dict(run, camera_events=[]), nominal, sc, params, 6.67)
    assert missed.detected is False
    crashed = _row("ghosts@6", {"crashed": True, "error": "boom"}, nominal, sc, params, 6.67)
    text = format_table({"faults": [row.as_dict(), crashed.as_dict()], "rms_basis": "truth"})
    assert "0.300 s" in text and "CRASHED: boom" in text
    assert "MISSED: ghosts@6 crashed" in text
    slow = _row("camera-bumped:cam2@8", dict(run, camera_events=[{"camera": "cam2",
                                                                  "reported_s": 9.5}]),
                nominal, sc, params, 6.67)
    costly = _row("link-loss@6+4", dict(run, rms_mm=0.25), nominal, sc, params, 6.67)
    assert goals_missed([row.as_dict(), other.as_dict()]) == []
    assert goals_missed([slow.as_dict(), costly.as_dict()]) == [
        "camera-bumped:cam2@8 not detected within 1 s", "link-loss@6+4 costs 25.0 % RMS"]


@pytest.mark.slow
def test_irtrack_run_takes_faults_on_the_model_sensor(tmp_path, capsys):
    out = tmp_path / "f.json"
    assert run_cli.main(["--sensor", "model", "--duration-s", "9", "--fault", "link-burst@7",
                         "--fault", "measurement-nan@8", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["faults"] == ["link-burst@7", "measurement-nan@8"]
    assert "faults: link-burst@7, measurement-nan@8" in capsys.readouterr().out


@pytest.mark.parametrize("argv, match", [
    (["--sensor", "model", "--fault", "camera-dark@3"], "applies to --sensor vision"),
    (["--table", "--fault", "link-burst@3"], "does not apply to --table"),
    (["--faults", "all", "--sensor", "model"], "vision in the loop"),
    (["--faults", "smoke"], "unknown"),
    (["--faults", "all", "--fault", "link-burst@3"], "does not apply to --faults"),
    (["--fault", "link-burst"], "no @START"),
])
def test_irtrack_run_refuses_faults_where_they_cannot_apply(argv, match, capsys):
    assert run_cli.main(argv) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1
