"""Hand-edited calibration and scene files: every wrong type, shape or value is one
CalibrationError / SceneError naming the file, the table and key, and the fix (never a
TypeError or a silently rounded value)."""

import math

import numpy as np
import pytest
import tomli_w

from irtrack.records.camera import Camera
from irtrack.records.errors import CalibrationError, SceneError
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import default_layout


def _cam0(key, value):
    def edit(doc):
        doc["cam_0"][key] = value
    return edit


def _matrix(i, j, value):
    def edit(doc):
        doc["cam_0"]["matrix"][i][j] = value
    return edit


CALIBRATION_CASES = [
    ("size = 512", _cam0("size", 512), r"\[cam_0\] size .*found 512"),
    ("size as text", _cam0("size", "2048x2048"), r"\[cam_0\] size .*found '2048x2048'"),
    ("size fractional", _cam0("size", [2048.5, 2048]), "whole pixels"),
    ("size zero", _cam0("size", [0, 2048]), "whole pixels > 0"),
    ("size negative", _cam0("size", [-5, 2048]), "whole pixels > 0"),
    ("size three values", _cam0("size", [2048, 2048, 3]), r"\[cam_0\] size"),
    ("size bools", _cam0("size", [True, True]), r"\[cam_0\] size"),
    ("matrix strings", _cam0("matrix", [["1", "0", "1"], ["0", "1", "1"], ["0", "0", "1"]]),
     r"\[cam_0\] matrix: expected a 3 x 3 array"),
    ("matrix 2 x 3", _cam0("matrix", [[1.0, 0.0, 5.0], [0.0, 1.0, 5.0]]), r"matrix: expected"),
    ("matrix NaN", _matrix(0, 0, math.nan), r"\[cam_0\] matrix: expected .* finite"),
    ("matrix inf", _matrix(1, 2, math.inf), r"\[cam_0\] matrix"),
    ("focal length zero", _matrix(0, 0, 0.0), "fx, fy > 0"),
    ("focal length negative", _matrix(1, 1, -2000.0), "fx, fy > 0"),
    ("matrix bottom row", _matrix(2, 2, 2.0), r"\[0, 0, 1\]"),
    ("rotation matrix, not orthonormal", _cam0("rotation", [[1, 2, 3], [4, 5, 6], [7, 8, 9]]),
     "Rodrigues vector .* not orthonormal"),
    ("rotation matrix, orthonormal", _cam0("rotation", np.eye(3).tolist()),
     "Rodrigues vector .*3 x 3 matrix; convert"),
    ("rotation text", _cam0("rotation", ["x", "y", "z"]), r"\[cam_0\] rotation"),
    ("rotation two values", _cam0("rotation", [0.1, 0.2]), r"\[cam_0\] rotation"),
    ("translation inf", _cam0("translation", [0.0, 0.0, math.inf]), r"\[cam_0\] translation"),
    ("translation missing", lambda d: d["cam_0"].pop("translation"), "missing key.*translation"),
    ("distortions seven", _cam0("distortions", [0.0] * 7), r"\[cam_0\] distortions"),
    ("distortions text", _cam0("distortions", ["k1"]), r"\[cam_0\] distortions"),
    ("distortions NaN", _cam0("distortions", [math.nan, 0, 0, 0, 0]), "distortions"),
    ("name a number", _cam0("name", 5), r"\[cam_0\] name: expected a non-empty string"),
    ("name empty", _cam0("name", ""), r"\[cam_0\] name"),
    ("duplicate names", lambda d: d["cam_1"].__setitem__("name", "cam0"), "repeated: cam0"),
    ("one camera", lambda d: [d.pop(f"cam_{i}") for i in range(1, 5)], "1 camera table"),
    ("camera table a value", lambda d: d.__setitem__("cam_9", 5), "unexpected table.*cam_9"),
    ("metadata a value", lambda d: d.__setitem__("metadata", 5), r"\[metadata\] must be a"),
    ("units metres", lambda d: d["metadata"].__setitem__("units", "m"), "units = 'm'"),
]


@pytest.mark.parametrize("what, edit, match", CALIBRATION_CASES,
                         ids=[c[0] for c in CALIBRATION_CASES])
