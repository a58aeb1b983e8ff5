"""Five pylon emulated cameras (PYLON_CAMEMU=5) play a dataset: list, rig --emulate, record,
track --rig; and Ctrl-C during a recording keeps what was recorded. The commands run as
processes, so that PYLON_CAMEMU is set before the pylon runtime starts."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from irtrack.io.framesource import FrameSource

try:
    import pypylon.pylon  # noqa: F401

    WHY = None
except ImportError as exc:
    WHY = f"pypylon does not import here ({exc}); pip install 'irtrack[pylon]'"

needs_pylon = pytest.mark.skipif(WHY is not None, reason=WHY or "")
ENV = {**os.environ, "PYLON_CAMEMU": "5"}


def run(*args, module="irtrack.cli.cameras", timeout=600):
    p = subprocess.run([sys.executable, "-m", module, *map(str, args)], env=ENV,
                       capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr
    return p.stdout


@needs_pylon
@pytest.mark.slow
def test_emulated_cameras_record_and_track_like_the_folder(camera_dataset, tmp_path):
    """list --json shows 5 '0815-' cameras; the recording of 12 sets equals the dataset
    pixel for pixel with 0 drops and a timing row per frame; irtrack-track --rig writes the
    markers CSV of --frames byte for byte."""
    devices = json.loads(run("list", "--json"))["devices"]
    assert sum(d["serial"].startswith("0815-") for d in devices) == 5
    rig = tmp_path / "cameras.toml"
    run("rig", "--emulate", camera_dataset, "--out", rig)
    run("record", "--rig", rig, "--frames", 12, "--out", tmp_path / "R", "--json",
        tmp_path / "rec.json", "--quiet")
    a, b = FrameSource(camera_dataset), FrameSource(tmp_path / "R")
    assert a.cameras == b.cameras and a.frames == b.frames
    assert all(np.array_equal(a.read(f, c), b.read(f, c)) for f in a.frames for c in a.cameras)
    rec = json.loads((tmp_path / "rec.json").read_text())
    assert rec["sets"] == 12 and all(r["drops"] == 0 for r in rec["cameras"].values())
    with open(tmp_path / "R" / "timing.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 60 and {int(r["counter"]) for r in rows} == set(range(12))
    common = ["--calibration", camera_dataset / "calibration.toml", "--scene",
              camera_dataset / "scene.toml", "--quiet"]
    run("--frames", camera_dataset, "--out", tmp_path / "off.csv", *common,
        module="irtrack.cli.track")
    run("--rig", rig, "--frames-max", 12, "--out", tmp_path / "live.csv", *common,
        module="irtrack.cli.track")
    assert (tmp_path / "off.csv").read_bytes() == (tmp_path / "live.csv").read_bytes()


@pytest.mark.medium
def test_ctrl_c_keeps_what_was_recorded(camera_dataset, tmp_path):
    """A recording interrupted by SIGINT exits 130 and leaves a dataset folder of the sets
    recorded so far (at least 1, fewer than asked), readable by FrameSource."""
    rig = tmp_path / "cameras.toml"
    rig.write_text("[rig]\nframe_rate_hz = 4.0\n" + "".join(
        f'[cameras.{c}]\nbackend = "folder"\npath = "{camera_dataset / c}"\n'
        for c in ("cam0", "cam1")))
    p = subprocess.Popen([sys.executable, "-m", "irtrack.cli.cameras", "record", "--rig",
                          str(rig), "--frames", "12", "--out", str(tmp_path / "R"), "--quiet"],
                         stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline and not all(any(tmp_path.glob(f".R.partial-*/{c}/*.png"))
                                             for c in ("cam0", "cam1")):
        time.sleep(0.1)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "kept the" in err
    source = FrameSource(tmp_path / "R")
    assert source.cameras == ["cam0", "cam1"] and 1 <= len(source.frames) < 12


@needs_pylon
@pytest.mark.medium
def test_emulated_cameras_record_with_a_grab_thread(camera_dataset, tmp_path):
    """rig --emulate writes acquisition = "auto" (five cameras on software trigger: the
    reader grabs, as in the test above); with acquisition = "threads" one grab thread takes
    the five in turn: 6 sets recorded equal the dataset pixel for pixel, 0 drops."""
    import dataclasses

    from irtrack.cameras.rig_file import RigFile

    rig = tmp_path / "cameras.toml"
    run("rig", "--emulate", camera_dataset, "--out", rig)
    assert RigFile.load(rig).acquisition_mode == "reader"
    dataclasses.replace(RigFile.load(rig), acquisition="threads").save(rig)
    run("record", "--rig", rig, "--frames", 6, "--out", tmp_path / "R", "--json",
        tmp_path / "rec.json", "--quiet")
    a, b = FrameSource(camera_dataset), FrameSource(tmp_path / "R")
    assert b.cameras == a.cameras and b.frames == a.frames[:6]
    assert all(np.array_equal(a.read(f, c), b.read(f, c)) for f in b.frames for c in a.cameras)
    rec = json.loads((tmp_path / "rec.json").read_text())
    assert rec["sets"] == 6 and all(r["drops"] == 0 for r in rec["cameras"].values())
