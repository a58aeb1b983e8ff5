"""The opencv, folder and fake backends, the rig file, and refused settings."""

import csv

import cv2
import numpy as np
import pytest

from irtrack.cameras.backend import CameraSettings, SettingRefused, camera_class
from irtrack.cameras.rig_file import RigFile
from irtrack.cli.track import main as track_main
from irtrack.io.framesource import FrameSource
from irtrack.records.errors import ConfigError

CAMS = [f"cam{i}" for i in range(5)]


def write_rig(path, cameras: dict, **rig):
    """A cameras.toml of {name: {key: value}} tables."""
    import tomli_w

    path.write_bytes(tomli_w.dumps({"rig": rig, "cameras": cameras}).encode())
    return path


@pytest.fixture(scope="module")
def videos(camera_dataset, tmp_path_factory):
    """One FFV1 video (.mkv) per dataset camera, written by cv2.VideoWriter from its PNGs."""
    out = tmp_path_factory.mktemp("ffv1")
    source = FrameSource(camera_dataset)
    for cam in CAMS:
        w, h = source.image_size_px(cam)
        writer = cv2.VideoWriter(str(out / f"{cam}.mkv"), cv2.VideoWriter_fourcc(*"FFV1"),
                                 250.0, (w, h), isColor=False)
        assert writer.isOpened()
        for f in source.frames:
            writer.write(source.read(f, cam))
        writer.release()
    return out


def markers(path):
    with open(path, newline="") as f:
        return {(r["frame"], r["marker"]): np.array([float(r[k] or "nan") for k in
                                                     ("x_mm", "y_mm", "z_mm")])
                for r in csv.DictReader(f)}


@pytest.mark.slow
def test_ffv1_video_gives_the_frames_and_markers(camera_dataset, videos, tmp_path):
    """A lossless FFV1 video of each camera, read by the opencv backend: every frame equals
    its PNG, and irtrack-track --rig over the five videos writes the markers of --frames
    (max difference 0 mm; tolerance 1e-6) with 0 drops."""
    cam = camera_class("opencv")("cam0", str(videos / "cam0.mkv"))
    cam.open()
    cam.configure(CameraSettings(trigger="software"))
    cam.start()
    source = FrameSource(camera_dataset)
    for f in source.frames:
        cam.trigger()
        g = cam.grab()
        assert g.counter == f and np.array_equal(g.image, source.read(f, "cam0"))
        assert g.camera_time_ns == pytest.approx(f * 4e6, abs=1e3)  # the file's 250 Hz
    cam.trigger()
    assert cam.grab() is None and cam.finished
    cam.close()
    rig = write_rig(tmp_path / "cameras.toml",
                    {c: {"backend": "opencv", "path": str(videos / f"{c}.mkv"),
                         "trigger": "software"} for c in CAMS}, frame_rate_hz=250.0)
    common = ["--calibration", str(camera_dataset / "calibration.toml"), "--scene",
              str(camera_dataset / "scene.toml"), "--quiet"]
    assert track_main(["--frames", str(camera_dataset), "--out", str(tmp_path / "off.csv"),
                       *common]) == 0
    assert track_main(["--rig", str(rig), "--out", str(tmp_path / "live.csv"), "--json",
                       str(tmp_path / "live.json"), *common]) == 0
    off, live = markers(tmp_path / "off.csv"), markers(tmp_path / "live.csv")
    assert off.keys() == live.keys()
    assert max(np.nanmax(np.abs(off[k] - live[k])) for k in off) <= 1e-6
    import json

    doc = json.loads((tmp_path / "live.json").read_text())
    assert doc["drops"] == dict.fromkeys(CAMS, 0)
    assert all(doc["live_cameras"][c]["frames"] == len(source.frames) for c in CAMS)


@pytest.mark.medium
def test_refused_settings_are_named(videos, camera_dataset):
    """A setting the device does not take raises SettingRefused naming it."""
    cam = camera_class("opencv")("cam0", str(videos / "cam0.mkv"))
    cam.open()
    with pytest.raises(SettingRefused, match="exposure_us"):
        cam.configure(CameraSettings(exposure_us=500.0))
    with pytest.raises(SettingRefused, match="pixel_format"):
        cam.configure(CameraSettings(pixel_format="Mono12"))
    cam.close()
    folder = camera_class("folder")("cam0", str(camera_dataset / "cam0"))
    folder.open()
    with pytest.raises(SettingRefused, match="gain_db"):
        folder.configure(CameraSettings(gain_db=3.0))
    with pytest.raises(SettingRefused, match="trigger"):
        folder.configure(CameraSettings(trigger="line1"))
    fake = camera_class("fake")("cam0", str(camera_dataset / "cam0"))
    fake.open()
    with pytest.raises(SettingRefused, match="jitter_ms"):
        fake.configure(CameraSettings(extra={"jitter_ms": 1.0}))


