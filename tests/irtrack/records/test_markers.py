"""scene.toml validation: errors name the problem."""

import pytest

from irtrack.records.errors import SceneError
from irtrack.records.markers import MarkerLayout
from synthetic_data.wing import default_layout


def test_scene_without_body_frame_markers_is_refused(tmp_path):
    doc = default_layout().to_toml_dict()
    del doc["scene"]["body_frame_markers"]
    with pytest.raises(SceneError, match="body_frame_markers"):
        MarkerLayout.from_toml_dict(doc)


def test_body_frame_marker_not_in_list_is_named():
    doc = default_layout().to_toml_dict()
    doc["scene"]["body_frame_markers"] = ["box_root", "box_tip", "box_typo"]
    with pytest.raises(SceneError, match="box_typo"):
        MarkerLayout.from_toml_dict(doc)


def test_typo_key_is_named():
    doc = default_layout().to_toml_dict()
    doc["markers"][3]["rol"] = "fixed"
    with pytest.raises(SceneError, match="rol"):
        MarkerLayout.from_toml_dict(doc)


def test_collinear_triad_is_refused():
    doc = default_layout().to_toml_dict()
    for i, x in enumerate((0.0, 100.0, 250.0)):
        doc["markers"][i]["body_mm"] = [x, 0.0, 0.0]
    with pytest.raises(SceneError, match="collinear"):
        MarkerLayout.from_toml_dict(doc)
