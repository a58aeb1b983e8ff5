"""irtrack-synth --scenario bodies -> irtrack-track --bodies --poses -> irtrack-serve --bodies,
read back by the PyPI natnet client with the poses of the CSV."""

import csv

import numpy as np
import pytest

from irtrack.cli.track import main as track_main
from synthetic_data.bodies import TRUTH_COLUMNS
from synthetic_data.cli import main as synth_main

N_FRAMES = 6


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    root = tmp_path_factory.mktemp("bodies")
    out = root / "B"
    assert synth_main(["--out", str(out), "--scenario", "bodies", "--bodies", "4", "--frames",
                       str(N_FRAMES), "--seed", "8", "--quiet"]) in (0, None)
    assert track_main(["--frames", str(out), "--calibration", str(out / "calibration.toml"),
                       "--bodies", str(out / "bodies"), "--poses", str(root / "P.csv"),
                       "--c3d", str(root / "P.c3d"), "--rrd", str(root / "P.rrd"),
                       "--quiet"]) == 0
    with open(root / "P.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return out, root, rows


@pytest.mark.medium
def test_the_dataset_has_its_truth_and_sets(tracked):
    out, _, _ = tracked
    with open(out / "truth_bodies.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == TRUTH_COLUMNS
        assert len(list(reader)) == 4 * N_FRAMES
    assert sorted(p.name for p in (out / "bodies").iterdir()) == [
        f"body_{i}.toml" for i in range(1, 5)]
    assert not (out / "scene.toml").exists()


@pytest.mark.medium
def test_poses_match_the_truth(tracked):
    """Every body with >= 3 markers shown has a pose: RMS error <= 0.05 mm, none beyond
    0.3 mm (measured RMS 0.010, max 0.018 mm; at 1024 x 1024 px RMS 0.13, max 0.34 mm)."""
    out, _, rows = tracked
    truth = {(r["frame"], r["body"]): r for r in csv.DictReader(open(out / "truth_bodies.csv"))}
    assert list(rows[0])[:11] == ["frame", "body", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy",
                                  "qz", "residual_mm", "markers_used"]
    errors = []
    for r in rows:
        t = truth[(r["frame"], r["body"])]
        if int(t["markers_visible"]) < 3:
            continue
        assert r["status"] == "tracked", r
        d = np.linalg.norm([float(r[k]) - float(t[k]) for k in ("x_mm", "y_mm", "z_mm")])
        errors.append(d)
    assert len(errors) >= 3 * N_FRAMES
    assert np.sqrt(np.mean(np.square(errors))) <= 0.05 and max(errors) < 0.3, sorted(errors)


@pytest.mark.medium
def test_c3d_labels_the_body_markers(tracked):
    import c3d

    _, root, _ = tracked
    with open(root / "P.c3d", "rb") as f:
        reader = c3d.Reader(f)
        labels = [s.strip() for s in reader.point_labels]
        frames = list(reader.read_frames())
    assert labels[:2] == ["body_1/m1", "body_1/m2"] and len(labels) == 20
    assert len(frames) == N_FRAMES


@pytest.mark.medium
def test_rerun_recording_has_each_body_s_axes_and_trail(tracked):
    """One transform (with its axes) per tracked frame set and one trail per frame set, for
    each body, read back with rerun's own reader."""
    import rerun as rr

    _, root, rows = tracked
    entities: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(str(root / "P.rrd")).stream().collect().stream():
        name = str(chunk.entity_path)
        entities[name] = entities.get(name, 0) + chunk.num_rows
    for b in ("body_1", "body_2", "body_4"):
        tracked_sets = sum(r["body"] == b and r["status"] == "tracked" for r in rows)
        assert entities[f"/world/bodies/{b}"] == tracked_sets > 0
        assert entities[f"/world/trails/{b}"] == N_FRAMES


@pytest.mark.medium
def test_natnet_client_reads_the_rigid_bodies_with_the_csv_poses(tracked, natnet_serve):
    """4 rigid bodies, ids 1-4 named after the sets, tracking-valid where the CSV has a pose,
    positions equal to the CSV's within 0.01 mm (float32 metres)."""
    out, _, rows = tracked
    csv_pose = {(int(r["frame"]), r["body"]): r for r in rows}
    frames, models, rc, tail = natnet_serve(
        ["--frames", str(out), "--bodies", str(out / "bodies"), "--repeat", "--duration-s", "30"],
        2 * N_FRAMES, 20)
    assert rc == 0, tail
    assert len(frames) >= 2 * N_FRAMES
    names = {rb.id_num: rb.name for rb in models[0].rigid_bodies}
    assert names == {1: "body_1", 2: "body_2", 3: "body_3", 4: "body_4"}
    for f in frames:
        assert len(f.rigid_bodies) == 4
        for rb in f.rigid_bodies:
            r = csv_pose[(f.prefix.frame_number, names[rb.id_num])]
            assert rb.tracking_valid == (r["status"] == "tracked")
            if rb.tracking_valid:
                xyz = np.array([float(r[k]) for k in ("x_mm", "y_mm", "z_mm")])
                assert np.abs(np.array(rb.pos) * 1000.0 - xyz).max() < 0.01
                assert rb.marker_error > 0


@pytest.mark.parametrize("argv, message", [
    (["--scene", "s.toml"], "--scene and --bodies"),
    (["--out", "m.csv"], "--out with --bodies"),
    ([], "no output: give --poses"),
])
@pytest.mark.medium
def test_bodies_options_that_cannot_apply_are_refused(tracked, argv, message, one_line):
    out, root, _ = tracked
    assert track_main(["--frames", str(out), "--calibration", str(out / "calibration.toml"),
                       "--bodies", str(out / "bodies"), *argv]) == 2
    one_line("irtrack-track: error:", message)


@pytest.mark.medium
def test_poses_without_bodies_and_bodies_without_calibration_are_refused(tracked, one_line):
    out, root, _ = tracked
    assert track_main(["--frames", str(out), "--bodies", str(out / "bodies"), "--poses",
                       str(root / "x.csv")]) == 2
    one_line("--bodies needs --calibration")
    assert track_main(["--frames", str(out), "--calibration", str(out / "calibration.toml"),
                       "--poses", str(root / "x.csv")]) == 2
    one_line("--poses needs --bodies")
    assert not (root / "x.csv").exists()