def test_bad_calibration_file_is_one_error_naming_file_key_and_fix(tmp_path, what, edit, match):
    doc = default_rig().to_toml_dict()
    edit(doc)
    path = tmp_path / "cal.toml"
    path.write_text(tomli_w.dumps(doc))
    with pytest.raises(CalibrationError, match=match) as info:
        Rig.load(path)
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message
    assert "irtrack-calibrate" in message or "convert" in message


def test_empty_calibration_file_says_it_has_no_cameras(tmp_path):
    path = tmp_path / "cal.toml"
    path.write_text("")
    with pytest.raises(CalibrationError, match="0 camera table"):
        Rig.load(path)


def test_a_pose_that_is_not_a_rotation_is_refused():
    K = np.array([[1000.0, 0, 500], [0, 1000.0, 500], [0, 0, 1]])
    with pytest.raises(CalibrationError, match="not orthonormal"):
        Camera.from_pose("c", (1000, 1000), K, np.diag([1.0, 2.0, 1.0]), np.zeros(3))
    with pytest.raises(CalibrationError, match="reflection"):
        Camera.from_pose("c", (1000, 1000), K, np.diag([1.0, 1.0, -1.0]), np.zeros(3))


def _marker(i, key, value):
    def edit(doc):
        doc["markers"][i][key] = value
    return edit


SCENE_CASES = [
    ("body_mm text", _marker(0, "body_mm", ["a", "b", "c"]), "marker 'box_root' body_mm"),
    ("body_mm two values", _marker(4, "body_mm", [1.0, 2.0]), "body_mm: expected 3 finite"),
    ("body_mm a number", _marker(4, "body_mm", 5), "body_mm: expected 3"),
    ("body_mm NaN", _marker(4, "body_mm", [math.nan, 0, 0]), "body_mm: expected 3 finite"),
    ("duplicate marker names", _marker(4, "name", "box_root"), "repeated: box_root"),
    ("station text", _marker(4, "station", "x"), "station: expected an integer >= 0"),
    ("station fractional", _marker(4, "station", 1.5), "station: expected an integer"),
    ("station negative", _marker(4, "station", -1), "station: expected an integer >= 0"),
    ("module text", _marker(4, "module", "m"), "module: expected an integer"),
    ("role unknown", _marker(4, "role", "wing"), "role: expected one of 'body'"),
    ("role a number", _marker(4, "role", 3), "role: expected one of"),
    ("name a number", _marker(4, "name", 7), "marker #4 name: expected a non-empty string"),
    ("F_B markers a string", lambda d: d["scene"].__setitem__("body_frame_markers", "box_root"),
     "body_frame_markers: expected a list"),
    ("F_B markers numbers", lambda d: d["scene"].__setitem__("body_frame_markers", [1, 2, 3]),
     r"body_frame_markers\[0\]"),
    ("markers a value", lambda d: d.__setitem__("markers", 5), "markers must be"),
    ("scene a value", lambda d: d.__setitem__("scene", 5), "scene must be the table"),
    ("no markers", lambda d: d.__setitem__("markers", []), r"no \[\[markers\]\]"),
]


@pytest.mark.parametrize("what, edit, match", SCENE_CASES, ids=[c[0] for c in SCENE_CASES])
def test_bad_scene_file_is_one_error_naming_file_marker_and_fix(tmp_path, what, edit, match):
    doc = default_layout().to_toml_dict()
    edit(doc)
    path = tmp_path / "scene.toml"
    path.write_text(tomli_w.dumps(doc))
    with pytest.raises(SceneError, match=match) as info:
        MarkerLayout.load(path)
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message and "scene.toml" in message


def test_a_scale_free_calibration_loads_with_a_warning_and_keeps_its_units(tmp_path):
    """irtrack-calibrate --no-wand writes units = "arbitrary (no wand)": it loads, warns,
    and is saved again with those units, not as mm."""
    doc = default_rig().to_toml_dict()
    doc["metadata"]["units"] = "arbitrary (no wand)"
    path = tmp_path / "cal.toml"
    path.write_text(tomli_w.dumps(doc))
    with pytest.warns(UserWarning, match="no scale"):
        rig = Rig.load(path)
    assert rig.to_toml_dict()["metadata"]["units"] == "arbitrary (no wand)"
