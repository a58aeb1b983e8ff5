"""irtrack-serve --rig: live frame sets streamed as the NatNet replay streams a folder."""

import numpy as np
import pytest

from irtrack.cameras.live import LiveSource
from irtrack.cli.serve import main as serve_main
from irtrack.io.framesource import FrameSource
from irtrack.links.natnet.replay import DatasetReplay
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig

CAMS = [f"cam{i}" for i in range(5)]


@pytest.mark.medium
def test_live_replay_streams_the_frames_of_the_folder(camera_dataset, tmp_path):
    """The replay fed by folder cameras on software trigger (LiveSource) streams the 12 frames
    with the positions of the replay of the folder itself (equal bit for bit)."""
    rig_path = tmp_path / "cameras.toml"
    rig_path.write_text("[rig]\nframe_rate_hz = 250.0\n" + "".join(
        f'[cameras.{c}]\nbackend = "folder"\npath = "{camera_dataset / c}"\n'
        f'trigger = "software"\n' for c in CAMS))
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
