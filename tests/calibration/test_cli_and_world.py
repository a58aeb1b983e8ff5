"""irtrack-calibrate on bad input, output safety, determinism; world frames."""

import json
import re

import numpy as np
import pytest

from calibration.cli import main
from calibration.demo import compare_with_truth, make_demo
from calibration.sightings import write_sightings_csv
from calibration.world import ground_square_transform, triad_transform
from irtrack.geometry import rotation_from_euler
from irtrack.rig import Rig
from synthetic_data.wand import ground_square_markers
from synthetic_data.wing import default_layout

FAST = ["--demo", "--demo-frames", "150", "--demo-cameras", "3", "-q", "--no-progress"]


def _blob_csv(path, demo):
    """Unlabelled blobs (no point column), as another system would export them."""
    s = demo.sightings
    with open(path, "w") as f:
        f.write("frame,camera,u_px,v_px\n")
        c, fr, p = np.nonzero(s.seen)
        for ci, fi, pi in zip(c, fr, p, strict=True):
            u, v = s.uv_px[ci, fi, pi]
            f.write(f"{fi},{s.camera_names[ci]},{float(u)!r},{float(v)!r}\n")


def test_demo_cli_is_deterministic_and_keeps_a_backup(tmp_path):
    """Same input -> byte-identical calibration file; an existing file becomes .bak."""
    out = tmp_path / "cal.toml"
    assert main(FAST + ["-o", str(out), "--json", str(tmp_path / "s.json")]) == 0
    first = out.read_bytes()
    assert main(FAST + ["-o", str(out)]) == 0
    assert out.read_bytes() == first
    assert (tmp_path / "cal.toml.bak").read_bytes() == first
    summary = json.loads((tmp_path / "s.json").read_text())
    for key in ("cameras", "reprojection_rms_px", "reprojection_mean_px", "per_camera",
                "wand_length_mean_mm", "wand_length_std_mm", "mean_3d_error_mm",
                "camera_center_error_mm_max", "rotation_error_deg_max",
                "focal_error_pct_max"):
        assert key in summary, key
    assert {"name", "rms_px", "mean_px", "sightings"} <= set(summary["per_camera"][0])
    assert len(Rig.load(out)) == 3


def test_output_reads_in_aniposelib(tmp_path):
    """The calibration file is the anipose layout: the peer projects like we do (1e-6 px)."""
    cameras = pytest.importorskip("aniposelib.cameras")
    out = tmp_path / "cal.toml"
    assert main(FAST + ["-o", str(out)]) == 0
    ours = Rig.load(out)
    group = cameras.CameraGroup.load(str(out))
    X = np.random.default_rng(0).normal(0, 300, (20, 3))
    theirs = np.stack([c.project(X).reshape(-1, 2) for c in group.cameras])
    assert np.max(np.abs(theirs - ours.project(X))) < 1e-6


def test_blob_csv_with_initial_calibration(tmp_path):
    """Unlabelled blobs + --initial: the wand is found, the rig recovered."""
    demo = make_demo(n_cameras=3, n_frames=200, seed=1)
    _blob_csv(tmp_path / "b.csv", demo)
    Rig(tuple(demo.initial_cameras)).save(tmp_path / "init.toml")
    code = main(["--detections", str(tmp_path / "b.csv"), "--initial",
                 str(tmp_path / "init.toml"), "--fit-k2", "-o", str(tmp_path / "c.toml"),
                 "--json", str(tmp_path / "s.json"), "-q", "--no-progress"])
    assert code == 0
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["wand_frames"] == 200 and s["mean_3d_error_mm"] < 0.2


