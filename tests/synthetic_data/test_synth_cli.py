"""irtrack-synth: the dataset folder, its truth, determinism and refusals."""

import csv
import hashlib
import subprocess
import sys
import tomllib

import cv2
import numpy as np
import pytest

from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig
from synthetic_data.cli import build_parser, main

SMALL = ["--resolution", "640x640", "--frames", "3", "--quiet"]


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _digest(folder):
    h = hashlib.sha256()
    for png in sorted(folder.glob("*/*.png")):
        h.update(png.relative_to(folder).as_posix().encode())
        h.update(png.read_bytes())
    return h.hexdigest()


def _run(args, capsys):
    """main(args) -> (exit code, stdout, stderr)."""
    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def morph(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "morph"
    assert main(["--out", str(out), "--scenario", "morph", "--seed", "4", *SMALL]) == 0
    return out


@pytest.mark.medium
def test_dataset_folder_layout_and_metadata(morph):
    names = [f"cam{i}" for i in range(5)]
    for name in names:
        pngs = sorted((morph / name).glob("*.png"))
        assert [p.name for p in pngs] == ["000000.png", "000001.png", "000002.png"]
        img = cv2.imread(str(pngs[0]), cv2.IMREAD_UNCHANGED)
        assert img.shape == (640, 640) and img.dtype == np.uint8
    rig = Rig.load(morph / "calibration.toml")
    assert rig.names == names and rig["cam0"].size_px == (640, 640)
    layout = MarkerLayout.load(morph / "scene.toml")
    assert len(layout) == 27 and layout.n_stations == 12
    meta = tomllib.loads((morph / "dataset.toml").read_text())
    assert meta["dataset"]["scenario"] == "morph" and meta["dataset"]["seed"] == 4
    assert meta["sensor"]["read_noise_dn"] == 2.0 and meta["sensor"]["background_dn"] == 8.0
    assert meta["figures"]["min_cameras_per_marker"] >= 3
    wing = _rows(morph / "truth_wing.csv")
    assert len(wing) == 3 and {f"z{i}_mm" for i in range(1, 13)} <= set(wing[0])
    assert {"theta_deg", "phi_deg", "psi_deg", "r_x_mm", "r_y_mm", "r_z_mm"} <= set(wing[0])


def test_truth_blobs_are_the_calibration_projection_of_truth_markers(morph):
    """truth_blobs u, v == calibration.toml projection of truth_markers: measured
    6.6e-7 px (the CSVs' 6 decimals); the morphing trailing edge moves within A_m."""
    rig = Rig.load(morph / "calibration.toml")
    markers = _rows(morph / "truth_markers.csv")
    blobs = _rows(morph / "truth_blobs.csv")
    assert len(markers) == 3 * 27 and len(blobs) == 3 * 5 * 27
    pos = {(int(r["frame"]), r["marker"]): [float(r[k]) for k in ("x_mm", "y_mm", "z_mm")]
           for r in markers}
    err = []
    for r in blobs:
        uv = rig[r["camera"]].project(np.array(pos[int(r["frame"]), r["marker"]]))
        err.append(np.abs(uv - [float(r["u_px"]), float(r["v_px"])]).max())
    assert max(err) < 1e-4
    assert all(r["visible"] in ("0", "1") for r in blobs)
    assert sum(r["visible"] == "1" for r in blobs) == len(blobs)  # all seen in the default rig
    wing = _rows(morph / "truth_wing.csv")
    z1 = [float(r["z1_mm"]) for r in wing]
    assert len(set(z1)) == 3 and max(abs(v) for v in z1) <= 4.0  # moving, within A_m


def test_the_peer_aniposelib_reads_the_calibration(morph):
    cameras = pytest.importorskip("aniposelib.cameras")
    group = cameras.CameraGroup.load(str(morph / "calibration.toml"))
    rig = Rig.load(morph / "calibration.toml")
    X = np.array([[10.0, -200.0, -20.0], [300.0, 500.0, 40.0]])
    for cam, ours in zip(group.cameras, rig, strict=True):
        np.testing.assert_allclose(cam.project(X).reshape(-1, 2), ours.project(X), atol=1e-9)


@pytest.mark.medium
def test_same_seed_same_bytes_other_seed_other_noise(morph, tmp_path, capsys):
    again = tmp_path / "again"
    assert main(["--out", str(again), "--scenario", "morph", "--seed", "4", *SMALL]) == 0
    assert _digest(again) == _digest(morph)
    assert (again / "truth_blobs.csv").read_bytes() == (morph / "truth_blobs.csv").read_bytes()
    other = tmp_path / "other"
    assert main(["--out", str(other), "--scenario", "morph", "--seed", "5", *SMALL]) == 0
    assert _digest(other) != _digest(morph)


@pytest.mark.medium
def test_refuses_to_overwrite_unless_forced(morph, tmp_path, capsys):
    before = _digest(morph)
    code, out, err = _run(["--out", str(morph), *SMALL], capsys)
    assert code == 2 and err.count("\n") == 1 and "--force" in err and "already holds" in err
    assert _digest(morph) == before  # nothing lost
    target = tmp_path / "forced"
    assert main(["--out", str(target), "--seed", "1", *SMALL]) == 0
    first = _digest(target)
    assert main(["--out", str(target), "--seed", "2", "--force", *SMALL]) == 0
    assert _digest(target) != first and not list(tmp_path.glob(".forced*"))
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    code, _, err = _run(["--out", str(foreign), "--force", *SMALL], capsys)
    assert code == 2 and "not an irtrack-synth dataset" in err
    assert (foreign / "thesis.tex").read_text() == "precious"


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--cameras", "1"], ["--cameras 1", ">= 2 cameras"]),
        (["--scenario", "flying"], ["flying", "static, morph, wand"]),
        (["--frames", "-3"], ["--frames -3", ">= 1"]),
        (["--frames", "0"], ["--frames 0"]),
        (["--resolution", "big"], ["WIDTHxHEIGHT"]),
        (["--resolution", "100"], ["'100' is not WIDTHxHEIGHT", "give both sides"]),
        (["--resolution", "100x100x3"], ["WIDTHxHEIGHT"]),
        (["--noise", "-1"], ["noise scale must be >= 0"]),
        (["--fps", "0"], ["--fps 0"]),
        (["--seed", "-1"], ["--seed -1"]),
        (["--exposure-ms", "10"], ["longer than the frame interval"]),
        (["--intensity", "3"], ["led_intensity"]),
        (["--ground-frames", "2"], ["--scenario wand only"]),
    ],
)
def test_bad_input_one_line_exit_2(args, words, tmp_path, capsys):
    out = tmp_path / "x"
    code, stdout, err = _run(["--out", str(out), *SMALL, *args], capsys)
    assert code == 2 and err.count("\n") == 1 and err.startswith("irtrack-synth: error:")
    for w in words:
        assert w in err
    assert not out.exists()


