"""NatNet 3.1 messages, decoded by the PyPI `natnet` client's own readers (no sockets)."""

import struct

import numpy as np
import pytest
from natnet import DataDescriptions, DataFrame, ServerInfo, Version
from natnet.packet_buffer import PacketBuffer

from irtrack.body.geometry import rotation_from_euler
from irtrack.links.natnet import packets
from irtrack.links.natnet.model import (
    DeviceModel,
    Stamps,
    StreamFrame,
    StreamModel,
    quaternion_from_rotation,
    rotation_from_quaternion,
)
from irtrack.records.marker_flags import MARKER_PREDICTED

V31 = Version(*packets.NATNET_VERSION)


def body(data: bytes, message_id: int) -> PacketBuffer:
    """The payload of one message as natnet's PacketBuffer, after checking the header."""
    mid, size = struct.unpack_from("<HH", data)
    assert (mid, size) == (message_id, len(data) - 4)
    return PacketBuffer(data[4:])


MODEL = StreamModel("wing scene", ("a", "b", "c", "d"), rigid_body_marker_names=("a", "b"),
                    rigid_body_markers_body_mm=[[80.0, 40.0, -25.0], [80.0, 1400.0, -25.0]],
                    devices=(DeviceModel(7, "servo_link", ("received", "lost")),))


def frame(R=None, r=None) -> StreamFrame:
    markers = np.array([[100.0, -700.5, 30.25], [1.0, 2.0, 3.0], [np.nan] * 3, [4.0, 5.0, 6.0]])
    flags = np.array([0, MARKER_PREDICTED, 16, 0], np.uint8)
    return StreamFrame(42, markers, flags, np.array([0.02, np.nan, np.nan, 0.01]),
                       np.array([[9.0, 8.0, 7.0]]), R, r, 0.004,
                       Stamps(1.25, 1_000_000, 1_500_000), {7: [12.0, 1.0]})


@pytest.mark.parametrize("seed", range(20))
def test_quaternion_round_trip(seed):
    """Random rotations (every branch of Shepperd's method): R -> q -> R to 1e-12, |q| = 1,
    qw >= 0."""
    rng = np.random.default_rng(seed)
    R = rotation_from_euler(*rng.uniform(-np.pi, np.pi, 3))
    if seed % 4:  # rotations by ~pi about each axis exercise the x, y, z branches
        R = R @ np.diag(np.roll([1.0, -1.0, -1.0], seed % 4))
    q = quaternion_from_rotation(R)
    assert abs(np.linalg.norm(q) - 1) < 1e-12 and q[3] >= 0
    assert np.abs(rotation_from_quaternion(q) - R).max() < 1e-12


def test_server_info_names_protocol_3_1_and_the_clock():
    data = packets.server_info(1_000_000_000, 1511, None)
    buf = body(data, packets.NAT_SERVERINFO)
    info = ServerInfo.read_from_buffer(buf, None)
    assert info.application_name == "irtrack"
    assert info.nat_net_protocol_version.components == (3, 1, 0, 0)
    clock_hz, port, multicast = struct.unpack_from("<QHB", data, 4 + 264)
    assert (clock_hz, port, multicast) == (1_000_000_000, 1511, 0)
    multi = packets.server_info(10, 1511, "239.255.42.99")
    assert multi[-5:] == bytes([1, 239, 255, 42, 99])


def test_model_definitions_decode_to_the_scene():
    descs = DataDescriptions.read_from_buffer(body(packets.model_definitions(MODEL),
                                                   packets.NAT_MODELDEF), V31)
    (ms,) = descs.marker_sets
    assert ms.name == "wing scene" and ms.marker_names == ("a", "b", "c", "d")
    (rb,) = descs.rigid_bodies
    assert (rb.name, rb.id_num) == ("wing_box", 1)
    assert np.allclose([m.pos for m in rb.markers], [[0.08, 0.04, -0.025], [0.08, 1.4, -0.025]])
    (dev,) = descs.devices
    assert (dev.id_num, dev.name, dev.channel_names) == (7, "servo_link", ("received", "lost"))


