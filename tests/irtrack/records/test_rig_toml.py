"""Rig TOML in the anipose layout: exact round trip, aniposelib reads it, bad files."""

import numpy as np
import pytest

from irtrack.records.errors import CalibrationError
from irtrack.records.rig import Rig
from synthetic_data.smartx_rig import default_rig


def test_round_trip_is_exact(tmp_path):
    rig = default_rig()
    rig.save(tmp_path / "cal.toml")
    back = Rig.load(tmp_path / "cal.toml")
    assert back.names == rig.names
    for a, b in zip(rig, back, strict=True):
        for attr in ("matrix", "dist", "rvec", "tvec_mm"):
            np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr))
        assert a.size_px == b.size_px
    assert back.metadata["frame_rate_hz"] == 250.0


def test_aniposelib_reads_our_file_and_projects_the_same(tmp_path):
    aniposelib = pytest.importorskip("aniposelib.cameras")
    rig = default_rig()
    rig.save(tmp_path / "cal.toml")
    group = aniposelib.CameraGroup.load(str(tmp_path / "cal.toml"))
    assert [c.get_name() for c in group.cameras] == rig.names
    X = np.random.default_rng(0).normal(0, 300, size=(50, 3))
    for ours, theirs in zip(rig, group.cameras, strict=True):
        np.testing.assert_allclose(theirs.project(X).reshape(-1, 2), ours.project(X), atol=1e-9)


def test_more_than_ten_cameras_keep_their_order(tmp_path):
    rig = default_rig(n_cameras=12, resolution=(640, 480))
    rig.save(tmp_path / "cal.toml")
    assert Rig.load(tmp_path / "cal.toml").names == [f"cam{i}" for i in range(12)]


@pytest.mark.parametrize(
    "text, message",
    [
        ("[cam_0\nname = 1", "not valid TOML"),
        ("[cam_0]\nname = 'a'\n[cam_1]\nname = 'b'\n", "missing key"),
        ("[camera]\nname = 'a'\n", "unexpected table"),
    ],
)
def test_corrupt_files_name_the_problem(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=message) as info:
        Rig.load(path)
    assert str(path) in str(info.value)


def test_missing_file_suggests_calibrating(tmp_path):
    with pytest.raises(CalibrationError, match="irtrack-calibrate"):
        Rig.load(tmp_path / "nope.toml")


def test_save_is_atomic_keeps_a_backup_and_leaves_no_temp_files(tmp_path):
    default_rig().save(tmp_path / "cal.toml")
    backup = default_rig(3).save(tmp_path / "cal.toml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.toml", "cal.toml.bak"]
    assert backup == tmp_path / "cal.toml.bak"
    assert len(Rig.load(tmp_path / "cal.toml")) == 3
    assert len(Rig.load(backup)) == 5
