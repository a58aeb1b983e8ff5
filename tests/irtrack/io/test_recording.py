"""Rerun recordings: read back with rerun's own reader; `rerun rrd verify` passes."""

import subprocess

import numpy as np
import pytest
import rerun as rr

from irtrack.io.recording import Recorder, rerun_executable
from synthetic_data.smartx_rig import default_rig


def entity_rows(path) -> dict[str, int]:
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream().collect().stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


def test_recording_holds_every_entity_with_its_counts(tmp_path):
    rig = default_rig()
    rec = Recorder(tmp_path / "sub" / "run.rrd")
    rec.log_rig(rig)
    rng = np.random.default_rng(0)
    for frame in range(7):
        rec.set_frame(frame, frame / 250.0)
        for cam in rig.names:
            rec.log_detections(cam, rng.uniform(0, 2048, (27, 2)), np.zeros(27, np.uint8))
            rec.log_reprojected(cam, rng.uniform(0, 2048, (27, 2)))
        rec.log_markers(rng.normal(size=(27, 3)), [f"m{i}" for i in range(27)], np.zeros((2, 3)))
        rec.log_wing(rng.normal(size=(12, 3)), np.eye(3), np.zeros(3))
    rec.log_image("cam0", np.zeros((64, 64), np.uint8))
    t = np.arange(300) / 60.0
    rec.log_series("z", t, rng.normal(size=(300, 2)), ["z3", "z4"])
    rec.close(["z"])
    rows = entity_rows(tmp_path / "sub" / "run.rrd")
    for cam in rig.names:
        assert rows[f"/world/cameras/{cam}"] == 2  # Transform3D + Pinhole, static
        assert rows[f"/world/cameras/{cam}/detections"] == 7
    assert rows["/world/markers/labeled"] == 7
    assert rows["/world/wing/trailing_edge"] == 7
    assert rows["/world/cameras/cam0/image"] == 2  # the static display scale + one image
    assert rows["/series/z/z3"] >= 300  # + the static SeriesLines style row


def test_rrd_verify_accepts_the_file(tmp_path):
    exe = rerun_executable()
    if exe is None:
        pytest.skip("no rerun command on PATH")
    rec = Recorder(tmp_path / "run.rrd")
    rec.log_rig(default_rig(2))
    rec.set_frame(0, 0.0)
    rec.log_markers(np.zeros((1, 3)), ["a"], np.zeros((0, 3)))
    rec.close()
    result = subprocess.run([exe, "rrd", "verify", str(tmp_path / "run.rrd")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-500:]


# -- the closed loop's recording: the blueprint read back, names and colours ------------------
def loop_result(duration_s: float = 4.0):
    """A LoopResult of `duration_s` with plausible series (60 Hz ticks, 250 FPS frames, every
    4th frame measured, 1.5 kHz plant), for record_series."""
    from irtrack.closedloop.sim.loop import LoopResult

    t = np.arange(int(duration_s * 60)) / 60.0
    f_t = np.arange(int(duration_s * 250)) / 250.0 + 1 / 1500
    fine_t = np.arange(int(duration_s * 1500)) / 1500.0
    ref = lambda x: np.repeat(4 * np.sin(3 * x)[:, None], 2, axis=1)  # noqa: E731
    z12 = lambda x: np.repeat(4 * np.sin(3 * x - 0.1)[:, None], 12, axis=1)  # noqa: E731
    measured = np.arange(len(f_t)) % 4 == 0
    f_meas = np.where(measured[:, None], z12(f_t) + 0.01, np.nan)
    return LoopResult(
        t_s=t, fresh=np.ones(len(t), bool), held=np.zeros(len(t), bool),
        sample_frame=np.arange(len(t), dtype=float), sample_t_mid_s=t - 0.01,
        age_s=np.full(len(t), 0.01), z_ref_mm=ref(t), z_measured_mm=ref(t), z_true_mm=z12(t),
        u_deg=np.clip(25 * z12(t), -30, 30), rls_error_mm=np.full((len(t), 2), 0.01),
        frame_t_mid_s=f_t, frame_z_measured_mm=f_meas, frame_z_true_mm=z12(f_t),
        frame_z_ref_mm=ref(f_t), frame_processing_s=np.where(measured, 0.006, np.nan),
        fine_t_s=fine_t, fine_z_mm=z12(fine_t))


def read_blueprint(path) -> dict[str, dict]:
    """The blueprint store of a recording: entity path -> {component: last value}."""
    reader = rr.chunk.RrdReader(str(path))
    out: dict[str, dict] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]).collect().stream():
        rb = chunk.to_record_batch()
        comp = out.setdefault(str(chunk.entity_path), {})
        for name in rb.schema.names:
            if ":" in name:
                comp[name] = rb.column(name).to_pylist()[-1]
    return out


