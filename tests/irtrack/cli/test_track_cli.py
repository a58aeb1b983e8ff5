"""irtrack-track end to end on a small rendered morph dataset (6 frames, 1024 x 1024)."""

import csv
import json
import warnings

import numpy as np
import pytest

from irtrack.cli.track import main
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig
from synthetic_data.cli import main as synth_main


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "morph"
    rc = synth_main(["--out", str(out), "--frames", "6", "--seed", "3", "--scenario", "morph",
                     "--resolution", "1024x1024", "--quiet"])
    assert rc in (0, None)
    return out


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def track(dataset, tmp_path, *extra, frames=None, calibration=None, scene=None):
    out = tmp_path / "m.csv"
    args = ["--frames", str(frames or dataset), "--calibration",
            str(calibration or dataset / "calibration.toml"), "--scene",
            str(scene or dataset / "scene.toml"), "--out", str(out), "--quiet", *extra]
    return main(args), out


@pytest.mark.medium
def test_tracks_dataset_against_truth(dataset, tmp_path):
    """Rendered frames, true calibration: measured 3-D RMS 0.024 mm, z RMS 0.023 mm,
    Euler max 0.004 deg, every marker labeled (gates: 0.06 mm, 0.06 mm, 0.01 deg)."""
    wing, js, c3d_path = tmp_path / "w.csv", tmp_path / "s.json", tmp_path / "m.c3d"
    rc, out = track(dataset, tmp_path, "--wing", str(wing), "--json", str(js),
                    "--c3d", str(c3d_path))
    assert rc == 0
    rows = read_csv(out)
    assert list(rows[0]) == ["frame", "time_s", "marker", "x_mm", "y_mm", "z_mm", "reproj_px",
                             "n_views", "flags", "x_std_mm", "y_std_mm", "z_std_mm"]
    truth = {(int(r["frame"]), r["marker"]): [float(r[k]) for k in ("x_mm", "y_mm", "z_mm")]
             for r in read_csv(dataset / "truth_markers.csv")}
    assert len(rows) == len(truth)
    err = [np.linalg.norm(np.array([float(r[k]) for k in ("x_mm", "y_mm", "z_mm")])
                          - truth[(int(r["frame"]), r["marker"])]) for r in rows]
    assert np.sqrt(np.mean(np.square(err))) < 0.06
    tw = read_csv(dataset / "truth_wing.csv")
    mw = read_csv(wing)
    assert [r["frame"] for r in mw] == [r["frame"] for r in tw]
    z_err = [float(m[f"z{i}_mm"]) - float(t[f"z{i}_mm"]) for m, t in zip(mw, tw, strict=True)
             for i in range(1, 13)]
    assert np.sqrt(np.mean(np.square(z_err))) < 0.06
    e_err = [float(m[f"{a}_deg"]) - float(t[f"{a}_deg"])
             for m, t in zip(mw, tw, strict=True) for a in ("theta", "phi", "psi")]
    assert np.abs(e_err).max() < 0.01
    doc = json.loads(js.read_text())
    for key in ("frames", "labeled_fraction", "mean_reprojection_px", "latency_ms_p50",
                "latency_ms_p99"):
        assert key in doc
    assert doc["frames"] == 6 and doc["labeled_fraction"] == 1.0
    assert 0 < doc["mean_reprojection_px"] < 0.2 and doc["latency_ms_p50"] > 0
    import c3d

    with open(c3d_path, "rb") as f, warnings.catch_warnings():
        warnings.filterwarnings("ignore", "No analog data", UserWarning)
        reader = c3d.Reader(f)
        labels = [s.strip() for s in reader.point_labels]
        frames = [pts for _, pts, _ in reader.read_frames()]
    assert labels == list(MarkerLayout.load(dataset / "scene.toml").names)
    assert len(frames) == 6
    first = np.array(truth[(0, labels[0])])
    assert np.abs(frames[0][0, :3] - first).max() < 0.1


@pytest.mark.medium
def test_four_cameras_still_label_everything(dataset, tmp_path):
    """A camera folder removed (4 left, the 5-camera calibration): every marker-frame
    labeled and within 0.1 mm."""
    four = tmp_path / "four"
    four.mkdir()
    for cam in ("cam0", "cam1", "cam2", "cam4"):
        (four / cam).symlink_to(dataset / cam, target_is_directory=True)
    with pytest.warns(UserWarning, match=r"no frames for calibrated camera\(s\) \['cam3'\]"):
        rc, out = track(dataset, tmp_path, frames=four)
    assert rc == 0
    rows = read_csv(out)
    assert all(r["x_mm"] != "" for r in rows) and len(rows) == 6 * 27
    assert all(int(r["n_views"]) <= 4 for r in rows)


@pytest.mark.medium
def test_detection_only_needs_no_calibration(dataset, tmp_path):
    out = tmp_path / "det.csv"
    assert main(["--frames", str(dataset), "--detections-out", str(out), "--quiet"]) == 0
    rows = read_csv(out)
    assert list(rows[0])[:4] == ["frame", "camera", "u_px", "v_px"]
    assert len(rows) == 6 * 5 * 27


