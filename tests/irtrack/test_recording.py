"""Rerun recordings: read back with rerun's own reader; `rerun rrd verify` passes."""

import subprocess

import numpy as np
import pytest
import rerun as rr

from irtrack.recording import Recorder, rerun_executable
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
    assert rows["/world/cameras/cam0/image"] == 1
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