def series_styles(path) -> dict[str, dict]:
    """series entity -> {'name': legend name, 'color': colour} of the recording store."""
    out: dict[str, dict] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream().collect().stream():
        p = str(chunk.entity_path)
        if not p.startswith("/series/"):
            continue
        rb = chunk.to_record_batch()
        for name, key in (("SeriesLines:names", "name"), ("SeriesLines:colors", "color")):
            if name in rb.schema.names:
                out.setdefault(p, {})[key] = rb.column(name).to_pylist()[0][0]
    return out


def test_loop_recording_blueprint_reads_back_with_named_views_and_distinct_colours(tmp_path):
    """record_series + close as irtrack-run does: the views (3-D framed by an eye above the
    wing, five cameras framed on the LEDs, the description, a plot per group with its unit,
    the phases: warm-up, disturbance, dark camera, a fault), every series of a plot with its
    own legend name and colour, the z roles
    named 'z3 reference' / 'z3 measured' / 'z3 true' in the same colour in both z plots."""
    from irtrack.closedloop.experiments.cases import CaseFigures
    from irtrack.closedloop.experiments.runner import SERIES_GROUPS, record_series
    from irtrack.closedloop.experiments.scenario import Scenario
    from synthetic_data.wing import default_layout, marker_positions_world

    rig = default_rig()
    layout = default_layout()
    rec = Recorder(tmp_path / "loop.rrd")
    rec.log_rig(rig)
    rec.set_frame(0, 0.0)
    wing = marker_positions_world(layout, np.zeros(12))
    rec.log_markers(wing, list(layout.names), np.zeros((0, 3)),
                    named=tuple(layout.body_frame_indices))
    scenario = Scenario(controller="imndi", disturbed=True, disturbance_on_s=1.0,
                        disturbance_off_s=2.0, dark_camera="cam2", dark_at_s=3.0, seed=3,
                        faults=("link-burst@2.5",))
    fig = CaseFigures("imndi", 3.0, True, 0.1, 11.2, 0.2, (0.1, 0.1), (11.2, 11.2), (0.2, 0.2),
                      0.01, 0.012, 0.006, 0, 3, 1.1, (1.1, 1.1), 0.0, 1.4, 0.5)
    record_series(rec, loop_result(), scenario, fig, None, servo_limit_deg=30.0)
    rec.close(SERIES_GROUPS)
    path = tmp_path / "loop.rrd"

    bp = read_blueprint(path)
    views = {c["ViewBlueprint:display_name"][0]: (c["ViewBlueprint:class_identifier"][0],
                                                  c["ViewBlueprint:space_origin"][0], p)
             for p, c in bp.items() if "ViewBlueprint:class_identifier" in c}
    assert views["rig and wing [mm]"][:2] == ("3D", "/world")
    for cam in rig.names:
        assert views[f"{cam} [px]"][:2] == ("2D", f"/world/cameras/{cam}")
    assert views["this run"][0] == "TextDocument"
    plots = {name: origin for name, (kind, origin, _) in views.items() if kind == "TimeSeries"}
    assert sorted(plots.values()) == sorted(f"/series/{g}" for g in SERIES_GROUPS)
    assert all(name.endswith(("[mm]", "[deg]", "[ms]")) for name in plots)
    assert any(kind == "StateTimeline" for kind, _, _ in views.values())
    eye = next(c for p, c in bp.items() if p.startswith(views["rig and wing [mm]"][2])
               and "EyeControls3D:position" in c)
    position = np.array(eye["EyeControls3D:position"][0])
    assert position[2] > wing[:, 2].max() + 500  # above the wing, looking at it
    bounds = [c for p, c in bp.items() if "VisualBounds2D:range" in c]
    assert len(bounds) == len(rig.names)

    lanes = {p for p in entity_rows(path) if p.startswith("/phases/")}
    assert lanes == {"/phases/controller", "/phases/disturbance", "/phases/cameras",
                     "/phases/fault_1"}
    styles = series_styles(path)
    for group in SERIES_GROUPS:
        members = {p: s for p, s in styles.items() if p.split("/")[2] == group}
        assert len(members) >= 2
        assert len({s["name"] for s in members.values()}) == len(members), members
        assert len({s["color"] for s in members.values()}) == len(members), members
    for role in ("reference", "measured", "true"):
        assert styles[f"/series/z3/{role}"]["name"] == f"z3 {role}"
        assert styles[f"/series/z3/{role}"]["color"] == styles[f"/series/z4/{role}"]["color"]


def test_a_web_viewer_without_the_rerun_command_is_refused_and_leaves_no_file(tmp_path,
                                                                          monkeypatch):
    """--serve-web where `rerun` is not installed: a ConfigError naming the fix (one line in
    the commands), and the recording's temporary removed."""
    import irtrack.io.recording as recording
    from irtrack.records.errors import ConfigError

    monkeypatch.setattr(recording, "rerun_executable", lambda: None)
    with pytest.raises(ConfigError, match="pip install rerun-sdk"):
        Recorder(tmp_path / "run.rrd", serve_web=True)
    assert list(tmp_path.iterdir()) == []