def test_frame_of_data_decodes_field_for_field():
    """Positions in metres (float32: within 1e-7 m), NaN kept, F_B as a rigid body, labeled
    markers with model id << 16 | 1-based index, the unlabeled point, devices, stamps; the
    decoder stops exactly before the end-of-data tag."""
    R = rotation_from_euler(0.1, -0.2, 0.3)
    data = packets.frame_of_data(frame(R, np.array([10.0, 20.0, 30.0])), MODEL, transmit=2_000_000)
    buf = body(data, packets.NAT_FRAMEOFDATA)
    f = DataFrame.read_from_buffer(buf, V31)
    assert buf.pointer == len(data) - 4 - 4 and data[-4:] == b"\0\0\0\0"
    assert f.prefix.frame_number == 42
    (ms,) = f.marker_sets
    pos = np.array(ms.marker_pos_list)
    assert ms.model_name == "wing scene" and pos.shape == (4, 3)
    assert np.isnan(pos[2]).all()
    assert np.abs(pos[[0, 1, 3]] * 1000 - frame().markers_world_mm[[0, 1, 3]]).max() < 1e-4
    assert np.allclose(np.array(f.unlabeled_marker_pos) * 1000, [[9.0, 8.0, 7.0]])
    (rb,) = f.rigid_bodies
    assert rb.id_num == 1 and rb.tracking_valid
    assert np.allclose(rb.pos, [0.01, 0.02, 0.03])
    assert np.abs(rotation_from_quaternion(rb.rot) - R).max() < 1e-6
    assert abs(rb.marker_error - 4e-6) < 1e-9
    ids = [(m.model_id, m.marker_id) for m in f.labeled_markers]
    assert ids == [(1, 1), (1, 2), (1, 4), (0, 1)]
    lm = f.labeled_markers
    assert lm[0].point_cloud_solved and lm[0].has_model and not lm[0].occluded
    assert lm[1].occluded and lm[1].model_solved  # bridged by the tracker's prediction
    assert lm[3].unlabeled
    assert abs(lm[0].residual - 0.02) < 1e-7
    assert f.devices[0].id_num == 7 and f.devices[0].channel_arrays == ((12.0,), (1.0,))
    s = f.suffix
    assert (s.timestamp, s.stamp_camera_mid_exposure, s.stamp_data_received,
            s.stamp_transmit) == (1.25, 1_000_000, 1_500_000, 2_000_000)


def test_frame_without_body_frame_has_an_invalid_rigid_body():
    f = DataFrame.read_from_buffer(body(packets.frame_of_data(frame(), MODEL, 0),
                                        packets.NAT_FRAMEOFDATA), V31)
    (rb,) = f.rigid_bodies
    assert not rb.tracking_valid and np.isnan(rb.pos).all()


def test_wrong_marker_count_and_oversized_messages_are_refused():
    with pytest.raises(packets.NatNetPacketError, match="4 markers, the model has 3"):
        packets.frame_of_data(frame(), StreamModel("s", ("a", "b", "c")), 0)
    with pytest.raises(packets.NatNetPacketError, match="fit one datagram"):
        packets.message(packets.NAT_FRAMEOFDATA, bytes(70000))
    with pytest.raises(packets.NatNetPacketError, match="NUL"):
        packets.model_definitions(StreamModel("bad\0name", ("a",)))


def test_requests_parse_with_their_text():
    mid, payload = packets.parse_request(struct.pack("<HH", 2, 5) + b"Ping\0")
    assert mid == packets.NAT_REQUEST and packets.request_text(payload) == "Ping"
    with pytest.raises(packets.NatNetPacketError, match="3 bytes"):
        packets.parse_request(b"\x00\x00\x00")
    assert packets.labeled_marker_id(1, 27) == 65563
