"""irtrack-serve --rig: live frame sets streamed as the NatNet replay streams a folder."""

import numpy as np
import pytest

from irtrack.cameras.live import LiveSource
from irtrack.cli.serve import main as serve_main
from irtrack.io.framesource import FrameSource
from irtrack.links.natnet.replay import DatasetReplay
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig


@pytest.mark.medium
def test_live_replay_streams_the_frames_of_the_folder(camera_dataset, folder_rig):
    """The replay fed by folder cameras on software trigger (LiveSource) streams the 12 frames
    with the positions of the replay of the folder itself (equal bit for bit)."""
    rig_path = folder_rig(camera_dataset)
    rig = Rig.load(camera_dataset / "calibration.toml")
    layout = MarkerLayout.load(camera_dataset / "scene.toml")
    offline = list(DatasetReplay(FrameSource(camera_dataset), rig, layout, 250.0))
    with LiveSource(rig_path) as source:
        live = list(DatasetReplay(source, rig, layout, 250.0))
    assert [f.frame_number for f in live] == [f.frame_number for f in offline] == list(range(12))
    for a, b in zip(live, offline, strict=True):
        assert np.array_equal(a.markers_world_mm, b.markers_world_mm, equal_nan=True)


def test_serve_refuses_rig_with_repeat_or_frames(tmp_path, capsys):
    """--rig with --repeat or --frames: one line, status 2."""
    rig = tmp_path / "r.toml"
    rig.write_text('[cameras.cam0]\nbackend = "folder"\npath = "x"\n')
    assert serve_main(["--rig", str(rig), "--frames", "d", "--calibration", "c", "--scene",
                       "s"]) == 2
    assert "not both" in capsys.readouterr().err
    assert serve_main(["--plant", "--rig", str(rig)]) == 2
    assert "--rig" in capsys.readouterr().err


@pytest.mark.medium
def test_serve_streams_rigid_bodies_of_live_cameras(bodies_dataset, folder_rig, capsys):
    """irtrack-serve --rig --bodies: the replay of folder cameras on software trigger streams
    the rigid bodies of the replay of the folder (6 frames of 4 bodies at 1024 x 1024 px,
    every pose equal bit for bit), and the command streams all 6 frame sets, exit 0."""
    import warnings

    from irtrack.cli.track_bodies import load_checked_sets

    data = bodies_dataset
    rig_path = folder_rig(data)
    rig = Rig.load(data / "calibration.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the seed's two look-alike bodies (warned, used)
        sets = load_checked_sets(data / "bodies")
    offline = list(DatasetReplay(FrameSource(data), rig, None, 250.0, bodies=sets))
    with LiveSource(rig_path) as source:
        live = list(DatasetReplay(source, rig, None, 250.0, bodies=sets))
    assert [f.frame_number for f in live] == [f.frame_number for f in offline] == list(range(6))
    tracked = 0
    for a, b in zip(live, offline, strict=True):
        assert len(a.body_states) == len(b.body_states) == 4
        for p, q in zip(a.body_states, b.body_states, strict=True):
            assert (p.position_mm is None) == (q.position_mm is None)
            if p.position_mm is not None:
                tracked += 1
                assert np.array_equal(p.position_mm, q.position_mm)
                assert np.array_equal(p.R_world_from_body, q.R_world_from_body)
    assert tracked >= 12
    assert serve_main(["--rig", str(rig_path), "--calibration", str(data / "calibration.toml"),
                       "--bodies", str(data / "bodies"), "--command-port", "0", "--data-port",
                       "0"]) == 0
    out = capsys.readouterr().out
    assert "live cameras of" in out and "streamed 6 frames (6 tracked" in out, out


def test_serve_rig_bodies_needs_the_calibration(tmp_path, capsys):
    """--rig --bodies without --calibration (no dataset folder to default it from): one line,
    status 2."""
    rig = tmp_path / "r.toml"
    rig.write_text('[cameras.cam0]\nbackend = "folder"\npath = "x"\n')
    assert serve_main(["--rig", str(rig), "--bodies", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "needs --calibration" in err and len(err.strip().splitlines()) == 1, err