@pytest.mark.medium
def test_folder_backend_plays_at_its_rate(camera_dataset):
    """Free run at 100 Hz: 12 frames, counters 0..11, exposures the dataset's frame
    numbers, camera times 10 ms apart, host receive times increasing (their spacing is the
    host's, not asserted)."""
    cam = camera_class("folder")("cam2", str(camera_dataset / "cam2"))
    cam.open()
    cam.configure(CameraSettings(frame_rate_hz=100.0))
    cam.start()
    grabs = []
    while (g := cam.grab()) is not None:
        grabs.append(g)
    assert cam.finished and [g.counter for g in grabs] == list(range(12))
    assert [g.exposure for g in grabs] == FrameSource(camera_dataset).frames
    assert np.allclose(np.diff([g.camera_time_ns for g in grabs]), 1e7)
    assert (np.diff([g.host_time_s for g in grabs]) > 0).all()


@pytest.mark.parametrize("table, words", [
    ({"backend": "nope", "serial": "1"}, "backend"),
    ({"backend": "pylon"}, "exactly one of serial"),
    ({"backend": "pylon", "serial": "1", "exposure": 3}, "unknown key"),
    ({"backend": "pylon", "serial": "1", "pixel_format": "Mono9"}, "pixel_format"),
    ({"backend": "pylon", "serial": "1", "trigger": "line9"}, "trigger"),
])
def test_rig_file_refuses_bad_keys(tmp_path, table, words):
    """A bad rig-file key or value is a ConfigError naming it and the file."""
    path = write_rig(tmp_path / "cameras.toml", {"cam0": table})
    with pytest.raises(ConfigError, match=words) as err:
        RigFile.load(path)
    assert str(path) in str(err.value)


def test_rig_file_round_trip(tmp_path):
    """save then load gives the same cameras and settings."""
    path = write_rig(tmp_path / "a.toml", {"cam0": {
        "backend": "pylon", "serial": "0815-0000", "trigger": "line1", "roi": [8, 0, 640, 480],
        "exposure_us": 800.0, "gain_db": 2.0, "pixel_format": "Mono12", "ptp": True}},
        frame_rate_hz=200.0, sync="timestamp")
    rig = RigFile.load(path)
    rig.save(tmp_path / "b.toml")
    again = RigFile.load(tmp_path / "b.toml")
    assert again.cameras == rig.cameras and again.sync == "timestamp"
    assert again.cameras[0].settings.roi == (8, 0, 640, 480)


def test_missing_pypylon_names_the_extra(monkeypatch):
    """Without pypylon the pylon backend says which extra to install (one line)."""
    import builtins

    real = builtins.__import__

    def no_pypylon(name, *a, **k):
        if name.startswith("pypylon"):
            raise ImportError("No module named 'pypylon'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pypylon)
    from irtrack.cameras.backend import BackendMissing, list_devices

    with pytest.raises(BackendMissing, match=r"pip install 'irtrack\[pylon\]'"):
        list_devices("pylon")


@pytest.mark.medium
def test_refused_realtime_priority_is_one_note_and_the_run_goes_on(camera_dataset, tmp_path,
                                                                   monkeypatch):
    """Asked for realtime grab threads where SCHED_FIFO is refused (EPERM, as without
    CAP_SYS_NICE): a note naming the refusal, and every frame still grabbed."""
    import errno
    import os

    from irtrack.cameras.live import LiveRig

    def refuse(*_):
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    rig = RigFile.load(write_rig(tmp_path / "cameras.toml", {c: {
        "backend": "folder", "path": str(camera_dataset / c), "trigger": "software"}
        for c in ("cam0", "cam1")}, frame_rate_hz=100.0))
    with LiveRig(rig, priority="realtime") as live:
        sets = list(live.frame_sets())
    assert len(sets) == 12 and not any(fs.missing for fs in sets)
    assert "realtime priority refused (Operation not permitted)" in live.priority_note


def test_the_mailbox_wakes_the_reader_once_per_frame_set():
    """Three cameras: the reader is woken by the frame that completes the set (every camera
    it waits for has one waiting), not by each frame; a camera with two frames waiting
    (another one silent) wakes it too, and an ending grab thread does."""
    from irtrack.cameras.backend import Grab
    from irtrack.cameras.live import Mailbox

    box = Mailbox(["a", "b", "c"], 4)
    woken = []
    box.cond.notify = lambda n=1: woken.append(n)
    box.cond.notify_all = lambda: woken.append("all")

    def grab(k):
        return Grab(np.zeros((2, 2), np.uint8), k, None, float(k), None)

    box.put([("a", grab(0))])
    box.put([("b", grab(0))])
    assert woken == []
    box.put([("c", grab(0))])
    assert woken == [1]
    assert [box.get(0.0)[0] for _ in range(3)] == ["a", "b", "c"]
    box.put([("a", grab(1))])
    box.put([("b", grab(1))])
    box.put([("a", grab(2))])  # c is silent: a's second frame wakes the reader
    assert woken == [1, 1]
    box.wake()
    assert woken == [1, 1, "all"]
    while box.get(0.0) is not None:
        pass
    box.put([("a", grab(3))])
    assert box.get(0.0)[0] == "a"  # the set's frame of a taken: the reader waits for b, c
    assert box.get(0.0, ["b", "c"]) is None
    box.put([("b", grab(3))])
    assert woken == [1, 1, "all"]
    box.put([("c", grab(3))])  # a's queue is empty, but a is not waited for
    assert woken == [1, 1, "all", 1]
