"""What irtrack streams over NatNet, in irtrack's units: the model (names) and one frame.

`StreamModel` is what the model definitions describe:
- one marker set named after the scene, its markers in scene order;
- one rigid body, the wing box (F_B), with the markers F_B is fitted to at their
  nominal F_B positions (the rigid body's pivot is F_B's origin); or, for tracked rigid
  bodies (irtrack.bodies, irtrack.links.natnet.bodies), one rigid body per marker set;
- optional devices (named channels of floats, e.g. the servo link's counters).

`StreamFrame` is one frame of data: labeled positions (n_markers, 3) in the calibration's
world frame F_C [mm] (NaN where unknown), the tracker's MARKER_* flags and reprojection
errors, the unlabeled 3-D points, F_B's pose, device values and the frame's stamps. The
packet encoder (irtrack.links.natnet.packets) converts millimetres to metres.

Quaternions are (qx, qy, qz, qw), NatNet's order, of R_world_from_body.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from irtrack.body.bodyframe import fit_indices
from irtrack.pipeline.tracker import FrameResult
from irtrack.records.errors import ConfigError, ShapeError, check_shape
from irtrack.records.markers import MarkerLayout

WING_BOX_NAME = "wing_box"
WING_BOX_ID = 1  # streaming id of the rigid body; also the model id of the scene's markers


@dataclass(frozen=True)
class DeviceModel:
    """A NatNet device: an id, a name and its channel names (one float per channel)."""

    device_id: int
    name: str
    channel_names: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class RigidBodyModel:
    """A rigid body of the stream: its name, streaming id and markers (m, 3) in body
    coordinates relative to its pivot [mm]."""

    name: str
    body_id: int
    marker_names: tuple[str, ...]
    markers_body_mm: np.ndarray


@dataclass(frozen=True, eq=False)
class BodyState:
    """One rigid body's pose in a frame: pivot (3,) [mm] and R_world_from_body (3, 3), both
    None when not tracked; the mean distance of its markers from their fitted places [mm]."""

    position_mm: np.ndarray | None
    R_world_from_body: np.ndarray | None
    mean_error_mm: float


@dataclass(frozen=True, eq=False)
class StreamModel:
    """The model definitions of the stream.

    Attributes:
        marker_set_name: the scene's name.
        marker_names: (n_markers,) scene order.
        rigid_body_name / rigid_body_id: the wing box (F_B).
        rigid_body_marker_names: (m,) markers F_B is fitted to.
        rigid_body_markers_body_mm: (m, 3) their nominal F_B positions [mm].
        devices: DeviceModel entries.
        bodies: RigidBodyModel entries; when given they are the stream's rigid bodies
            (instead of the wing box) and marker_names are their markers, body after body.
    """

    marker_set_name: str
    marker_names: tuple[str, ...]
    rigid_body_name: str = WING_BOX_NAME
    rigid_body_id: int = WING_BOX_ID
    rigid_body_marker_names: tuple[str, ...] = ()
    rigid_body_markers_body_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    devices: tuple[DeviceModel, ...] = ()
    bodies: tuple[RigidBodyModel, ...] = ()

    def __post_init__(self):
        body = np.asarray(self.rigid_body_markers_body_mm, dtype=np.float64).reshape(-1, 3)
        m = len(self.rigid_body_marker_names)
        if len(body) != m:
            raise ShapeError(f"rigid_body_markers_body_mm: expected ({m}, 3) but found"
                             f" {body.shape}")
        object.__setattr__(self, "rigid_body_markers_body_mm", body)
        ids = [d.device_id for d in self.devices]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"device ids must be unique, found {ids}")
        if self.bodies and sum(len(b.marker_names) for b in self.bodies) != len(
                self.marker_names):
            raise ShapeError("marker_names must be the bodies' markers, body after body")

    @property
    def rigid_body_models(self) -> tuple[RigidBodyModel, ...]:
        """The stream's rigid bodies: `bodies`, else the wing box."""
        return self.bodies or (RigidBodyModel(self.rigid_body_name, self.rigid_body_id,
                                              self.rigid_body_marker_names,
                                              self.rigid_body_markers_body_mm),)

    @property
    def marker_model_ids(self) -> list[tuple[int, int]]:
        """(model id, 1-based marker id) of each of marker_names (labeled-marker ids)."""
        if not self.bodies:
            return [(self.rigid_body_id, i + 1) for i in range(len(self.marker_names))]
        return [(b.body_id, k + 1) for b in self.bodies for k in range(len(b.marker_names))]

    @staticmethod
    def from_layout(layout: MarkerLayout, body_frame_fit: str = "rigid",
                    devices: tuple[DeviceModel, ...] = ()) -> StreamModel:
        """The model of a scene: its markers, and the wing box fitted to `body_frame_fit`'s
        markers (irtrack.body.bodyframe.fit_indices)."""
        idx = fit_indices(layout, body_frame_fit)
        return StreamModel(layout.name, tuple(layout.names),
                           rigid_body_marker_names=tuple(layout.names[i] for i in idx),
                           rigid_body_markers_body_mm=layout.body_mm[idx],
                           devices=tuple(devices))


