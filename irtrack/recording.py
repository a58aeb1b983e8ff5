"""Rerun recordings of the tracker and the closed loop.

Entity tree (world units mm, z up; cameras in OpenCV's RDF convention):

    world/cameras/<name>                Transform3D (pose) + Pinhole (real K, size)
    world/cameras/<name>/image          JPEG-encoded frames at a reduced rate
    world/cameras/<name>/detections     Points2D: blob centroids (merged/split in orange)
    world/cameras/<name>/reprojected    Points2D: labeled 3-D markers projected back
    world/markers/labeled               Points3D with marker names
    world/markers/unlabeled             Points3D: triangulated but unlabeled (ghosts)
    world/wing/trailing_edge            LineStrips3D through the trailing-edge LEDs
    world/wing/body_frame               Transform3D + TransformAxes3D: F_B
    series/<group>/<name>               Scalars on the sim_time timeline
    events                              TextLog: faults found (a camera out of its calibration)

Timelines: `sim_time` (seconds of simulated/recorded time) and `frame` (camera
frame index). Time series are sent as columns in one call each
(`rr.send_columns`), so a long run costs little to record.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from irtrack.detections import FLAG_MERGED, FLAG_SPLIT
from irtrack.files import check_output, commit, discard, temporary_path
from irtrack.rig import Rig

LABELED_COLOR = (60, 200, 80)
UNLABELED_COLOR = (230, 40, 40)
DETECTION_COLOR = (80, 160, 255)
FLAGGED_COLOR = (255, 150, 0)
REPROJECTED_COLOR = (60, 200, 80)
WEB_VIEWER_PORT = 9090
GRPC_PORT = 9876


class Recorder:
    """A Rerun recording stream with irtrack's entity layout.

    Args:
        rrd_path: file to write (its folder is created), or None for no file. The stream
            goes to a temporary file beside it that `close` renames into place (an existing
            recording kept as <name>.bak) and `abort` removes, so a failed or interrupted
            run leaves no partial recording.
        spawn: also stream to a native viewer started on this machine.
        serve_web: also stream to a web viewer served on 127.0.0.1 only
            (`rerun --serve-web --bind 127.0.0.1`, ports 9876 and 9090).
        application_id: Rerun application id.
    """

    def __init__(
        self,
        rrd_path: str | Path | None,
        *,
        spawn: bool = False,
        serve_web: bool = False,
        application_id: str = "irtrack",
    ):
        self.rrd_path = None if rrd_path is None else Path(rrd_path)
        self.rec = rr.RecordingStream(application_id)
        self._server: subprocess.Popen | None = None
        self._cameras: list[str] = []
        sinks = []
        self._tmp = None
        if self.rrd_path is not None:
            check_output(self.rrd_path, "recording")
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp = temporary_path(self.rrd_path)
            sinks.append(rr.FileSink(str(self._tmp)))
        if serve_web:
            self._server = _start_web_viewer()
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy"))
        if spawn:
            self.rec.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        if sinks:
            self.rec.set_sinks(*sinks)
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    # -- time
    def set_frame(self, frame: int, sim_time_s: float) -> None:
        self.rec.set_time("frame", sequence=int(frame))
        self.rec.set_time("sim_time", duration=float(sim_time_s))

    # -- static content
    def log_rig(self, rig: Rig, image_plane_mm: float = 300.0) -> None:
        """Every camera as Transform3D (x_cam = R X + t) + Pinhole (K, size)."""
        self._cameras = rig.names
        for cam in rig:
            path = f"world/cameras/{cam.name}"
            self.rec.log(path, rr.Transform3D(
                translation=cam.tvec_mm, mat3x3=cam.R_camera_from_world,
                relation=rr.TransformRelation.ChildFromParent), static=True)
            self.rec.log(path, rr.Pinhole(
                image_from_camera=cam.matrix, resolution=list(cam.size_px),
                camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=image_plane_mm),
                static=True)

    # -- per frame
    def log_image(self, camera: str, image: np.ndarray, jpeg_quality: int = 75) -> None:
        """(h, w) uint8 grey frame, JPEG-encoded (~8 ms for 2048 x 2048)."""
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if ok:
            self.rec.log(f"world/cameras/{camera}/image",
                         rr.EncodedImage(contents=data.tobytes(), media_type="image/jpeg"))

    def log_detections(self, camera: str, uv_px: np.ndarray, flags: np.ndarray) -> None:
        """(n, 2) centroids [px] and (n,) flags of one camera."""
        flagged = (np.asarray(flags) & (FLAG_MERGED | FLAG_SPLIT)) != 0
        colors = (np.where(flagged[:, None], FLAGGED_COLOR, DETECTION_COLOR).astype(np.uint8)
                  if flagged.any() else DETECTION_COLOR)
        self.rec.log(f"world/cameras/{camera}/detections",
                     rr.Points2D(uv_px, colors=colors, radii=4.0))

    def log_reprojected(self, camera: str, uv_px: np.ndarray) -> None:
        """(n, 2) labeled markers projected into one camera [px] (names are on the 3-D
        markers; 2-D labels would double the cost of a frame)."""
        ok = np.all(np.isfinite(uv_px), axis=1)
        self.rec.log(f"world/cameras/{camera}/reprojected",
                     rr.Points2D(uv_px[ok], colors=REPROJECTED_COLOR, radii=7.0))

    def log_markers(self, labeled_world_mm: np.ndarray, labels: list[str],
                    unlabeled_world_mm: np.ndarray) -> None:
        """(n, 3) labeled markers with their names, (k, 3) unlabeled points [mm]."""
        ok = np.all(np.isfinite(labeled_world_mm), axis=1)
        self.rec.log("world/markers/labeled", rr.Points3D(
            labeled_world_mm[ok], labels=[lb for lb, k in zip(labels, ok, strict=True) if k],
            colors=LABELED_COLOR, radii=6.0, show_labels=False))
        self.rec.log("world/markers/unlabeled",
                     rr.Points3D(np.asarray(unlabeled_world_mm).reshape(-1, 3),
                                 colors=UNLABELED_COLOR, radii=8.0))

    def log_wing(self, trailing_edge_world_mm: np.ndarray, R_world_from_body: np.ndarray,
                 r_BC_mm: np.ndarray) -> None:
        """(n_stations, 3) trailing-edge line and the pose of F_B."""
        te = trailing_edge_world_mm[np.all(np.isfinite(trailing_edge_world_mm), axis=1)]
        self.rec.log("world/wing/trailing_edge",
                     rr.LineStrips3D([te], colors=(255, 220, 0), radii=2.0))
        if np.all(np.isfinite(R_world_from_body)) and np.all(np.isfinite(r_BC_mm)):
            self.rec.log("world/wing/body_frame", rr.Transform3D(
                translation=r_BC_mm, mat3x3=R_world_from_body), rr.TransformAxes3D(200.0))

    def log_event(self, text: str, t_s: float, level: str = "WARN") -> None:
        """A text event (e.g. a camera found out of its calibration) at sim_time t_s [s]."""
        self.rec.set_time("sim_time", duration=float(t_s))
        self.rec.log("events", rr.TextLog(text, level=level))

    # -- series
    def log_series(self, path: str, t_s: np.ndarray, values: np.ndarray,
                   names: list[str] | None = None) -> None:
        """Time series on sim_time: t_s (n,), values (n,) or (n, k) -> series/<path>/<name>."""
        values = np.asarray(values, dtype=np.float64)
        values = values[:, None] if values.ndim == 1 else values
        names = names or [str(i) for i in range(values.shape[1])]
        for k, name in enumerate(names):
            entity = f"series/{path}/{name}"
            self.rec.log(entity, rr.SeriesLines(names=name), static=True)
            rr.send_columns(entity, indexes=[rr.TimeColumn("sim_time", duration=t_s)],
                            columns=rr.Scalars.columns(scalars=values[:, k]),
                            recording=self.rec)

    def blueprint(self, series_groups: list[str]) -> rrb.Blueprint:
        """3-D view and one 2-D view per camera on the left; one plot per group right."""
        cams = [rrb.Spatial2DView(origin=f"/world/cameras/{n}", name=n) for n in self._cameras]
        plots = [rrb.TimeSeriesView(origin=f"/series/{g}", name=g) for g in series_groups]
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(rrb.Spatial3DView(origin="/world", name="rig and wing"),
                             rrb.Grid(*cams), row_shares=[3, 2]),
                rrb.Vertical(*plots),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )

    def close(self, series_groups: list[str] | None = None) -> None:
        """Send the blueprint, flush and close every sink (a web viewer keeps serving); the
        recording file takes its name."""
        self.rec.send_blueprint(self.blueprint(series_groups or []))
        self.rec.flush()
        self.rec.disconnect()
        if self._tmp is not None:
            commit(self._tmp, self.rrd_path, "recording")
            self._tmp = None

    def abort(self) -> None:
        """Stop recording and remove the unfinished file (a failed or interrupted run)."""
        self.rec.disconnect()
        if self._tmp is not None:
            discard(self._tmp)
            self._tmp = None

    def serve_until_interrupted(self) -> None:
        """Keep the 127.0.0.1 web viewer up until Ctrl-C, then stop it."""
        if self._server is None:
            return
        try:
            self._server.wait()
        except KeyboardInterrupt:
            pass
        finally:
            self._server.terminate()


def rerun_executable() -> str | None:
    """The `rerun` command of this environment (beside the interpreter), else on PATH."""
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.exists() else shutil.which("rerun")


def _start_web_viewer() -> subprocess.Popen:
    """`rerun --serve-web` bound to 127.0.0.1 (the SDK's own server binds 0.0.0.0)."""
    exe = rerun_executable()
    if exe is None:
        raise RuntimeError("the `rerun` command is not installed; pip install rerun-sdk")
    proc = subprocess.Popen(
        [exe, "--serve-web", "--bind", "127.0.0.1", "--port", str(GRPC_PORT),
         "--web-viewer-port", str(WEB_VIEWER_PORT)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.0)  # let the server bind before the SDK connects
    return proc
