"""Marker-set files: exact round trips, one-line errors naming the fix, and the wing as a
marker set (its F_B from the set's rigid part)."""

import numpy as np
import pytest

from irtrack.body.bodyframe import Baseline, fit_indices, wing_marker_set
from irtrack.records.errors import SceneError
from irtrack.records.marker_set import MarkerSet, load_sets
from synthetic_data.bodies import make_sets
from synthetic_data.wing import default_layout


def test_round_trip_is_exact(tmp_path):
    """save -> load gives the same names, coordinates (bit for bit), tolerances, rigid flags
    and pivot."""
    s = MarkerSet("probe", ("tip", "a", "b", "c"), [[0.1, 0.2, 0.3], [40, 0, 0], [0, 33.3, 0],
                                                    [0, 0, 27.7]], [0.5, 1, 1, 2],
                  [False, True, True, True], [1.0, 2.0, 3.0])
    s.save(tmp_path / "probe.toml")
    t = MarkerSet.load(tmp_path / "probe.toml")
    assert t.names == s.names and t.name == "probe"
    assert np.array_equal(t.body_mm, s.body_mm) and np.array_equal(t.tolerance_mm, s.tolerance_mm)
    assert t.rigid.tolist() == [False, True, True, True] and t.pivot_mm.tolist() == [1, 2, 3]
    assert t.rigid_part().names == ("a", "b", "c")


@pytest.mark.parametrize("text, message", [
    ('[body]\nname = "x"\n', "markers must be"),
    ('[body]\nname = "x"\nunits = "m"\n[[markers]]\nname = "a"\nbody_mm = [0, 0, 0]\n',
     "units must be 'mm'"),
    ('[body]\nname = "x"\n' + "".join(f'[[markers]]\nname = "m{i}"\nbody_mm = [{i}, 0, 0]\n'
                                      for i in range(3)), "not on one line"),
    ('[body]\nname = "x"\n[[markers]]\nname = "a"\nbody_mm = [0, 0]\n', "body_mm"),
    ('[body]\nname = "x"\n[[markers]]\nname = "a"\nbody_mm = [0, 0, 0]\ntolerance_mm = -1\n',
     "tolerance_mm"),
    ('[body]\nname = "x"\n[[markers]]\nname = "a"\nbody_mm = [0, 0, 0]\nrigid = "yes"\n',
     "rigid: expected true or false"),
])
def test_bad_files_raise_scene_error_naming_the_fix(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match=message) as exc:
        MarkerSet.load(path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_a_folder_of_sets_loads_in_file_order_and_refuses_repeated_names(tmp_path):
    for s in make_sets(3, 1):
        s.save(tmp_path / f"{s.name}.toml")
    assert [s.name for s in load_sets(tmp_path)] == ["body_1", "body_2", "body_3"]
    make_sets(1, 2)[0].save(tmp_path / "copy.toml")
    with pytest.raises(SceneError, match="used by more than one file"):
        load_sets(tmp_path)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SceneError, match="holds no"):
        load_sets(tmp_path / "empty")


@pytest.mark.parametrize("fit", ["triad", "rigid"])
def test_the_wing_is_a_marker_set_whose_rigid_part_defines_f_b(fit):
    """The wing layout as a set: rigid = the markers F_B is fitted to (triad: the wing box),
    the morphing LEDs moving; the Baseline fits F_B to exactly those."""
    layout = default_layout()
    s = wing_marker_set(layout, fit)
    assert s.rigid_indices.tolist() == sorted(fit_indices(layout, fit).tolist())
    assert len(s) == 27 and s.names == layout.names
    if fit == "triad":
        assert s.rigid_part().names == ("box_root", "box_tip", "box_mid")
    assert np.array_equal(Baseline(layout, fit=fit).marker_set.rigid, s.rigid)
