"""NatNet 3.1 messages, server side: what irtrack sends and how it reads a client's request.

Every message is a little-endian header (message id uint16, payload size uint16) and the
payload. irtrack speaks NatNet 3.1 (Motive 2.x), the layout that OptiTrack's own SDK
clients, ROS drivers and the PyPI `natnet` client decode field for field. Payloads:

    server info (1), the reply to connect (0):
        char[256] application name, uint8[4] application version, uint8[4] NatNet version,
        uint64 high-resolution clock frequency [ticks/s], uint16 data port,
        uint8 multicast (0/1), uint8[4] multicast group
    model definitions (5), the reply to a request (4):
        uint32 n; n x (uint32 type, description)
          type 0 marker set:  name; uint32 m; m x name
          type 1 rigid body:  name; int32 id; int32 parent (-1); float32[3] offset [m];
                              uint32 m; m x float32[3] marker position [m];
                              m x int32 active label (0)
          type 4 device:      int32 id; name; serial; int32 type; int32 channel data type;
                              uint32 c; c x channel name
    frame of data (7), streamed, or the reply to a request (6):
        int32 frame number
        uint32 marker sets; each: name; uint32 m; m x float32[3] [m] (NaN = unknown)
        uint32 unlabeled points; each float32[3] [m]
        uint32 rigid bodies; each: int32 id; float32[3] position [m];
            float32[4] quaternion (qx, qy, qz, qw); float32 mean marker error [m];
            int16 params (bit 0: tracking valid)
        uint32 skeletons (0)
        uint32 labeled markers; each: int32 id (model id << 16 | marker id);
            float32[3] [m]; float32 size [m]; int16 params (MARKER_PARAM_*);
            float32 residual (irtrack: RMS reprojection error [px])
        uint32 force plates (0)
        uint32 devices; each: int32 id; uint32 channels; per channel uint32 1, float32
        uint32 timecode, uint32 timecode sub-frame, float64 timestamp [s],
        uint64 mid-exposure, uint64 data received, uint64 transmit [clock ticks],
        int16 params (bit 0 recording, bit 1 tracked models changed), int32 0 (end)
    response (3), the reply to a text request (2): int32 result (0 = done), or text
    unrecognized request (100): empty

Strings are UTF-8, NUL-terminated. Positions are metres (irtrack works in mm).
"""

from __future__ import annotations

import struct

import numpy as np

from irtrack.links.natnet.model import StreamFrame, StreamModel, quaternion_from_rotation
from irtrack.records.errors import IrtrackError
from irtrack.records.marker_flags import MARKER_PREDICTED

NATNET_VERSION = (3, 1, 0, 0)
SERVER_NAME = "irtrack"
SERVER_VERSION = (0, 1, 0, 0)
MM_PER_M = 1000.0

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100

DATASET_MARKER_SET = 0
DATASET_RIGID_BODY = 1
DATASET_DEVICE = 4

MARKER_PARAM_OCCLUDED = 0x01
MARKER_PARAM_POINT_CLOUD_SOLVED = 0x02
MARKER_PARAM_MODEL_SOLVED = 0x04
MARKER_PARAM_HAS_MODEL = 0x08
MARKER_PARAM_UNLABELED = 0x10

RIGID_BODY_TRACKING_VALID = 0x01
MAX_PAYLOAD = 65507 - 4  # one UDP datagram, less the NatNet header

_HEADER = struct.Struct("<HH")
_SUFFIX = struct.Struct("<IIdQQQhi")
_RIGID_BODY = struct.Struct("<i3f4ffh")
_LABELED = np.dtype([("id", "<i4"), ("pos", "<f4", 3), ("size", "<f4"), ("param", "<i2"),
                     ("residual", "<f4")])


class NatNetPacketError(IrtrackError):
    """A message that cannot be encoded (too large) or a request that cannot be read."""


def message(message_id: int, payload: bytes) -> bytes:
    """Header + payload; NatNetPacketError when the payload does not fit one datagram."""
    if len(payload) > MAX_PAYLOAD:
        raise NatNetPacketError(f"NatNet message {message_id}: payload of {len(payload)} bytes;"
                                f" at most {MAX_PAYLOAD} fit one datagram (fewer markers or"
                                " unlabeled points)")
    return _HEADER.pack(message_id, len(payload)) + payload