@pytest.mark.medium
def test_wand_scenario(tmp_path):
    out = tmp_path / "wand"
    assert main(["--out", str(out), "--scenario", "wand", "--frames", "6", "--cameras", "3",
                 "--resolution", "800x600", "--quiet"]) == 0
    markers = _rows(out / "truth_markers.csv")
    assert sorted({r["marker"] for r in markers}) == ["wand_0", "wand_1", "wand_2"]
    assert len(markers) == 18
    assert not (out / "truth_wing.csv").exists()
    assert MarkerLayout.load(out / "scene.toml").names == ("ground_origin", "ground_x",
                                                           "ground_y")
    p = np.array([[float(r[k]) for k in ("x_mm", "y_mm", "z_mm")] for r in markers])
    p = p.reshape(6, 3, 3)
    np.testing.assert_allclose(np.linalg.norm(p[:, 2] - p[:, 0], axis=1), 500.0, atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(p[:, 1] - p[:, 0], axis=1), 166.0, atol=1e-4)
    rig = Rig.load(out / "calibration.toml")
    assert rig.names == ["cam0", "cam1", "cam2"] and rig["cam2"].size_px == (800, 600)
    meta = tomllib.loads((out / "dataset.toml").read_text())
    assert meta["dataset"]["wand_offsets_mm"] == [0.0, 166.0, 500.0]
    # blobs where the truth says: the brightest pixel near each visible wand LED is lit
    for r in _rows(out / "truth_blobs.csv"):
        if r["visible"] == "1" and r["frame"] == "0":
            img = cv2.imread(str(out / r["camera"] / "000000.png"), cv2.IMREAD_UNCHANGED)
            u, v = round(float(r["u_px"])), round(float(r["v_px"]))
            assert img[max(v - 2, 0):v + 3, max(u - 2, 0):u + 3].max() > 40


