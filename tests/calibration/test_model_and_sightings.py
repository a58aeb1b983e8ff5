"""Projection/Jacobian of the BA model, triangulation, wand identification, CSV input."""

import numpy as np
import pytest

from calibration.model import N_CAMERA_PARAMETERS, RigState, apply_step, project
from calibration.sighting_points import robust_triangulate_sightings, triangulate_sightings
from calibration.sightings import (
    Sightings,
    identify_wand,
    parse_wand,
    read_sightings_csv,
    wand_sightings,
    write_sightings_csv,
)
from irtrack.records.errors import CalibrationError
from synthetic_data.smartx_rig import default_rig

RNG = np.random.default_rng(5)


def _state():
    rig = default_rig()
    return rig, RigState.from_cameras(list(rig), np.zeros((1, 1, 3)))


def test_project_matches_camera_project():
    """The BA projection equals Camera.project (cv2-exact) to 1e-9 px (measured ~1e-12)."""
    rig, state = _state()
    X = RNG.normal(0, 400, (200, 3)) + [0, 0, -15]
    cam = np.repeat(np.arange(len(rig)), 40)
    uv = project(state, cam, X)
    expected = np.stack([rig[c].project(X[i]) for i, c in enumerate(cam)])
    assert np.max(np.abs(uv - expected)) < 1e-9
    rebuilt = state.cameras
    assert np.allclose(rebuilt[2].project(X), rig[2].project(X), atol=1e-9)


def test_jacobians_match_central_differences():
    """Analytic d uv / d (camera step, point) vs central differences: agree to 1e-5
    relative (measured ~3e-10 of the column scale)."""
    _, state = _state()
    state = apply_step(state, np.tile([0, 0, 0, 0, 0, 0, 0, 0, 0, 0.01, 0.003, 0.001, -0.002],
                                      (5, 1)),
                       np.zeros((1, 1, 3)))
    X = RNG.normal(0, 300, (60, 3))
    cam = RNG.integers(0, 5, 60)
    _, J_cam, J_point = project(state, cam, X, jacobians=True)
    zero_points = np.zeros((1, 1, 3))
    for k in range(N_CAMERA_PARAMETERS):
        h = 1e-6
        d = np.zeros((5, N_CAMERA_PARAMETERS))
        d[:, k] = h
        num = (project(apply_step(state, d, zero_points), cam, X)
               - project(apply_step(state, -d, zero_points), cam, X)) / (2 * h)
        assert np.max(np.abs(num - J_cam[:, :, k])) < 1e-5 * max(1.0, np.abs(num).max()), k
    for j in range(3):
        step = np.zeros(3)
        step[j] = 1e-5
        num = (project(state, cam, X + step) - project(state, cam, X - step)) / 2e-5
        assert np.max(np.abs(num - J_point[:, :, j])) < 1e-6


def test_triangulation_and_robust_triangulation():
    """Noise-free views triangulate to 1e-6 mm; with one view moved 40 px the robust
    version still lands within 1e-6 mm while the plain one is pulled off (> 0.5 mm)."""
    rig, state = _state()
    X = RNG.normal(0, 300, (50, 3))
    uv = rig.project(X)
    assert np.max(np.abs(triangulate_sightings(state, uv) - X)) < 1e-6
    bad = uv.copy()
    bad[1] += 40.0
    assert np.min(np.linalg.norm(triangulate_sightings(state, bad) - X, axis=1)) > 0.5
    assert np.max(np.abs(robust_triangulate_sightings(state, bad, 2.0) - X)) < 1e-6


def test_identify_wand_orders_leds_and_rejects_non_wands():
    wand = np.array([[100.0, 100.0], [100.0 + 0.332 * 300, 100.0], [400.0, 100.0]])
    shuffled = wand[[2, 0, 1]]
    assert np.allclose(identify_wand(shuffled, (0, 166, 500)), wand)
    turned = np.array([[400.0, 100.0], [400.0 - 0.332 * 300, 100.0], [100.0, 100.0]])
    assert np.allclose(identify_wand(turned[[1, 2, 0]], (0, 166, 500)), turned)
    assert identify_wand(wand[:2], (0, 166, 500)) is None  # missing blob
    assert identify_wand(np.vstack([wand, [[5.0, 5.0]]]), (0, 166, 500)) is None  # extra
    bent = wand.copy()
    bent[1, 1] += 30.0
    assert identify_wand(bent, (0, 166, 500)) is None  # not collinear
    assert identify_wand(wand, (0, 100, 500)) is None  # other spacing ratio (0.2)


