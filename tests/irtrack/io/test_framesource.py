"""Dataset folders (irtrack.io.framesource): reading, corrupt files, detection CSV."""

import math
import warnings

import cv2
import numpy as np
import pytest
from scipy.special import erf

from irtrack.io.framesource import (
    CSV_COLUMNS,
    DetectionRun,
    FrameSource,
    UnreadableFrameWarning,
    detect_folder,
    read_detections_csv,
    read_png,
    write_detections_csv,
)
from irtrack.records.detections import Detections
from irtrack.records.errors import FrameError


def blob_frame(uv, shape=(96, 128), seed=0, dtype=np.uint8, scale=1.0):
    rng = np.random.default_rng(seed)
    h, w = shape
    k = 1.0 / (math.sqrt(2.0) * 1.5)
    cols, rows = np.arange(w), np.arange(h)
    signal = np.zeros(shape)
    for u, v in uv:
        gx = 0.5 * (erf((cols + 0.5 - u) * k) - erf((cols - 0.5 - u) * k))
        gy = 0.5 * (erf((rows + 0.5 - v) * k) - erf((rows - 0.5 - v) * k))
        signal += 180.0 * 2 * math.pi * 1.5**2 * np.outer(gy, gx)
    img = (8.0 + signal + 2.0 * rng.standard_normal(shape)) * scale
    return np.clip(np.rint(img), 0, np.iinfo(dtype).max).astype(dtype)


@pytest.fixture
def dataset(tmp_path):
    """cam0 and cam1, frames 0-2 (cam1 lacks frame 2), one LED per image, plus noise."""
    truth = {}
    for c, cam in enumerate(["cam0", "cam1"]):
        (tmp_path / cam).mkdir()
        for f in range(3 if c == 0 else 2):
            uv = np.array([[30.0 + 10 * f + 0.3 * c, 40.5 + c]])
            truth[(f, cam)] = uv
            cv2.imwrite(str(tmp_path / cam / f"{f:06d}.png"), blob_frame(uv, seed=f + 10 * c))
    (tmp_path / "truth_blobs.csv").write_text("frame,camera\n")
    (tmp_path / "notes").mkdir()
    (tmp_path / "cam0" / "readme.txt").write_text("not a frame")
    return tmp_path, truth


def test_folder_layout_and_reading(dataset):
    path, truth = dataset
    src = FrameSource(path)
    assert src.cameras == ["cam0", "cam1"] and src.frames == [0, 1, 2] and len(src) == 3
    img = src.read(1, "cam1")
    assert img.dtype == np.uint8 and img.shape == (96, 128)
    np.testing.assert_array_equal(img, cv2.imread(str(path / "cam1" / "000001.png"),
                                                  cv2.IMREAD_UNCHANGED))
    sets = list(src)
    assert [f for f, _ in sets] == [0, 1, 2]
    assert sorted(sets[2][1]) == ["cam0"]  # cam1 has no frame 2
    with pytest.raises(FrameError, match="no frame 2"):
        src.read(2, "cam1")
    with pytest.raises(FrameError, match="no camera 'cam9'"):
        src.read(0, "cam9")


def test_sixteen_bit_and_colour_pngs(tmp_path):
    (tmp_path / "c").mkdir()
    (tmp_path / "d").mkdir()
    img16 = blob_frame([(50.0, 50.0)], dtype=np.uint16, scale=16.0)
    cv2.imwrite(str(tmp_path / "c" / "0.png"), img16)
    colour = np.dstack([blob_frame([(20.0, 20.0)])] * 3)
    cv2.imwrite(str(tmp_path / "d" / "0.png"), colour)
    src = FrameSource(tmp_path)
    np.testing.assert_array_equal(src.read(0, "c"), img16)
    grey = src.read(0, "d")
    assert grey.ndim == 2 and grey.dtype == np.uint8


def test_missing_and_empty_folders(tmp_path):
    with pytest.raises(FrameError, match="no such folder"):
        FrameSource(tmp_path / "nope")
    (tmp_path / "cam0").mkdir()
    with pytest.raises(FrameError, match="no camera folders"):
        FrameSource(tmp_path)


