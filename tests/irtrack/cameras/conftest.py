"""A small rendered dataset shared by the camera tests (12 frames, 5 cameras, 1024^2)."""

import pytest

from synthetic_data.cli import main as synth_main


@pytest.fixture(scope="session")
def camera_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("cams") / "D"
    rc = synth_main(["--out", str(out), "--frames", "12", "--seed", "3", "--scenario", "morph",
                     "--resolution", "1024x1024", "--quiet"])
    assert rc in (0, None)
    return out
