"""Small rendered datasets shared by the camera tests (5 cameras, 1024^2): 12 frames of the
morphing wing, 6 frames of 4 rigid bodies; and rig files of folder cameras playing them."""

import pytest

from synthetic_data.cli import main as synth_main


@pytest.fixture(scope="session")
def camera_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("cams") / "D"
    rc = synth_main(["--out", str(out), "--frames", "12", "--seed", "3", "--scenario", "morph",
                     "--resolution", "1024x1024", "--quiet"])
    assert rc in (0, None)
    return out


@pytest.fixture(scope="session")
def bodies_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("bodies") / "B"
    rc = synth_main(["--out", str(out), "--scenario", "bodies", "--bodies", "4", "--frames",
                     "6", "--seed", "8", "--resolution", "1024x1024", "--quiet"])
    assert rc in (0, None)
    return out


@pytest.fixture
def folder_rig(tmp_path):
    """folder_rig(dataset) -> a rig file whose folder cameras cam0..cam4, on software
    trigger at 250 Hz, play the dataset's camera folders."""
    def write(dataset):
        path = tmp_path / "cameras.toml"
        path.write_text("[rig]\nframe_rate_hz = 250.0\n" + "".join(
            f'[cameras.cam{i}]\nbackend = "folder"\npath = "{dataset / f"cam{i}"}"\n'
            'trigger = "software"\n' for i in range(5)))
        return path
    return write