def test_corrupt_png_error_names_the_file_and_iteration_counts_it(dataset):
    path, _ = dataset
    bad = path / "cam0" / "000001.png"
    bad.write_bytes(bad.read_bytes()[:60])  # truncated
    empty = path / "cam1" / "000000.png"
    empty.write_bytes(b"")
    with pytest.raises(FrameError, match="000001.png: not a decodable PNG"):
        read_png(bad)
    with pytest.raises(FrameError, match="000000.png: empty file"):
        read_png(empty)
    src = FrameSource(path)
    with pytest.warns(UnreadableFrameWarning) as caught:
        sets = dict(iter(src))
    assert len(caught) == 1 and "1 so far" in str(caught[0].message)  # then the 10th, ...
    assert sorted(sets[1]) == ["cam1"] and sorted(sets[0]) == ["cam0"]
    assert src.unreadable == [empty, bad]
    with pytest.raises(FrameError, match="000001.png"):
        src.read_set(1, skip_unreadable=False)


def test_detect_folder_skips_bad_images_and_goes_on(dataset):
    """A corrupt PNG and an all-white frame are skipped with counted warnings; the
    other images' LEDs are found within 0.1 px."""
    path, truth = dataset
    (path / "cam0" / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    cv2.imwrite(str(path / "cam1" / "000001.png"), np.full((96, 128), 255, np.uint8))
    run = DetectionRun()
    with pytest.warns(UnreadableFrameWarning) as caught:
        rows = list(detect_folder(path, run=run))
    assert len(caught) == 1 and len(run.skipped) == 2  # the first skip is warned about
    assert run.n_frames == 3 and run.n_images == 3
    assert any("over-exposed" in r and "cam1" in p for p, r in run.skipped)
    assert any("000001.png" in str(w.message) for w in caught)
    for frame, det in rows:
        d = np.linalg.norm(det.uv_px - truth[(frame, det.camera)], axis=1)
        assert len(det) == 1 and d[0] < 0.1
    assert run.n_blobs == 3
    text = run.brightness_text()
    assert "cam0: 2 blobs in 2 frames, 0 saturated, 0 merged -> ok" in text
    assert "cam1: 1 blobs in 1 frames" in text


def test_detection_csv_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    rows = []
    for frame in (0, 7):
        for cam in ("cam0", "cam1"):
            n = int(rng.integers(0, 4))
            rows.append((frame, Detections(cam, rng.uniform(0, 2048, (n, 2)),
                                           rng.uniform(5, 50, n).round(1),
                                           rng.uniform(20, 250, n).round(2),
                                           rng.uniform(0.5, 1, n).round(4),
                                           rng.integers(0, 16, n).astype(np.uint8))))
    out = tmp_path / "sub" / "det.csv"
    n_written = write_detections_csv(out, rows)
    assert n_written == sum(len(d) for _, d in rows)
    header = out.read_text().splitlines()[0].split(",")
    assert tuple(header) == CSV_COLUMNS
    back = read_detections_csv(out)
    for frame, det in rows:
        if len(det) == 0:
            assert (frame, det.camera) not in back
            continue
        got = back[(frame, det.camera)]
        np.testing.assert_allclose(got.uv_px, det.uv_px, atol=5e-7)
        np.testing.assert_array_equal(got.flags, det.flags)
        np.testing.assert_allclose(got.area_px, det.area_px)
        np.testing.assert_allclose(got.peak, det.peak)
        np.testing.assert_allclose(got.roundness, det.roundness)
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,camera,u_px\n1,cam0,3\n")
    with pytest.raises(FrameError, match="expected columns"):
        read_detections_csv(bad)
    bad.write_text(",".join(CSV_COLUMNS) + "\n1,cam0,x,2,3,4,0,1\n")
    with pytest.raises(FrameError, match="bad.csv:2"):
        read_detections_csv(bad)


def test_no_warning_on_a_clean_folder(dataset):
    path, _ = dataset
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rows = list(detect_folder(FrameSource(path)))
    assert len(rows) == 5