@pytest.mark.medium
def test_wand_then_ground_square_frames(tmp_path):
    """--ground-frames: after the wand frames, the ground square alone, where it is."""
    out = tmp_path / "ground"
    assert main(["--out", str(out), "--scenario", "wand", "--frames", "4", "--ground-frames",
                 "2", "--resolution", "640x640", "--quiet"]) == 0
    markers = _rows(out / "truth_markers.csv")
    ground = [r for r in markers if int(r["frame"]) >= 4]
    assert {r["marker"] for r in ground} == {"ground_origin", "ground_x", "ground_y"}
    assert {r["marker"] for r in markers if int(r["frame"]) < 4} == {"wand_0", "wand_1",
                                                                      "wand_2"}
    layout = MarkerLayout.load(out / "scene.toml")
    for r in ground:
        np.testing.assert_allclose([float(r[k]) for k in ("x_mm", "y_mm", "z_mm")],
                                   layout.body_mm[layout.index(r["marker"])], atol=1e-6)
    meta = tomllib.loads((out / "dataset.toml").read_text())
    assert meta["dataset"]["ground_frames"] == [4, 6] and meta["dataset"]["frames"] == 6
    assert len(list((out / "cam0").glob("*.png"))) == 6
    blobs = [r for r in _rows(out / "truth_blobs.csv") if r["frame"] == "5"]
    assert len(blobs) == 15 and all(r["visible"] == "1" for r in blobs)
    img = cv2.imread(str(out / "cam0" / "000005.png"), cv2.IMREAD_UNCHANGED)
    n_lit, _ = cv2.connectedComponents((img >= 40).astype(np.uint8))
    assert n_lit - 1 >= 3  # three LEDs (plus, maybe, a bright hot pixel)


def test_ghosts_noise_levels_and_metadata(tmp_path):
    out = tmp_path / "g"
    assert main(["--out", str(out), "--scenario", "static", "--ghosts", "--noise", "none",
                 "--resolution", "512x512", "--frames", "1", "--quiet"]) == 0
    meta = tomllib.loads((out / "dataset.toml").read_text())
    assert meta["sensor"]["ghost_ratio"] == 0.3 and meta["sensor"]["read_noise_dn"] == 0.0
    img = cv2.imread(str(out / "cam0" / "000000.png"), cv2.IMREAD_UNCHANGED)
    n_lit, _ = cv2.connectedComponents((img >= 20).astype(np.uint8))
    assert n_lit - 1 > 27  # the LEDs plus their ghosts
    assert np.median(img) == 8 and img[img < 9].min() == 8  # noise-free background


@pytest.mark.medium
def test_defaults_and_console_script(tmp_path, monkeypatch):
    args = build_parser().parse_args([])
    assert (str(args.out), args.frames, args.scenario, args.cameras, args.resolution,
            args.fps, args.noise) == ("out/synth", 10, "morph", 5, (2048, 2048), 250.0, 1.0)
    monkeypatch.chdir(tmp_path)
    done = subprocess.run([sys.executable, "-m", "synthetic_data.cli", "--frames", "1",
                           "--resolution", "256x256"], capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr
    assert "Wrote 1 frames" in done.stdout and "seed 0" in done.stdout
    assert (tmp_path / "out" / "synth" / "cam4" / "000000.png").is_file()