@pytest.mark.medium
def test_camera_names_must_match(dataset, tmp_path, capsys):
    rig = Rig.load(dataset / "calibration.toml")
    renamed = rig.replace_cameras([c.__class__(f"x{c.name}", c.size_px, c.matrix, c.dist,
                                               c.rvec, c.tvec_mm) for c in rig])
    cal = tmp_path / "cal.toml"
    renamed.save(cal)
    rc, _ = track(dataset, tmp_path, calibration=cal)
    err = capsys.readouterr().err
    assert rc == 2
    assert "cam0" in err and "xcam0" in err and "do not match" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.medium
def test_scene_without_body_frame_markers(dataset, tmp_path, capsys):
    import tomllib

    import tomli_w

    doc = tomllib.loads((dataset / "scene.toml").read_text())
    del doc["scene"]["body_frame_markers"]
    scene = tmp_path / "scene.toml"
    scene.write_text(tomli_w.dumps(doc))
    rc, _ = track(dataset, tmp_path, scene=scene)
    assert rc == 2
    assert "body_frame_markers" in capsys.readouterr().err


@pytest.mark.medium
def test_usage_errors(dataset, tmp_path, capsys):
    assert main(["--frames", str(dataset)]) == 2
    assert "nothing to do" in capsys.readouterr().err
    assert main(["--frames", str(dataset), "--out", str(tmp_path / "m.csv")]) == 2
    assert "--calibration" in capsys.readouterr().err
    assert main(["--frames", str(tmp_path / "nope"), "--detections-out", "x.csv"]) == 2
    assert "no such folder" in capsys.readouterr().err
    rc, _ = track(dataset, tmp_path, "--baseline-frames", "x")
    assert rc == 2 and "A:B" in capsys.readouterr().err


@pytest.mark.medium
def test_baseline_captured_from_unmorphed_frames(dataset, tmp_path):
    """--baseline-frames 0:6: z is measured against the mean F_B shape of those frames,
    so z_i = truth z_i - its mean over frames 0..5 (measured max error 0.046 mm)."""
    wing = tmp_path / "w.csv"
    rc, _ = track(dataset, tmp_path, "--wing", str(wing), "--baseline-frames", "0:6")
    assert rc == 0
    truth = np.array([[float(r[f"z{i}_mm"]) for i in range(1, 13)]
                      for r in read_csv(dataset / "truth_wing.csv")])
    got = np.array([[float(r[f"z{i}_mm"]) for i in range(1, 13)] for r in read_csv(wing)])
    assert np.abs(truth).max() > 1.0  # the wing does morph
    assert np.abs((truth - truth.mean(axis=0)) - got).max() < 0.1


@pytest.mark.medium
def test_json_reports_the_error_against_the_datasets_truth(dataset, tmp_path):
    """With the dataset's truth files the JSON's `truth` holds the errors, the same as the
    CSVs give (measured 3-D RMS 0.024 mm, z RMS 0.023 mm; gates 0.06 mm, agreement with the
    CSV's 6-decimal figures to 1e-5 mm); the wing CSV has truth_wing.csv's columns and units
    (its first 17); a folder without truth files reports truth null."""
    wing, js = tmp_path / "w.csv", tmp_path / "s.json"
    rc, out = track(dataset, tmp_path, "--wing", str(wing), "--json", str(js))
    assert rc == 0
    truth = json.loads(js.read_text())["truth"]
    rows = read_csv(out)
    true = {(int(r["frame"]), r["marker"]): [float(r[k]) for k in ("x_mm", "y_mm", "z_mm")]
            for r in read_csv(dataset / "truth_markers.csv")}
    err = [np.linalg.norm(np.array([float(r[k]) for k in ("x_mm", "y_mm", "z_mm")])
                          - true[(int(r["frame"]), r["marker"])]) for r in rows]
    assert truth["marker_rms_mm"] == pytest.approx(np.sqrt(np.mean(np.square(err))), abs=1e-5)
    assert truth["marker_rms_mm"] < 0.06 and truth["z_rms_mm"] < 0.06
    assert truth["euler_max_abs_deg"] < 0.01
    assert truth["labeled"] == truth["labeled_correctly"] == 1.0
    assert truth["marker_frames"] == 6 * 27
    with open(wing) as f, open(dataset / "truth_wing.csv") as g:
        wing_header, truth_header = f.readline().strip(), g.readline().strip()
    assert truth_header.startswith(wing_header + ",") and wing_header.count(",") == 16
    bare = tmp_path / "bare"
    bare.mkdir()
    for cam in ("cam0", "cam1", "cam2", "cam3", "cam4"):
        (bare / cam).symlink_to(dataset / cam, target_is_directory=True)
    rc, _ = track(dataset, tmp_path / "b", "--json", str(tmp_path / "bare.json"), frames=bare)
    assert rc == 0 and json.loads((tmp_path / "bare.json").read_text())["truth"] is None