def test_wrong_wand_exits_2_with_advice(tmp_path, capsys):
    demo = make_demo(n_cameras=3, n_frames=60, seed=1)
    _blob_csv(tmp_path / "b.csv", demo)
    code = main(["--detections", str(tmp_path / "b.csv"), "--wand", "0,100,500",
                 "--focal-px", "2000", "--image-size", "2048x2048", "-o",
                 str(tmp_path / "c.toml")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search("match(es)? the wand", err[0]) and "check --wand" in err[0]


def test_garbage_csv_rows_are_counted(tmp_path, caplog):
    demo = make_demo(n_cameras=3, n_frames=150, seed=2)
    path = tmp_path / "s.csv"
    write_sightings_csv(path, demo.sightings)
    with open(path, "a") as f:
        f.write("7,cam0,nan,1.0,0\n8,cam1,12,oops,1\n9,cam2,1e999,2,2\n")
    Rig(tuple(demo.initial_cameras)).save(tmp_path / "init.toml")
    code = main(["--detections", str(path), "--initial", str(tmp_path / "init.toml"),
                 "-o", str(tmp_path / "c.toml"), "--json", str(tmp_path / "j.json"), "-q",
                 "--no-progress"])
    assert code == 0
    assert json.loads((tmp_path / "j.json").read_text())["input_rejected"]["csv_rows"] == 3
    assert "rejected 3 row(s)" in caplog.text


def test_unwritable_output_fails_first_and_keeps_the_old_file(tmp_path, capsys):
    out = tmp_path / "cal.toml"
    out.write_text("old calibration\n")
    (tmp_path / "a_file").write_text("")
    code = main(FAST + ["-o", str(out), "--json", str(tmp_path / "a_file" / "s.json")])
    assert code == 2
    assert "cannot write summary" in capsys.readouterr().err
    assert out.read_text() == "old calibration\n"
    assert not (tmp_path / "cal.toml.bak").exists()
    code = main(FAST + ["-o", str(tmp_path)])  # a folder
    assert code == 2
    assert "is a folder" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--detections", "x.csv", "--demo"], "exactly one input"),
    (["--demo", "--wand", "0,250,500"], "too close to the centre"),
    (["--detections", "nope.csv"], "cannot read sightings CSV"),
    (["--demo", "--no-wand"], "drop --no-wand"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, argv, message):
    assert main(argv + ["-o", str(tmp_path / "c.toml"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_missing_intrinsics_message(tmp_path, capsys):
    demo = make_demo(n_cameras=3, n_frames=60, seed=1)
    write_sightings_csv(tmp_path / "s.csv", demo.sightings)
    assert main(["--detections", str(tmp_path / "s.csv"), "-o", str(tmp_path / "c.toml")]) == 2
    assert "--focal-px F|auto with --image-size" in capsys.readouterr().err
    assert main(["--detections", str(tmp_path / "s.csv"), "--focal-px", "auto",
                 "-o", str(tmp_path / "c.toml")]) == 2
    assert "needs --image-size" in capsys.readouterr().err


def test_ground_square_defines_the_world():
    """Markers of a square rotated/moved by a known transform give that transform back
    (1e-12), and the arms fix the scale of a scale-free scene."""
    R = rotation_from_euler(0.3, -0.2, 1.1)
    t = np.array([100.0, -50.0, 20.0])
    markers_old = (ground_square_markers() - t) @ R  # world = R old + t
    w = ground_square_transform(markers_old)
    assert np.allclose(w.R_new_from_old, R, atol=1e-12)
    assert np.allclose(w.t_new, t, atol=1e-9)
    w2 = ground_square_transform(markers_old / 3.0, (400.0, 300.0), fix_scale=True)
    assert w2.scale == pytest.approx(3.0, rel=1e-12)
    assert np.allclose(w2.scale * (markers_old / 3.0) @ w2.R_new_from_old.T + w2.t_new,
                       ground_square_markers(), atol=1e-9)
    with pytest.raises(Exception, match="collinear"):
        ground_square_transform(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]))


def test_triad_defines_the_body_frame():
    layout = default_layout()
    nominal = layout.body_mm[list(layout.body_frame_indices)]
    R = rotation_from_euler(0.05, 0.02, -0.3)
    measured = nominal @ R.T + [10.0, 20.0, 30.0]
    w = triad_transform(layout, measured)
    assert np.allclose(measured @ w.R_new_from_old.T + w.t_new, nominal, atol=1e-9)


def test_frames_folder_rendered_and_detected(tmp_path):
    """--frames: 100 rendered 800 x 800 wand frames of 3 cameras (+3 ground-square
    frames, rejected as not a wand), blobs by irtrack's detector, focal 10 % off.

    Measured: mean reprojection 0.018 px, mean 3-D wand error 0.046 mm, focal within
    0.46 %, centres within 5.3 mm (0.4 s of waving covers a small volume, and the
    principal point stays at the image centre while the truth's is a few px off)."""
    from synthetic_data.cli import main as synth

    data = tmp_path / "wand"
    assert synth(["--out", str(data), "--scenario", "wand", "--frames", "100", "--cameras",
                  "3", "--resolution", "800x800", "--ground-frames", "3", "--quiet"]) == 0
    out, js = tmp_path / "cal.toml", tmp_path / "s.json"
    assert main(["--frames", str(data), "--focal-px", "920", "--fit-k2", "--min-shared", "20",
                 "-o", str(out), "--json", str(js), "-q", "--no-progress"]) == 0
    s = json.loads(js.read_text())
    assert s["wand_frames"] == 100
    assert s["input_rejected"]["camera_frames_not_wand"] == {"cam0": 3, "cam1": 3, "cam2": 3}
    assert s["reprojection_mean_px"] < 0.1 and s["mean_3d_error_mm"] < 0.2
    errors = compare_with_truth(list(Rig.load(out)), Rig.load(data / "calibration.toml"))
    assert errors["focal_error_pct_max"] < 1.5
    assert errors["camera_center_error_mm_max"] < 15.0
