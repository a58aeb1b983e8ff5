"""irtrack-bodies create and check: a set from a static capture within 0.05 mm of the true
one, a symmetric one refused with the reason and nothing written."""

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from irtrack.cli.bodies import main
from irtrack.records.marker_set import MarkerSet
from synthetic_data.bodies import make_sets
from synthetic_data.renderer import Renderer
from synthetic_data.smartx_rig import TARGET_WORLD_MM, default_rig

N_FRAMES = 8
BOX = "-100,-100,-120:100,100,90"


def capture(folder, body_mm, seed=4):
    """A static capture of one body at the rig's centre: N_FRAMES sets of 5 cameras
    (1024 x 1024 px, the default sensor noise, a fresh noise draw per frame)."""
    rig = default_rig(5, (1024, 1024))
    R = Rotation.random(random_state=np.random.default_rng(seed)).as_matrix()
    world = body_mm @ R.T + np.asarray(TARGET_WORLD_MM)
    renderer = Renderer(rig, seed=seed)
    for k in range(N_FRAMES):
        images, _ = renderer.render_grayscale(k, world)
        for cam, image in zip(rig.names, images, strict=True):
            (folder / cam).mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(folder / cam / f"{k:06d}.png"), image)
    rig.save(folder / "calibration.toml")
    return world


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    root = tmp_path_factory.mktemp("create")
    (true_set,) = make_sets(1, 12)
    world = capture(root / "cap", true_set.body_mm)
    return root, world


@pytest.mark.medium
def test_a_created_set_is_within_0_05_mm_of_the_true_one(probe, capsys):
    """Markers averaged over 8 frame sets: every created marker within 0.05 mm of the true
    one, in the set's frame (centroid origin, world axes; measured <= 0.02 mm)."""
    root, world = probe
    out = root / "sets" / "probe.toml"
    assert main(["create", "--frames", str(root / "cap"), "--calibration",
                 str(root / "cap" / "calibration.toml"), "--box", BOX, "--name", "probe",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "5 markers of 'probe' averaged over 8 of 8 frame sets" in printed
    s = MarkerSet.load(out)
    true = world - world.mean(axis=0)
    d = np.linalg.norm(s.body_mm[:, None] - true[None], axis=-1)
    assert sorted(d.argmin(axis=1).tolist()) == list(range(5))
    assert d.min(axis=1).max() < 0.05, d.min(axis=1)
    assert main(["check", str(out)]) == 0


@pytest.mark.medium
def test_a_symmetric_set_is_refused_and_nothing_written(tmp_path, one_line):
    """A 60 x 40 mm rectangle of markers: exit 2, one line saying it is symmetric and why,
    no file."""
    rect = np.array([[0, 0, 0], [60, 0, 0], [60, 40, 0], [0, 40, 0]], float) - [30, 20, 0]
    capture(tmp_path / "cap", rect)
    out = tmp_path / "rect.toml"
    assert main(["create", "--frames", str(tmp_path / "cap"), "--calibration",
                 str(tmp_path / "cap" / "calibration.toml"), "--box", BOX, "--name", "rect",
                 "--out", str(out)]) == 2
    one_line("irtrack-bodies: error:", "'rect' not written, symmetric", "relabelling", " mm = ")
    assert not out.exists()


@pytest.mark.medium
def test_check_exits_1_on_a_symmetric_set_and_names_it(tmp_path, capsys):
    rect = MarkerSet("rect", ("a", "b", "c", "d"),
                     [[0, 0, 0], [60, 0, 0], [60, 40, 0], [0, 40, 0]], 1.0, True, np.zeros(3))
    rect.save(tmp_path / "rect.toml")
    make_sets(1, 3)[0].save(tmp_path / "ok.toml")
    assert main(["check", str(tmp_path / "rect.toml"), str(tmp_path / "ok.toml")]) == 1
    out = capsys.readouterr().out
    assert "rect: refused, symmetric" in out and "body_1: unique" in out


@pytest.mark.parametrize("argv, message", [
    (["create", "--frames", "f", "--calibration", "c", "--box", "1,2:3", "--name", "n",
      "--out", "o.toml"], "--box '1,2:3': expected X0,Y0,Z0:X1,Y1,Z1"),
    (["create", "--frames", "f", "--calibration", "c", "--box", BOX, "--name", "n",
      "--out", "o.toml", "--tolerance-mm", "0"], "--tolerance-mm 0: expected > 0"),
    (["check", "missing.toml"], "marker-set file missing.toml does not exist"),
])
def test_bad_input_is_one_line_and_status_2(argv, message, one_line, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    one_line("irtrack-bodies: error:", message)
