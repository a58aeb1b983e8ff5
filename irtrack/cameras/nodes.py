"""Camera nodes: 2-D detections made on the camera's host, sent to the tracker over UDP.

A node (`irtrack-cameras node`) grabs its cameras, detects the blobs of every frame
(irtrack.detect.full_frame) and sends one datagram per camera and frame; the tracker
(`irtrack-track --nodes PORT`) groups them into frame sets by frame counter, as it does
frames (irtrack.cameras.sync). UDP, as Braid does: a late or lost datagram must not hold
up the frames behind it (no retransmission, no head-of-line blocking), the loss is counted
from the sequence numbers and the set goes on without that view. The message format
(version 1) is documented in docs/camera_nodes.md; `encode` / `decode` are its only code.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from irtrack.cameras.backend import Grab
from irtrack.cameras.sync import Grouper
from irtrack.records.detections import Detections
from irtrack.records.errors import ConfigError, FrameError

MAGIC = b"IRND"
VERSION = 1
HEADER = struct.Struct("<4sHH16sIqqddHHHH")  # see docs/camera_nodes.md
BLOB = np.dtype([("u_px", "<f8"), ("v_px", "<f8"), ("area_px", "<f8"), ("peak", "<f8"),
                 ("roundness", "<f8"), ("flags", "u1")])
MAX_DATAGRAM = 65507
MAX_BLOBS = (MAX_DATAGRAM - HEADER.size) // BLOB.itemsize
STATUS_TRUNCATED = 1  # more blobs than MAX_BLOBS: the first MAX_BLOBS sent
STATUS_FAILED = 2  # the detector refused the frame (over-exposed): no blobs
STATUS_END = 4  # the node stops: no frame in this message
REORDER_SETS = 2  # a camera's datagrams may come this many sets out of order


@dataclass(frozen=True)
class NodeMessage:
    """One decoded datagram: camera, node sequence number, frame counter, camera time [ns]
    (None if none), host receive time [s], send time [s], status bits, frame size (w, h),
    and the Detections."""

    camera: str
    seq: int
    counter: int
    camera_time_ns: int | None
    host_time_s: float
    sent_s: float
    status: int
    size_px: tuple[int, int]
    detections: Detections


def encode(camera: str, seq: int, grab: Grab | None, detections: Detections | None,
           size_px=(0, 0), status: int = 0) -> bytes:
    """One datagram of message format version 1 (grab None: an END message)."""
    name = camera.encode()
    if len(name) > 16:
        raise ConfigError(f"camera name {camera!r}: at most 16 bytes in node messages")
    blobs = np.zeros(0, BLOB)
    if detections is not None and len(detections):
        blobs = np.zeros(len(detections), BLOB)
        blobs["u_px"], blobs["v_px"] = detections.uv_px[:, 0], detections.uv_px[:, 1]
        for key in ("area_px", "peak", "roundness", "flags"):
            blobs[key] = getattr(detections, key)
        if len(blobs) > MAX_BLOBS:
            blobs, status = blobs[:MAX_BLOBS], status | STATUS_TRUNCATED
    if grab is None:
        status |= STATUS_END
    stamp = -1 if grab is None or grab.camera_time_ns is None else int(grab.camera_time_ns)
    head = HEADER.pack(MAGIC, VERSION, HEADER.size, name, seq & 0xFFFFFFFF,
                       -1 if grab is None else int(grab.counter), stamp,
                       0.0 if grab is None else grab.host_time_s, time.time(), len(blobs),
                       status, int(size_px[0]), int(size_px[1]))
    return head + blobs.tobytes()


def decode(data: bytes) -> NodeMessage:
    """A datagram -> NodeMessage; FrameError naming what is wrong with it."""
    if len(data) < HEADER.size:
        raise FrameError(f"node datagram of {len(data)} bytes: shorter than the header")
    (magic, version, head, name, seq, counter, stamp, host, sent, n, status, w,
     h) = HEADER.unpack_from(data)
    if magic != MAGIC or version != VERSION:
        raise FrameError(f"node datagram with magic {magic!r} version {version}: expected"
                         f" {MAGIC!r} version {VERSION}; run the same irtrack on the nodes")
    if len(data) != head + n * BLOB.itemsize:
        raise FrameError(f"node datagram of {len(data)} bytes for {n} blobs: truncated")
    blobs = np.frombuffer(data, BLOB, n, head)
    camera = name.rstrip(b"\0").decode()
    det = Detections(camera, np.stack([blobs["u_px"], blobs["v_px"]], axis=1),
                     blobs["area_px"], blobs["peak"], blobs["roundness"], blobs["flags"])
    return NodeMessage(camera, seq, counter, None if stamp < 0 else stamp, host, sent, status,
                       (w, h), det)


def run_node(rig, cameras: list[str], to: tuple[str, int], frames_max: int | None = None,
             priority: str = "normal") -> int:
    """Grab and detect the rig file's `cameras` and send every frame to `to`; returns the
    datagrams sent (an END message per camera last). priority: of the grab threads
    (LiveRig); a refused "realtime" is one line on stderr."""
    import sys

    from irtrack.cameras.live import LiveRig
    from irtrack.detect.full_frame import detect_image

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    seq = 0
    try:
        with LiveRig(rig, cameras, priority) as live:
            for fs in live.frame_sets(frames_max):
                if live.priority_note:
                    print(f"irtrack-cameras: warning: {live.priority_note}", file=sys.stderr)
                    live.priority_note = None
                for cam, g in fs.grabs.items():
                    status, det = 0, None
                    try:
                        det = detect_image(g.image, cam)
                    except FrameError:
                        status = STATUS_FAILED
                    sock.sendto(encode(cam, seq, g, det, live.size_px(cam), status), to)
                    seq += 1
            for cam in live.names:
                sock.sendto(encode(cam, seq, None, None, live.size_px(cam)), to)
                seq += 1
    finally:
        sock.close()
    return seq


class NodeSource:
    """Frame sets of Detections from camera nodes (irtrack-track --nodes PORT): the reading
    side of FrameSource (`cameras`, `check_sizes`, iteration over (set, {camera:
    Detections})).

    Args: port (UDP, bound on host); cameras expected; rate_hz: the frame rate; max_sets;
    idle_s: the stream ends when no datagram came for this long (after the first);
    max_wait_s: how long a set waits for a view (then goes on without it).
    Per node sender: datagrams lost and reordered (sequence numbers), in `report`.
    """

    def __init__(self, port: int, cameras: list[str], rate_hz: float = 250.0,
                 max_sets: int | None = None, host: str = "0.0.0.0", idle_s: float = 5.0,
                 max_wait_s: float = 1.0):
        self.path = f"udp port {port}"
        self.cameras = list(cameras)
        self.unreadable: list = []
        self.max_sets = max_sets
        self.idle_s = idle_s
        self.grouper = Grouper(self.cameras, 1.0 / rate_hz, "counter", max_wait_s=max_wait_s,
                               max_pending=1 << 20, reorder_sets=REORDER_SETS)
        self.sizes: dict[str, tuple[int, int]] = {}
        self.lost: dict[str, int] = {}
        self.reordered: dict[str, int] = {}
        self.bad = 0
        self._last_seq: dict[str, int] = {}
        self._ended: set[str] = set()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        try:
            self.sock.bind((host, int(port)))
        except OSError as exc:
            self.sock.close()
            raise ConfigError(f"--nodes {port}: cannot listen on UDP port {port}"
                              f" ({exc.strerror}); choose another port") from None
        self.sock.settimeout(0.1)
        self._lock = threading.Lock()

    def open(self) -> NodeSource:
        return self

    def check_sizes(self, sizes_px: dict, where: str) -> None:
        """Checked as messages come (their frame size against `where`'s)."""
        self._expected = (dict(sizes_px), where)

    def _sender(self, addr) -> str:
        return f"{addr[0]}:{addr[1]}"

    def _count(self, sender: str, seq: int) -> None:
        last = self._last_seq.get(sender)
        if last is None or seq > last:
            if last is not None:
                self.lost[sender] = self.lost.get(sender, 0) + seq - last - 1
            self._last_seq[sender] = seq
        else:  # came after a later one: counted lost before, reordered now
            self.reordered[sender] = self.reordered.get(sender, 0) + 1
            self.lost[sender] -= 1

    def _message(self, msg: NodeMessage) -> list:
        if msg.camera not in self.cameras:
            self.bad += 1
            return []
        sizes, where = getattr(self, "_expected", ({}, ""))
        if msg.camera in sizes and tuple(sizes[msg.camera]) != msg.size_px:
            raise FrameError(f"node camera {msg.camera} sends {msg.size_px[0]} x"
                             f" {msg.size_px[1]} px frames but {where} has it at"
                             f" {sizes[msg.camera][0]} x {sizes[msg.camera][1]} px")
        if msg.status & STATUS_END:
            self._ended.add(msg.camera)
            return self.grouper.tick(time.time()) if len(self._ended) < len(self.cameras) \
                else self.grouper.flush()
        grab = Grab(msg.detections, msg.counter, msg.camera_time_ns, msg.host_time_s)
        return self.grouper.add(msg.camera, grab)

    def __iter__(self) -> Iterator[tuple[int, dict]]:
        given = 0
        last_rx = None
        while self.max_sets is None or given < self.max_sets:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except TimeoutError:
                if last_rx is not None and time.time() - last_rx > self.idle_s:
                    sets = self.grouper.flush()
                    if not sets:
                        return
                else:
                    sets = self.grouper.tick(time.time()) if last_rx is not None else []
            else:
                last_rx = time.time()
                try:
                    msg = decode(data)
                except FrameError:
                    self.bad += 1
                    continue
                self._count(self._sender(addr), msg.seq)
                sets = self._message(msg)
            for fs in sets:
                yield fs.key, fs.images
                given += 1
                if self.max_sets is not None and given >= self.max_sets:
                    return
            if len(self._ended) == len(self.cameras) and not self.grouper.waiting:
                return

    def report(self) -> dict:
        """Per camera the sync counts (frames, drops, late, ...), as LiveSource.report."""
        return self.grouper.report()

    def datagrams(self) -> dict:
        """Per node sender the datagrams lost and reordered; malformed datagrams."""
        return {"lost": dict(self.lost), "reordered": dict(self.reordered), "bad": self.bad}

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> NodeSource:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False