def test_wrong_wand_says_no_frame_matches():
    blobs = [{"a": np.array([[0.0, 0.0], [33.2, 0.0], [100.0, 0.0]]),
              "b": np.array([[0.0, 5.0], [33.2, 5.0], [100.0, 5.0]])}] * 3
    s = wand_sightings(blobs, ["a", "b"], (0, 166, 500))
    assert s.seen.all()
    with pytest.raises(CalibrationError, match="no frame matches the wand.*check --wand"):
        wand_sightings(blobs, ["a", "b"], (0, 400, 500))


@pytest.mark.parametrize("text", ["0,250,500", "0,166", "a,b,c", "500,166,0"])
def test_parse_wand_rejects_bad_offsets(text):
    with pytest.raises(CalibrationError, match="wand"):
        parse_wand(text)


def test_csv_round_trip_and_garbage_rows(tmp_path, caplog):
    """Labelled CSV round trip is exact; NaN / text rows are dropped and counted."""
    uv = RNG.uniform(0, 700, (2, 4, 3, 2))
    uv[1, 2, 1] = np.nan
    s = Sightings(("cam0", "cam1"), uv, np.arange(10, 14), (0.0, 166.0, 500.0))
    path = tmp_path / "s.csv"
    write_sightings_csv(path, s)
    back = read_sightings_csv(path, (0, 166, 500))
    assert back.camera_names == s.camera_names
    assert np.array_equal(back.frame_ids, s.frame_ids)
    assert np.array_equal(np.isnan(back.uv_px), np.isnan(uv))
    assert np.allclose(back.uv_px[np.isfinite(uv)], uv[np.isfinite(uv)], rtol=0, atol=0)
    with open(path, "a") as f:
        f.write("99,cam0,nan,3.0,0\n99,cam1,abc,3.0,0\n,cam0,1,2,0\n100,cam0,1,2,-1\n")
    with caplog.at_level("WARNING"):
        back = read_sightings_csv(path, (0, 166, 500))
    assert back.rejected["csv_rows"] == 4
    assert "rejected 4 row(s)" in caplog.text
    assert back.n_frames == 4


def test_csv_errors_name_the_problem(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("frame,cam,u,v\n1,a,2,3\n")
    with pytest.raises(CalibrationError, match="missing column.*camera"):
        read_sightings_csv(p)
    p.write_text("frame,camera,u_px,v_px\n1,a,nan,3\n")
    with pytest.raises(CalibrationError, match="no usable row.*1 rejected"):
        read_sightings_csv(p)
    with pytest.raises(CalibrationError, match="cannot read"):
        read_sightings_csv(tmp_path / "missing.csv")


def test_detections_csv_flags_drop_edge_and_merged_blobs(tmp_path):
    """irtrack-track's detections CSV: blobs flagged edge (4) or merged (2) are dropped,
    so that camera's frame shows 2 blobs and is rejected; saturated (1) blobs stay."""
    p = tmp_path / "d.csv"
    rows = ["frame,camera,u_px,v_px,area_px,peak,flags,roundness"]
    for cam, flags in (("cam0", (0, 0, 0)), ("cam1", (0, 4, 0)), ("cam2", (1, 0, 2))):
        for k, x in enumerate((100.0, 133.2, 200.0)):
            rows.append(f"0,{cam},{x},50.0,9,80,{flags[k]},1.0")
    p.write_text("\n".join(rows) + "\n")
    s = read_sightings_csv(p, (0, 166, 500))
    assert s.rejected["csv_rows_edge_or_merged"] == 2
    assert s.seen[0].all() and not s.seen[1].any() and not s.seen[2].any()
    assert s.rejected["camera_frames_wrong_blob_count"] == {"cam0": 0, "cam1": 1, "cam2": 1}
