"""NatNetServer on 127.0.0.1 against the PyPI `natnet` client: connect, model definitions,
frames in order, requests, clients dropped; ports chosen by the OS (port 0)."""

import socket
import struct
import time

import numpy as np
import pytest
from natnet import NatNetClient

from irtrack.links.natnet import packets
from irtrack.links.natnet.model import Stamps, StreamFrame, StreamModel
from irtrack.links.natnet.server import NatNetServer, NatNetServerError, clock_ticks

MODEL = StreamModel("scene", ("a", "b"), rigid_body_marker_names=("a", "b"),
                    rigid_body_markers_body_mm=[[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]])


def frame(k: int) -> StreamFrame:
    t = clock_ticks()
    return StreamFrame(k, np.array([[k, 1.0, 2.0], [3.0, 4.0, 5.0]]), np.zeros(2, np.uint8),
                       np.zeros(2), np.zeros((0, 3)), np.eye(3), np.zeros(3), 0.0,
                       Stamps(k / 250, t, t))


def client(server: NatNetServer) -> NatNetClient:
    return NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                        command_port=server.command_port, data_port=server.data_port,
                        use_multicast=False)


def pump(c: NatNetClient, until, timeout_s: float = 3.0) -> None:
    t0 = time.monotonic()
    while not until() and time.monotonic() - t0 < timeout_s:
        c.update_sync()
        time.sleep(0.005)


def wait_for(condition, timeout_s: float = 3.0) -> bool:
    t0 = time.monotonic()
    while not condition() and time.monotonic() - t0 < timeout_s:
        time.sleep(0.005)
    return condition()


@pytest.mark.medium
def test_client_connects_reads_the_model_and_frames_in_order():
    frames, descs = [], []
    with NatNetServer(MODEL, "127.0.0.1", 0, 0) as server:
        c = client(server)
        c.on_data_frame_received_event.handlers.append(frames.append)
        c.on_data_description_received_event.handlers.append(descs.append)
        with c:
            assert c.server_info.nat_net_protocol_version.components == (3, 1, 0, 0)
            assert wait_for(lambda: len(server.clients) == 1)
            c.request_modeldef()
            pump(c, lambda: descs)
            for k in range(10):
                server.send(frame(k))
            pump(c, lambda: len(frames) >= 10)
        assert server.stats.frames_sent == 10 and server.stats.send_errors == 0
    assert descs[0].marker_sets[0].marker_names == ("a", "b")
    assert [f.prefix.frame_number for f in frames] == list(range(10))
    assert np.allclose(frames[3].marker_sets[0].marker_pos_list[0], [0.003, 0.001, 0.002])
    assert all(f.suffix.stamp_transmit >= f.suffix.stamp_camera_mid_exposure for f in frames)


def test_no_frames_before_connect_and_none_after_disconnect():
    with NatNetServer(MODEL, "127.0.0.1", 0, 0) as server:
        assert server.send(frame(0)) == 0
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(2.0)
        try:
            sock.sendto(struct.pack("<HH", packets.NAT_CONNECT, 5) + b"Ping\0",
                        ("127.0.0.1", server.command_port))
            data, _ = sock.recvfrom(65536)
            assert struct.unpack_from("<H", data)[0] == packets.NAT_SERVERINFO
            assert wait_for(lambda: server.clients)
            assert server.send(frame(1)) == 1
            assert struct.unpack_from("<H", sock.recvfrom(65536)[0])[0] == packets.NAT_FRAMEOFDATA
            sock.sendto(struct.pack("<HH", packets.NAT_REQUEST_FRAMEOFDATA, 0),
                        ("127.0.0.1", server.command_port))
            data, _ = sock.recvfrom(65536)
            assert struct.unpack_from("<HHi", data)[::2] == (packets.NAT_FRAMEOFDATA, 1)  # newest
            sock.sendto(struct.pack("<HH", packets.NAT_REQUEST, 12) + b"TimelineStop",
                        ("127.0.0.1", server.command_port))
            data, _ = sock.recvfrom(65536)
            assert struct.unpack_from("<H", data)[0] == packets.NAT_UNRECOGNIZED_REQUEST
            sock.sendto(b"\x01", ("127.0.0.1", server.command_port))  # too short: counted
            sock.sendto(struct.pack("<HH", packets.NAT_DISCONNECT, 0),
                        ("127.0.0.1", server.command_port))
            assert wait_for(lambda: not server.clients)
            assert server.send(frame(2)) == 0
            assert server.stats.bad_requests == 1
        finally:
            sock.close()


@pytest.mark.medium
def test_silent_client_is_dropped():
    with NatNetServer(MODEL, "127.0.0.1", 0, 0, client_timeout_s=0.05) as server:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.sendto(struct.pack("<HH", packets.NAT_CONNECT, 0),
                        ("127.0.0.1", server.command_port))
            assert wait_for(lambda: server.clients)
            time.sleep(0.1)
            assert server.send(frame(0)) == 0 and not server.clients
        finally:
            sock.close()


def test_port_in_use_is_named():
    with NatNetServer(MODEL, "127.0.0.1", 0, 0) as server:
        port = server.command_port
        with pytest.raises(NatNetServerError, match=f"command port 127.0.0.1:{port}"):
            NatNetServer(MODEL, "127.0.0.1", server.command_port, 0)


@pytest.mark.medium
def test_multicast_reaches_a_client_that_joined_the_group():
    """--multicast: frames go once to group:data_port (the client joins on 127.0.0.1);
    skipped where the host routes no multicast on its loopback."""
    from natnet import NatNetNetworkError

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        data_port = probe.getsockname()[1]
    frames = []
    with NatNetServer(MODEL, "127.0.0.1", 0, data_port,
                      multicast_group="239.255.42.99") as server:
        c = NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                         command_port=server.command_port, data_port=data_port,
                         use_multicast=True)
        c.on_data_frame_received_event.handlers.append(frames.append)
        try:
            c.connect(timeout=2.0)
        except (NatNetNetworkError, OSError) as exc:
            pytest.skip(f"no multicast on this host's loopback: {exc}")
        try:
            for k in range(3):
                assert server.send(frame(k)) == 1
            pump(c, lambda: len(frames) >= 3)
        finally:
            c.shutdown()
    assert [f.prefix.frame_number for f in frames] == [0, 1, 2]