def parse_request(data: bytes) -> tuple[int, bytes]:
    """A client's datagram -> (message id, payload); NatNetPacketError when shorter than a
    header. A payload shorter than its header says is returned as received."""
    if len(data) < _HEADER.size:
        raise NatNetPacketError(f"NatNet datagram of {len(data)} bytes; a header has"
                                f" {_HEADER.size}")
    message_id, size = _HEADER.unpack_from(data)
    return message_id, bytes(data[_HEADER.size : _HEADER.size + size])


def request_text(payload: bytes) -> str:
    """The NUL-terminated text of a request payload (undecodable bytes replaced)."""
    return payload.split(b"\0", 1)[0].decode("utf-8", errors="replace")


def _string(text: str) -> bytes:
    data = text.encode("utf-8")
    if b"\0" in data:
        raise NatNetPacketError(f"NatNet name {text!r} contains a NUL character; rename it")
    return data + b"\0"


def _points_m(points_mm: np.ndarray) -> bytes:
    return (np.asarray(points_mm, dtype=np.float64) / MM_PER_M).astype("<f4").tobytes()


def server_info(clock_hz: int, data_port: int, multicast_group: str | None) -> bytes:
    """The server info message (the reply to connect)."""
    name = SERVER_NAME.encode("utf-8")[:255].ljust(256, b"\0")
    group = bytes(int(p) for p in (multicast_group or "0.0.0.0").split("."))
    payload = (name + bytes(SERVER_VERSION) + bytes(NATNET_VERSION)
               + struct.pack("<QHB", int(clock_hz), int(data_port), multicast_group is not None)
               + group)
    return message(NAT_SERVERINFO, payload)


def model_definitions(model: StreamModel) -> bytes:
    """The model definitions message: the marker set, the rigid bodies (the wing box, or
    the tracked bodies), the devices."""
    bodies = model.rigid_body_models
    out = [struct.pack("<I", 1 + len(bodies) + len(model.devices))]
    out += [struct.pack("<I", DATASET_MARKER_SET), _string(model.marker_set_name),
            struct.pack("<I", len(model.marker_names))]
    out += [_string(n) for n in model.marker_names]
    for b in bodies:
        m = len(b.marker_names)
        out += [struct.pack("<I", DATASET_RIGID_BODY), _string(b.name),
                struct.pack("<ii3fI", b.body_id, -1, 0.0, 0.0, 0.0, m),
                _points_m(b.markers_body_mm), struct.pack(f"<{m}i", *([0] * m))]
    for dev in model.devices:
        out += [struct.pack("<I", DATASET_DEVICE), struct.pack("<i", dev.device_id),
                _string(dev.name), _string(""), struct.pack("<iiI", 0, 0, len(dev.channel_names))]
        out += [_string(c) for c in dev.channel_names]
    return message(NAT_MODELDEF, b"".join(out))


def labeled_marker_id(model_id: int, marker_id: int) -> int:
    """NatNet's labeled-marker id: the model's id in the high 16 bits, the marker's below."""
    return (int(model_id) << 16) | (int(marker_id) & 0xFFFF)


