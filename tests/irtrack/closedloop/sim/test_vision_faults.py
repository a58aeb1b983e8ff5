"""Camera faults through the whole vision loop: rendered, tracked, reported."""

from dataclasses import replace

import numpy as np
import pytest
import rerun as rr

from irtrack.closedloop.experiments.cases import identification_for, run_with
from irtrack.closedloop.experiments.factories import CONTROLLERS, make_vision_sensor
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.io.recording import Recorder
from synthetic_data.plant import PlantParams


def _entity_rows(path) -> dict[str, int]:
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream().collect().stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


@pytest.mark.slow
def test_a_bumped_camera_is_reported_while_the_loop_runs_on_through_ghosts_and_a_dead_led(
        tmp_path):
    """3 s of FF (identified on the model sensor, to keep the test short) through the cameras
    of the true rig: ghosts from 1 s, cam2 knocked 0.5 deg at 1.5 s, the wing-box LED box_tip
    dead from 2 s. cam2 is reported within 1 s (measured 0.12 s) by the sensor, then
    re-estimated (measured 1.1 s after the bump), both events in the recording; the controlled
    stations stay measured (F_B from the remaining fit markers; > 90 % of the link samples
    after 2.5 s, measured 100 %) to within 0.05 mm of the truth (measured 0.023 mm); every
    command within the 30 deg limit (measured 17.8 deg)."""
    sc = Scenario(controller="ff", sensor="vision", calibration="true", settle_s=1.0,
                  duration_s=3.0, omega_rad_s=6.0,
                  faults=("ghosts@1", "camera-bumped:cam2@1.5", "led-dead:box_tip@2"))
    params = PlantParams.from_toml()
    ident = identification_for(replace(sc, sensor="model"), params)
    rrd = tmp_path / "faults.rrd"
    recorder = Recorder(rrd)
    sensor = make_vision_sensor(sc, recorder)
    res = run_with(sc, params, CONTROLLERS["ff"](params, ident, 0), sensor)
    recorder.close()
    event, changed = sensor.camera_events  # reported, then re-estimated (continuous calibration)
    assert event["camera"] == "cam2" and 0.0 < event["reported_s"] - 1.5 <= 1.0
    assert changed["camera"] == "cam2" and changed["action"] == "re-estimated"
    late = res.fresh & (res.t_s > 2.5)
    assert np.isfinite(res.z_measured_mm[late]).all(axis=1).mean() > 0.9
    frames = np.isfinite(res.frame_z_measured_mm[:, 2]) & (res.frame_t_mid_s > 2.5)
    err = res.frame_z_measured_mm[frames][:, 2:4] - res.frame_z_true_mm[frames][:, 2:4]
    assert np.sqrt(np.mean(err**2)) < 0.05
    assert np.nanmax(np.abs(res.u_deg[:, 2:4])) <= 30.0
    assert _entity_rows(rrd).get("/events", 0) == 2


@pytest.mark.slow
def test_a_bumped_camera_is_re_estimated_while_the_loop_runs_and_the_others_never_change():
    """3.5 s of FF through the cameras of the true rig, cam2 knocked 0.5 deg at 1 s: the
    camera monitor reports it, the continuous calibration re-estimates it within 2 s of the
    bump (the issue's bound) to within 0.05 deg of the 0.5 deg turn, and the tracker uses it
    again; the measured z of the controlled stations after the update is within 1.2x its RMS
    error before the bump (the issue's bound); the unmoved cameras' poses are never changed."""
    sc = Scenario(controller="ff", sensor="vision", calibration="true", settle_s=1.0,
                  duration_s=3.5, omega_rad_s=6.0, faults=("camera-bumped:cam2@1",))
    params = PlantParams.from_toml()
    ident = identification_for(replace(sc, sensor="model"), params)
    sensor = make_vision_sensor(sc)
    res = run_with(sc, params, CONTROLLERS["ff"](params, ident, 0), sensor)
    reported, changed = sensor.camera_events
    assert reported["camera"] == changed["camera"] == "cam2"
    assert reported["action"] == "sightings dropped" and changed["action"] == "re-estimated"
    assert 0.0 < changed["reported_s"] - 1.0 <= 2.0
    assert abs(changed["rotation_deg"] - 0.5) < 0.05, changed
    assert "cam2" not in sensor.tracker.excluded
    before = sensor.calibration
    after = sensor.recalibration.rig
    for cam in before:
        if cam.name != "cam2":
            np.testing.assert_array_equal(after[cam.name].rvec, cam.rvec)
            np.testing.assert_array_equal(after[cam.name].tvec_mm, cam.tvec_mm)
    err = res.frame_z_measured_mm[:, 2:4] - res.frame_z_true_mm[:, 2:4]
    ok = np.isfinite(err).all(axis=1)
    pre = ok & (res.frame_t_mid_s > 0.2) & (res.frame_t_mid_s < 1.0)
    post = ok & (res.frame_t_mid_s > changed["reported_s"] + 0.05)
    rms_pre, rms_post = (float(np.sqrt(np.mean(err[s] ** 2))) for s in (pre, post))
    assert post.sum() > 50 and rms_post <= 1.2 * rms_pre, (rms_pre, rms_post)