@dataclass(frozen=True)
class Stamps:
    """Times of one frame on the server's high-resolution clock [ticks].

    mid_exposure: the middle of the cameras' exposure; data_received: the images are on the
    host; transmit: the frame leaves the server. Latency as Motive defines it is
    (transmit - mid_exposure) / clock frequency. timestamp_s: the frame's time [s] since the
    stream started (the same clock, in seconds).
    """

    timestamp_s: float
    mid_exposure: int
    data_received: int
    transmit: int = 0


@dataclass(frozen=True, eq=False)
class StreamFrame:
    """One frame of data.

    Attributes:
        frame_number: the source's frame number (a dataset's own frame index).
        markers_world_mm: (n_markers, 3) labeled positions in F_C [mm], scene order, NaN
            where unknown.
        marker_flags: (n_markers,) uint8 irtrack.records.marker_flags.MARKER_* bits.
        reproj_px: (n_markers,) RMS reprojection error [px], NaN where not measured.
        unlabeled_world_mm: (k, 3) points no marker claimed [mm].
        R_world_from_body: (3, 3) F_B's orientation, or None when F_B is unknown.
        r_BC_mm: (3,) F_B's origin in F_C [mm], or None.
        body_fit_rms_mm: RMS residual of F_B's rigid fit [mm] (NaN when unknown).
        device_values: {device id: (n_channels,) float}.
        stamps: Stamps (transmit is set by the server when it sends).
        body_states: one BodyState per StreamModel.bodies entry (tracked rigid bodies).
    """

    frame_number: int
    markers_world_mm: np.ndarray
    marker_flags: np.ndarray
    reproj_px: np.ndarray
    unlabeled_world_mm: np.ndarray
    R_world_from_body: np.ndarray | None
    r_BC_mm: np.ndarray | None
    body_fit_rms_mm: float
    stamps: Stamps
    device_values: dict = field(default_factory=dict)
    body_states: tuple[BodyState, ...] = ()

    def __post_init__(self):
        check_shape("markers_world_mm", self.markers_world_mm, (None, 3))
        n = len(self.markers_world_mm)
        check_shape("marker_flags", self.marker_flags, (n,))
        check_shape("reproj_px", self.reproj_px, (n,))
        check_shape("unlabeled_world_mm", self.unlabeled_world_mm, (None, 3))
        if (self.R_world_from_body is None) != (self.r_BC_mm is None):
            raise ShapeError("R_world_from_body and r_BC_mm: give both or neither")
        if self.R_world_from_body is not None:
            check_shape("R_world_from_body", self.R_world_from_body, (3, 3))
            check_shape("r_BC_mm", self.r_BC_mm, (3,))

    @staticmethod
    def from_result(result: FrameResult, frame_number: int, stamps: Stamps,
                    device_values: dict | None = None) -> StreamFrame:
        """The stream frame of one tracker result."""
        body = result.body_frame
        return StreamFrame(
            int(frame_number), result.points_world_mm, result.flags, result.reproj_px,
            np.asarray(result.unlabeled_world_mm, dtype=np.float64).reshape(-1, 3),
            None if body is None else body.R_world_from_body,
            None if body is None else body.r_BC_mm,
            np.nan if body is None else float(body.fit_rms_mm), stamps, dict(device_values or {}))


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (4,) unit quaternion (qx, qy, qz, qw), qw >= 0.

    Shepperd's method: the largest of the four squared components is taken from the
    diagonal, the others from the off-diagonal sums, so no branch divides by a small number.
    """
    check_shape("R", R, (3, 3))
    R = np.asarray(R, dtype=np.float64)
    t = np.trace(R)
    diag = np.diag(R)
    k = int(np.argmax([t, *diag]))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + t)  # s = 4 qw
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])  # s = 4 qx
        q = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])  # s = 4 qy
        q = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])  # s = 4 qz
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def rotation_from_quaternion(q_xyzw) -> np.ndarray:
    """(4,) quaternion (qx, qy, qz, qw), any norm > 0 -> (3, 3) rotation."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    check_shape("q_xyzw", q, (4,))
    norm = np.linalg.norm(q)
    if not (np.isfinite(norm) and norm > 0):
        raise ShapeError(f"q_xyzw: expected a finite non-zero quaternion, found {q.tolist()}")
    x, y, z, w = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