def frame_of_data(frame: StreamFrame, model: StreamModel, transmit: int) -> bytes:
    """The frame-of-data message of one StreamFrame, its transmit stamp set to `transmit`."""
    markers = np.asarray(frame.markers_world_mm, dtype=np.float64)
    if len(markers) != len(model.marker_names):
        raise NatNetPacketError(f"frame {frame.frame_number}: {len(markers)} markers, the model"
                                f" has {len(model.marker_names)}")
    out = [struct.pack("<iI", frame.frame_number, 1), _string(model.marker_set_name),
           struct.pack("<I", len(markers)), _points_m(markers)]
    unlabeled = np.asarray(frame.unlabeled_world_mm, dtype=np.float64).reshape(-1, 3)
    out += [struct.pack("<I", len(unlabeled)), _points_m(unlabeled)]
    if model.bodies:
        if len(frame.body_states) != len(model.bodies):
            raise NatNetPacketError(f"frame {frame.frame_number}: {len(frame.body_states)}"
                                    f" body states, the model has {len(model.bodies)} bodies")
        out += [struct.pack("<I", len(model.bodies))]
        out += [_body_state(b.body_id, st) for b, st in zip(model.bodies, frame.body_states,
                                                            strict=True)]
    else:
        out += [struct.pack("<I", 1), _rigid_body(frame, model.rigid_body_id)]
    out += [struct.pack("<I", 0), _labeled_markers(frame, markers, unlabeled, model)]
    out += [struct.pack("<II", 0, len(frame.device_values))]
    for device_id, values in sorted(frame.device_values.items()):
        values = np.asarray(values, dtype="<f4").ravel()
        out.append(struct.pack("<iI", device_id, len(values)))
        out += [struct.pack("<If", 1, float(v)) for v in values]
    st = frame.stamps
    out.append(_SUFFIX.pack(0, 0, float(st.timestamp_s), int(st.mid_exposure),
                            int(st.data_received), int(transmit), 0, 0))
    return message(NAT_FRAMEOFDATA, b"".join(out))


def _rigid_body(frame: StreamFrame, body_id: int) -> bytes:
    if frame.R_world_from_body is None:
        return _RIGID_BODY.pack(body_id, *([np.nan] * 7), np.nan, 0)
    q = quaternion_from_rotation(frame.R_world_from_body)
    p = np.asarray(frame.r_BC_mm, dtype=np.float64) / MM_PER_M
    return _RIGID_BODY.pack(body_id, *p, *q, frame.body_fit_rms_mm / MM_PER_M,
                            RIGID_BODY_TRACKING_VALID)


def _body_state(body_id: int, state) -> bytes:
    if state.R_world_from_body is None:
        return _RIGID_BODY.pack(body_id, *([np.nan] * 7), np.nan, 0)
    q = quaternion_from_rotation(state.R_world_from_body)
    p = np.asarray(state.position_mm, dtype=np.float64) / MM_PER_M
    return _RIGID_BODY.pack(body_id, *p, *q, state.mean_error_mm / MM_PER_M,
                            RIGID_BODY_TRACKING_VALID)


def _labeled_markers(frame: StreamFrame, markers: np.ndarray, unlabeled: np.ndarray,
                     model: StreamModel) -> bytes:
    """uint32 count + records: the scene's markers with a position (model id = the wing box's
    id, marker id = 1-based scene index; or each body's id and marker index), then the
    unlabeled points (model id 0)."""
    known = np.flatnonzero(np.isfinite(markers).all(axis=1))
    rec = np.zeros(len(known) + len(unlabeled), dtype=_LABELED)
    n = len(known)
    ids = model.marker_model_ids
    rec["id"][:n] = [labeled_marker_id(*ids[i]) for i in known]
    rec["pos"][:n] = markers[known] / MM_PER_M
    predicted = (np.asarray(frame.marker_flags)[known] & MARKER_PREDICTED) > 0
    rec["param"][:n] = np.where(predicted, MARKER_PARAM_OCCLUDED | MARKER_PARAM_MODEL_SOLVED,
                                MARKER_PARAM_POINT_CLOUD_SOLVED) | MARKER_PARAM_HAS_MODEL
    rec["residual"][:n] = np.asarray(frame.reproj_px, dtype=np.float64)[known]
    rec["id"][n:] = [labeled_marker_id(0, k + 1) for k in range(len(unlabeled))]
    rec["pos"][n:] = unlabeled / MM_PER_M
    rec["param"][n:] = MARKER_PARAM_UNLABELED | MARKER_PARAM_POINT_CLOUD_SOLVED
    rec["residual"][n:] = np.nan
    return struct.pack("<I", len(rec)) + rec.tobytes()


def response(result: int | str) -> bytes:
    """The response to a text request: an int32 result code or a text."""
    if isinstance(result, str):
        return message(NAT_RESPONSE, _string(result))
    return message(NAT_RESPONSE, struct.pack("<i", int(result)))


def unrecognized_request() -> bytes:
    return message(NAT_UNRECOGNIZED_REQUEST, b"")
