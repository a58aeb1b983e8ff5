"""irtrack's own calibration of the rig (irtrack.closedloop.sim.self_calibration): rendered wand
frames -> detection -> calibration, a pure function of the seed, kept and reused; the ground
square labelled from blobs; the true rig and files as the other sources."""

import numpy as np
import pytest

from calibration.demo import compare_with_truth
from calibration.model import RigState
from irtrack.closedloop.sim import self_calibration as sc
from irtrack.records.errors import CalibrationError
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wand import ground_square_markers

SESSION = sc.WandSession(wand_frames=200, ground_frames=3)


@pytest.mark.slow
def test_own_calibration_is_the_same_bytes_every_time_and_reused(tmp_path):
    """Two folders, one seed: the same file name and bytes; the second call in a folder
    reads the file (made_s None) and gives the same rig; a damaged file is made again.
    200 wand frames: measured mean 3-D wand error 0.014 mm, mean reprojection 0.025 px,
    camera centres within 0.31 mm of the truth (after a similarity) and 1.16 mm in the
    ground square's world (goals 0.05 mm, 0.05 px, 1 mm, 2 mm; 1000 frames, the default:
    0.024 and 0.11 mm); another seed is another file."""
    rig = default_rig()
    cal_a, info_a = sc.own_calibration(rig, 3, session=SESSION, folder=tmp_path / "a")
    cal_b, info_b = sc.own_calibration(rig, 3, session=SESSION, folder=tmp_path / "b")
    path_a, path_b = (tmp_path / d / sc.calibration_path(rig, 3, session=SESSION).name
                      for d in "ab")
    assert info_a.path == str(path_a) and info_b.path == str(path_b)
    assert path_a.read_bytes() == path_b.read_bytes()
    assert info_a.source == "wand frames" and info_a.made_s > 0
    again, info_again = sc.own_calibration(rig, 3, session=SESSION, folder=tmp_path / "a")
    assert info_again.made_s is None and again.to_toml_dict() == cal_a.to_toml_dict()
    path_a.write_text("[cam_0\n")  # a damaged file is kept as .bak and made again
    _, info_mended = sc.own_calibration(rig, 3, session=SESSION, folder=tmp_path / "a")
    assert info_mended.made_s > 0 and path_a.read_bytes() == path_b.read_bytes()
    assert path_a.with_name(path_a.name + ".bak").read_text() == "[cam_0\n"
    assert 0 < info_a.mean_wand_error_mm < 0.05 and 0 < info_a.reprojection_mean_px < 0.05
    truth = compare_with_truth(cal_a.cameras, rig)
    assert truth["camera_center_error_mm_max"] < 1.0
    assert truth["world_center_error_mm_max"] < 2.0
    assert cal_a.metadata["world_frame"] == "ground square"
    assert sc.calibration_path(rig, 4, session=SESSION) != sc.calibration_path(
        rig, 3, session=SESSION)


@pytest.mark.medium
def test_ground_square_is_labelled_whatever_the_blob_order():
    """The square's blobs in a shuffled order in every camera, under the true cameras: every
    camera's labels (origin, +x, +y) come out right, also where two opposite cameras alone
    would accept a wrong pairing."""
    rig = default_rig()
    state = RigState.from_cameras(rig.cameras, np.zeros((1, 3, 3)))
    uv = rig.project(ground_square_markers())  # (n_cams, 3, 2)
    rng = np.random.default_rng(0)
    blobs = [{cam.name: uv[c][rng.permutation(3)] for c, cam in enumerate(rig)}
             for _ in range(2)]
    labelled = sc.ground_sightings(blobs, state)
    assert np.allclose(labelled.uv_px, np.broadcast_to(uv[:, None], labelled.uv_px.shape))


def test_the_other_sources_are_named(tmp_path):
    rig = default_rig()
    true, info = sc.scenario_calibration("true", rig, 0)
    assert true is rig and info.as_dict() == {"source": "true rig", "path": None,
                                              "mean_wand_error_mm": None,
                                              "reprojection_mean_px": None, "made_s": None}
    rig.replace_cameras(rig.cameras).save(tmp_path / "cal.toml")
    loaded, info = sc.scenario_calibration(str(tmp_path / "cal.toml"), rig, 0)
    assert info.source == "file" and info.path == str(tmp_path / "cal.toml")
    assert loaded.names == rig.names
    with pytest.raises(CalibrationError, match="missing.toml does not exist"):
        sc.scenario_calibration(str(tmp_path / "missing.toml"), rig, 0)
