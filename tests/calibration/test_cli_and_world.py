"""irtrack-calibrate on bad input, output safety, determinism; world frames."""

import json
import re

import numpy as np
import pytest

from calibration.cli import main
from calibration.demo import compare_with_truth, make_demo, similarity
from calibration.sightings import write_sightings_csv
from calibration.world import ground_square_transform, triad_transform
from irtrack.body.geometry import rotation_from_euler
from irtrack.records.rig import Rig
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


@pytest.mark.medium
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


@pytest.mark.medium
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


@pytest.mark.medium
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


@pytest.mark.medium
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


@pytest.mark.slow
def test_frames_folder_of_a_rig_unlike_the_default(tmp_path):
    """--frames, no model flags, --focal-px auto: 4 cameras of a ring at 640 x 512 (f ~550
    px, principal points 4-6 px off centre, k1 -0.1, k2 0.015), a 0/100/250 mm wand
    waved for 5 s (120 frames), +3 ground-square frames (rejected as not a wand), blobs
    found by irtrack's detector in the rendered PNGs.

    Measured: model f, cx, cy, k1 on 4/4, centres 0.52 mm RMS after rigid alignment,
    rotations 0.020 deg, focal 0.052 %; focal and principal point within 2.1 sigma (RMS
    of the 12 errors/sigma 1.16; 1.6 before the held parameters were considered in the
    covariance, calibration.covariance), sigma_f 0.015-0.025 % of f."""
    from calib_rigs import ring_rig

    from synthetic_data.dataset import DatasetConfig, write_dataset

    rig = ring_rig(n=4, size=(640, 512), focal_px=550.0, dist=(-0.1, 0.015, 0, 0, 0),
                   offset_px=4.0)
    data = tmp_path / "wand"
    write_dataset(DatasetConfig(out_dir=data, n_frames=120, fps=25.0, scenario="wand",
                                n_cameras=4, resolution=(640, 512),
                                wand_offsets_mm=(0.0, 100.0, 250.0), ground_frames=3),
                  progress=False, rig=rig)
    out, js = tmp_path / "cal.toml", tmp_path / "s.json"
    assert main(["--frames", str(data), "--wand", "0,100,250", "--focal-px", "auto",
                 "--image-size", "640x512", "--min-shared", "20", "-o", str(out),
                 "--json", str(js), "-q", "--no-progress"]) == 0
    s = json.loads(js.read_text())
    assert s["wand_frames"] == 120
    assert s["input_rejected"]["camera_frames_not_wand"] == dict.fromkeys(rig.names, 3)
    cameras = list(Rig.load(out))
    errors = compare_with_truth(cameras, rig)
    a = np.stack([c.center_world_mm for c in cameras])
    b = np.stack([c.center_world_mm for c in rig])
    _, R, t = similarity(a, b)
    rms = np.sqrt(np.mean(np.sum((((a - a.mean(0)) @ R.T + b.mean(0)) - b) ** 2, axis=1)))
    assert rms < 2.0
    assert errors["rotation_error_deg_max"] < 0.05 and errors["focal_error_pct_max"] < 0.5
    z = []
    for cam, truth, pc in zip(cameras, rig, s["per_camera"], strict=True):
        assert pc["focal_px_std"] <= 0.005 * pc["focal_px"]
        z.append((cam.matrix[0, 0] - truth.matrix[0, 0]) / pc["focal_px_std"])
        z += list((cam.matrix[:2, 2] - truth.matrix[:2, 2]) / pc["principal_point_px_std"])
    assert np.sum(np.abs(z) > 3.0) <= 1  # "nearly every camera"
