"""Camera nodes on loopback: two node processes give the markers of one process; a lost
and a reordered datagram are counted."""

import json
import socket
import subprocess
import sys
import threading

import pytest

from irtrack.cameras.backend import Grab
from irtrack.cameras.nodes import HEADER, MAGIC, decode, encode
from irtrack.detect.full_frame import detect_image
from irtrack.io.export import write_markers_csv
from irtrack.io.framesource import FrameSource
from irtrack.pipeline.tracker import Tracker
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig

CAMS = [f"cam{i}" for i in range(5)]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def folder_rig(dataset, path):
    path.write_text("[rig]\nframe_rate_hz = 250.0\n" + "".join(
        f'[cameras.{c}]\nbackend = "folder"\npath = "{dataset / c}"\ntrigger = "software"\n'
        for c in CAMS))
    return path


def receiver(dataset, tmp_path, port, name):
    return subprocess.Popen(
        [sys.executable, "-m", "irtrack.cli.track", "--nodes", str(port), "--calibration",
         str(dataset / "calibration.toml"), "--scene", str(dataset / "scene.toml"), "--out",
         str(tmp_path / f"{name}.csv"), "--json", str(tmp_path / f"{name}.json"), "--quiet",
         "--nodes-wait-s", "60"],  # nodes on software trigger each run at their own pace
        stderr=subprocess.PIPE, text=True)


def node(rig, cameras, port):
    return subprocess.Popen([sys.executable, "-m", "irtrack.cli.cameras", "node", "--rig",
                             str(rig), "--camera", cameras, "--to", f"127.0.0.1:{port}"],
                            stderr=subprocess.PIPE, text=True)


def wait_bound(port):
    """Until the receiver listens (its bind makes ours fail)."""
    import time

    for _ in range(600):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("0.0.0.0", port))
            except OSError:
                return
        time.sleep(0.05)
    raise AssertionError("the receiver did not start")


def test_message_round_trip():
    """encode -> decode keeps every field bit for bit (version 1, 41 bytes per blob)."""
    from irtrack.records.detections import Detections

    det = Detections("cam3", [[1.25, 2.5], [1023.123456789, 7.0]], [3.0, 4.0], [50.5, 60.25],
                     [0.9, 1.0], [0, 2])
    msg = decode(encode("cam3", 7, Grab(None, 42, 123456789, 1.5), det, (1024, 768)))
    assert (msg.camera, msg.seq, msg.counter, msg.camera_time_ns, msg.size_px) == (
        "cam3", 7, 42, 123456789, (1024, 768))
    assert (msg.detections.uv_px == det.uv_px).all() and (msg.detections.flags == det.flags).all()
    assert HEADER.size + 2 * 41 == len(encode("cam3", 7, Grab(None, 42, None, 1.5), det))
    assert encode("c", 0, Grab(None, 0, None, 0.0), None)[:4] == MAGIC


@pytest.mark.slow
def test_two_nodes_give_the_markers_of_one_process(camera_dataset, tmp_path):
    """Nodes for cam0-2 and cam3-4 (processes) send to irtrack-track --nodes: its markers CSV
    equals, byte for byte, the tracker fed the same detections in one process; 0 drops."""
    rig = folder_rig(camera_dataset, tmp_path / "cameras.toml")
    port = free_port()
    rx = receiver(camera_dataset, tmp_path, port, "nodes")
    wait_bound(port)
    nodes = [node(rig, "cam0,cam1,cam2", port), node(rig, "cam3,cam4", port)]
    for n in nodes:
        assert n.wait(timeout=300) == 0, n.stderr.read()
    assert rx.wait(timeout=300) == 0, rx.stderr.read()
    source = FrameSource(camera_dataset)
    tracker = Tracker(Rig.load(camera_dataset / "calibration.toml"),
                      layout := MarkerLayout.load(camera_dataset / "scene.toml"))
    results = [tracker.process({c: detect_image(source.read(f, c), c) for c in CAMS}, f / 250)
               for f in source.frames]
    write_markers_csv(tmp_path / "one.csv", results, layout)
    assert (tmp_path / "one.csv").read_bytes() == (tmp_path / "nodes.csv").read_bytes()
    doc = json.loads((tmp_path / "nodes.json").read_text())
    assert doc["drops"] == dict.fromkeys(CAMS, 0) and doc["frames"] == 12


@pytest.mark.slow
def test_lost_and_reordered_datagrams_are_counted(camera_dataset, tmp_path):
    """A relay between one node and the tracker drops the 8th datagram and swaps the 20th
    and 21st: 1 lost, 1 reordered; the lost view is 1 drop of its camera, the set goes on."""
    rig = folder_rig(camera_dataset, tmp_path / "cameras.toml")
    port, relay_port = free_port(), free_port()
    rx = receiver(camera_dataset, tmp_path, port, "relay")
    wait_bound(port)
    relay = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    relay.bind(("127.0.0.1", relay_port))
    lost_camera = []

    def forward():
        held, n = None, 0
        while True:
            data, _ = relay.recvfrom(65536)
            n += 1
            msg = decode(data)
            if n == 8:
                lost_camera.append(msg.camera)
                continue
            if n == 20:
                held = data
                continue
            relay.sendto(data, ("127.0.0.1", port))
            if held is not None:
                relay.sendto(held, ("127.0.0.1", port))
                held = None
            if msg.status & 4 and msg.camera == "cam4":
                return

    t = threading.Thread(target=forward, daemon=True)
    t.start()
    n = node(rig, ",".join(CAMS), relay_port)
    assert n.wait(timeout=300) == 0, n.stderr.read()
    assert rx.wait(timeout=300) == 0, rx.stderr.read()
    relay.close()
    doc = json.loads((tmp_path / "relay.json").read_text())
    assert sum(doc["node_datagrams"]["lost"].values()) == 1
    assert sum(doc["node_datagrams"]["reordered"].values()) == 1
    assert doc["drops"] == {c: int(c == lost_camera[0]) for c in CAMS}
    assert doc["frames"] == 12
