"""Rerun recordings of the tracker and the closed loop.

Entity tree (world units mm, z up; cameras in OpenCV's RDF convention):

    world/cameras/<name>                Transform3D (pose) + Pinhole (real K, size; grey frustum)
    world/cameras/<name>/image          the frame for display (recording_style.display_image:
                                        1/4 resolution, max-pooled, PNG), scaled back onto the
                                        sensor's pixels by a static Transform3D
    world/cameras/<name>/detections     Points2D: blob centroids, small dots of a fixed screen
                                        size drawn on top (merged/split in orange)
    world/cameras/<name>/reprojected    Boxes2D: squares around the labeled 3-D markers
                                        projected back (the blob and its detection show inside)
    world/markers/labeled               Points3D: every labeled marker, with its name
    world/markers/named                 Points3D: the markers whose names are shown (wing box)
    world/markers/unlabeled             Points3D: triangulated but unlabeled (ghosts)
    world/wing/trailing_edge            LineStrips3D through the trailing-edge LEDs
    world/wing/body_frame               Transform3D + TransformAxes3D: F_B
    series/<group>/<entity>             Scalars on sim_time; SeriesLines with the legend name,
                                        colour and width of each series (recording_style)
    phases/<lane>                       StateChange on sim_time (warm-up, disturbance, faults)
    events                              TextLog: faults found (a camera out of its calibration)
    description                         TextDocument (markdown): what the run was

Timelines: `sim_time` (seconds of simulated/recorded time) and `frame` (camera
frame index). Time series are sent as columns in one call each
(`rr.send_columns`), so a long run costs little to record. The blueprint (``blueprint``) lays
out the 3-D view framed on the wing, the camera views framed on the LEDs, the description, one
plot per series group (named with its unit) and the phases.

A recording file is written to a temporary file beside it and renamed into place by
`Recorder.close` (`abort` removes it). Within `held_recordings()` close leaves the finished
file at its temporary path for the caller to commit with the run's other outputs, and
leaving the block aborts every recorder opened in it that is still open: a command stopped
by Ctrl-C, SIGTERM or an error leaves no partial recording.
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from irtrack.io.recording_style import (
    DISPLAY_POOL,
    PALETTE,
    REPROJECTION_HALF_PX,
    SeriesStyle,
    bounds_from_points,
    display_image,
    eye_from_points,
)
from irtrack.records.detections import FLAG_MERGED, FLAG_SPLIT
from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import check_output, commit, discard, temporary_path
from irtrack.records.rig import Rig

LABELED_COLOR = (60, 200, 80)
NAMED_COLOR = (200, 60, 20)
UNLABELED_COLOR = (230, 40, 40)
DETECTION_COLOR = (80, 160, 255)
FLAGGED_COLOR = (255, 150, 0)
REPROJECTED_COLOR = (60, 200, 80)
FRUSTUM_COLOR = (140, 140, 140)
WEB_VIEWER_PORT = 9090
GRPC_PORT = 9876
_OPEN: list[Recorder] = []  # recorders neither closed nor aborted, oldest first
_HELD: list[list[tuple[Path, Path]]] = []  # the (temporary, target) lists of held_recordings


@contextlib.contextmanager
def held_recordings() -> Iterator[list[tuple[Path, Path]]]:
    """Within the block `Recorder.close` renames no recording into place: it appends
    (finished temporary file, target path) to the list yielded, for the caller to commit
    with its other outputs (e.g. files.Outputs.write(target, move_from(temporary))). On
    leaving the block, however it is left, a recorder opened in it and still open is aborted
    and a listed temporary file that is still there is removed."""
    held: list[tuple[Path, Path]] = []
    before = list(_OPEN)
    _HELD.append(held)
    try:
        yield held
    finally:
        _HELD.remove(held)
        for recorder in [r for r in _OPEN if r not in before]:
            recorder.abort()
        for tmp, _ in held:
            discard(tmp)


def move_from(finished: Path):
    """A writer for file_safety.atomic_write / Outputs.write that moves the finished file
    `finished` (in the target's folder) onto the writer's temporary path."""
    def move(tmp: Path) -> None:
        Path(finished).replace(tmp)
    return move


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
        # a file alone is written in few large chunks (the viewer loads them much faster than
        # thousands of small ones); a live viewer gets the SDK's default, low-latency batches
        batching = None if spawn or serve_web else rr.ChunkBatcherConfig(
            flush_tick=5.0, flush_num_bytes=8 << 20, flush_num_rows=1 << 20)
        self.rec = rr.RecordingStream(application_id, batcher_config=batching)
        self._server: subprocess.Popen | None = None
        self._rig: Rig | None = None
        self._cameras: list[str] = []
        self._views: dict[str, dict] = {}  # series group -> title, y range, tab partner
        self._wing_world_mm: np.ndarray | None = None  # the first frame's markers, for framing
        self._named_world_mm: np.ndarray | None = None
        self._has_phases = self._has_description = self._has_events = False
        sinks = []
        self._tmp = None
        if self.rrd_path is not None:
            check_output(self.rrd_path, "recording")
        _OPEN.append(self)
        try:
            if self.rrd_path is not None:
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
        except BaseException:  # no viewer, a folder that cannot be made, Ctrl-C: no file
            self.abort()
            raise

    # -- time
    def set_frame(self, frame: int, sim_time_s: float) -> None:
        self.rec.set_time("frame", sequence=int(frame))
        self.rec.set_time("sim_time", duration=float(sim_time_s))

    # -- static content
    def log_rig(self, rig: Rig, image_plane_mm: float = 120.0) -> None:
        """Every camera as Transform3D (x_cam = R X + t) + Pinhole (K, size; a short grey
        frustum in 3-D), and the scale that puts its display image on the sensor's pixels."""
        self._rig = rig
        self._cameras = rig.names
        for cam in rig:
            path = f"world/cameras/{cam.name}"
            self.rec.log(path, rr.Transform3D(
                translation=cam.tvec_mm, mat3x3=cam.R_camera_from_world,
                relation=rr.TransformRelation.ChildFromParent), static=True)
            self.rec.log(path, rr.Pinhole(
                image_from_camera=cam.matrix, resolution=list(cam.size_px),
                camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=image_plane_mm,
                color=FRUSTUM_COLOR), static=True)
            self.rec.log(f"{path}/image", rr.Transform3D(scale=float(DISPLAY_POOL)), static=True)

    def log_description(self, markdown: str) -> None:
        """The text document that says what the run was (shown beside the camera views)."""
        self._has_description = True
        self.rec.log("description", rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN),
                     static=True)

    # -- per frame
    def log_image(self, camera: str, image) -> None:
        """A camera frame ((h, w) uint8/uint16 array or ObjectFrame) for display: reduced by
        recording_style.display_image and PNG-encoded (a dark frame with its LEDs: ~1.5 kB,
        where a JPEG of the sparse bright spots takes 4x that)."""
        small = display_image(image)
        ok, data = cv2.imencode(".png", small, [cv2.IMWRITE_PNG_COMPRESSION, 6])
        if ok:
            self.rec.log(f"world/cameras/{camera}/image",
                         rr.EncodedImage(contents=data.tobytes(), media_type="image/png",
                                         draw_order=-10.0))

    def log_detections(self, camera: str, uv_px: np.ndarray, flags: np.ndarray) -> None:
        """(n, 2) centroids [px] and (n,) flags of one camera: dots of 1 ui point on top."""
        flagged = (np.asarray(flags) & (FLAG_MERGED | FLAG_SPLIT)) != 0
        colors = (np.where(flagged[:, None], FLAGGED_COLOR, DETECTION_COLOR).astype(np.uint8)
                  if flagged.any() else DETECTION_COLOR)
        self.rec.log(f"world/cameras/{camera}/detections",
                     rr.Points2D(uv_px, colors=colors, radii=rr.Radius.ui_points(1.0),
                                 draw_order=30.0))

    def log_reprojected(self, camera: str, uv_px: np.ndarray) -> None:
        """(n, 2) labeled markers projected into one camera [px], as squares around the blobs
        (names are on the 3-D markers; 2-D labels would double the cost of a frame)."""
        uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
        uv = uv[np.all(np.isfinite(uv), axis=1)]
        self.rec.log(f"world/cameras/{camera}/reprojected",
                     rr.Boxes2D(centers=uv, half_sizes=np.full_like(uv, REPROJECTION_HALF_PX),
                                colors=REPROJECTED_COLOR, radii=rr.Radius.ui_points(0.6),
                                draw_order=20.0))

    def log_markers(self, labeled_world_mm: np.ndarray, labels: list[str],
                    unlabeled_world_mm: np.ndarray, named: tuple[int, ...] = ()) -> None:
        """(n, 3) labeled markers with their names, (k, 3) unlabeled points [mm]; the markers
        at the indices `named` (e.g. the wing box) also with their names shown."""
        labeled_world_mm = np.asarray(labeled_world_mm, dtype=np.float64).reshape(-1, 3)
        ok = np.all(np.isfinite(labeled_world_mm), axis=1)
        if self._wing_world_mm is None and ok.sum() >= 3:
            self._wing_world_mm = labeled_world_mm[ok].copy()
            if named and ok[list(named)].all():
                self._named_world_mm = labeled_world_mm[list(named)].copy()
        self.rec.log("world/markers/labeled", rr.Points3D(
            labeled_world_mm[ok], labels=[lb for lb, k in zip(labels, ok, strict=True) if k],
            colors=LABELED_COLOR, radii=6.0, show_labels=False))
        if named:
            idx = [i for i in named if ok[i]]
            self.rec.log("world/markers/named", rr.Points3D(
                labeled_world_mm[idx], labels=[labels[i] for i in idx], colors=NAMED_COLOR,
                radii=9.0, show_labels=True))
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
        self._has_events = True
        self.rec.set_time("sim_time", duration=float(t_s))
        self.rec.log("events", rr.TextLog(text, level=level))

    # -- series and phases
    def series_view(self, group: str, title: str,
                    y_range: tuple[float, float] | None = None, beside: str | None = None,
                    share: float = 2.0) -> None:
        """Name the plot of series/<group>, e.g. 'z3 [mm]'; y_range: its initial y axis (the
        data's range when None); beside: another group whose plot it shares a tab set with;
        share: its height against the other plots' (the phases take 1.5)."""
        self._views[group] = {"title": title, "y_range": y_range, "beside": beside,
                              "share": share}

    def log_series(self, path: str, t_s: np.ndarray, values: np.ndarray,
                   names: list[str] | None = None, *, styles: list[SeriesStyle] | None = None,
                   entities: list[str] | None = None) -> None:
        """Time series on sim_time: t_s (n,), values (n,) or (n, k) -> series/<path>/<entity>.

        styles: legend name, colour and width of each of the k series (default: `names`, or
        their index, in the palette's colours by index); entities: the entity names under
        `path` (default: the legend names with spaces as underscores)."""
        values = np.asarray(values, dtype=np.float64)
        values = values[:, None] if values.ndim == 1 else values
        k_series = values.shape[1]
        if styles is None:
            names = names or [str(i) for i in range(k_series)]
            styles = [SeriesStyle(n, PALETTE[i % len(PALETTE)]) for i, n in enumerate(names)]
        entities = entities or [st.name.replace(" ", "_") for st in styles]
        if not len(styles) == len(entities) == k_series:
            raise ValueError(f"log_series {path!r}: {k_series} series but {len(styles)} styles"
                             f" and {len(entities)} entity names")
        for k, (style, leaf) in enumerate(zip(styles, entities, strict=True)):
            entity = f"series/{path}/{leaf}"
            self.rec.log(entity, rr.SeriesLines(names=style.name, colors=style.color,
                                                widths=style.width), static=True)
            rr.send_columns(entity, indexes=[rr.TimeColumn("sim_time", duration=t_s)],
                            columns=rr.Scalars.columns(scalars=values[:, k]),
                            recording=self.rec)

    def log_phases(self, lane: str, changes: list[tuple[float, str]],
                   colors: dict[str, tuple[int, int, int]] | None = None) -> None:
        """The states of one lane of the phases view (e.g. 'controller': warm-up, then the
        law) as (time [s], state) changes in time order; colors: state -> RGB."""
        self._has_phases = True
        states = list(dict.fromkeys(state for _, state in changes))
        colors = colors or {}
        self.rec.log(f"phases/{lane}", rr.StateConfiguration(
            values=states, labels=states,
            colors=[colors.get(st, PALETTE[i % len(PALETTE)]) for i, st in enumerate(states)]),
            static=True)
        for t_s, state in changes:
            self.rec.set_time("sim_time", duration=float(t_s))
            self.rec.log(f"phases/{lane}", rr.StateChange(state=state))

    def blueprint(self, series_groups: list[str] | None = None) -> rrb.Blueprint:
        """Left: the 3-D view (eye from the wing's markers of the first frame), the camera views
        (framed on the LEDs) and the description; right: one plot per series group (the
        groups named by ``series_view`` when None), then the phases and the events. Panels
        collapsed (the top bar hidden), time on sim_time at the newest data."""
        groups = list(self._views) if series_groups is None else list(series_groups)
        cams = [rrb.Spatial2DView(origin=f"/world/cameras/{n}", name=f"{n} [px]",
                                  visual_bounds=self._camera_bounds(n)) for n in self._cameras]
        if self._has_description:
            cams.append(rrb.TextDocumentView(origin="/description", name="this run"))
        hidden = [f"- /world/cameras/{n}/{child}/**" for n in self._cameras
                  for child in ("image", "detections", "reprojected")]
        eye = None
        if self._wing_world_mm is not None:
            centres = (None if self._rig is None else
                       np.array([-c.R_camera_from_world.T @ c.tvec_mm for c in self._rig]))
            position, target = eye_from_points(self._wing_world_mm, self._named_world_mm,
                                               centres)
            eye = rrb.EyeControls3D(position=position, look_target=target, eye_up=[0, 0, 1])
        three_d = rrb.Spatial3DView(origin="/world", name="rig and wing [mm]",
                                    contents=["+ /world/**", *hidden], eye_controls=eye)
        plots, shares = self._plots(groups)
        if self._has_phases:
            plots.append(rrb.StateTimelineView(origin="/phases", name="phases"))
            shares.append(1.5)
        if self._has_events:
            plots.append(rrb.TextLogView(origin="/events", name="events"))
            shares.append(1.0)
        left = rrb.Vertical(three_d, rrb.Grid(*cams), row_shares=[5, 4])
        parts = [rrb.Horizontal(left, rrb.Vertical(*plots, row_shares=shares),
                                column_shares=[11, 9])] if plots else [left]
        return rrb.Blueprint(
            *parts,
            rrb.TopPanel(state="hidden"),
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state="collapsed", timeline="sim_time", play_state="following"),
        )

    def _plots(self, groups: list[str]) -> tuple[list, list[float]]:
        """One time-series view per group (a group 'beside' another in a tab set with it)."""
        views, tabs = {}, {}
        for g in groups:
            v = self._views.get(g, {})
            axis = None if v.get("y_range") is None else rrb.ScalarAxis(range=v["y_range"])
            views[g] = rrb.TimeSeriesView(origin=f"/series/{g}", name=v.get("title", g),
                                          axis_y=axis)
        out = []
        for g in groups:
            partner = self._views.get(g, {}).get("beside")
            if partner in views:
                tabs.setdefault(partner, []).append(views[g])
            else:
                out.append(g)
        plots = [rrb.Tabs(views[g], *tabs[g]) if g in tabs else views[g] for g in out]
        return plots, [float(self._views.get(g, {}).get("share", 2.0)) for g in out]

    def _camera_bounds(self, camera: str) -> rrb.VisualBounds2D | None:
        """The part of a camera's image that holds the first frame's markers (with a margin)."""
        if self._rig is None or self._wing_world_mm is None:
            return None
        cam = self._rig[camera]
        box = bounds_from_points(cam.project(self._wing_world_mm), cam.size_px)
        return None if box is None else rrb.VisualBounds2D(x_range=box[0], y_range=box[1])

    def close(self, series_groups: list[str] | None = None) -> None:
        """Send the blueprint (plots of `series_groups`, default those named by series_view),
        flush and close every sink (a web viewer keeps serving); the recording file takes its
        name (within held_recordings: it is listed there, finished, under its temporary
        name)."""
        self.rec.send_blueprint(self.blueprint(series_groups))
        self.rec.flush()
        self.rec.disconnect()
        if self in _OPEN:
            _OPEN.remove(self)
        if self._tmp is not None:
            if _HELD:
                _HELD[-1].append((self._tmp, self.rrd_path))
            else:
                commit(self._tmp, self.rrd_path, "recording")
            self._tmp = None

    def abort(self) -> None:
        """Stop recording and remove the unfinished file (a failed or interrupted run), and
        stop a web viewer this recorder started."""
        if self in _OPEN:
            _OPEN.remove(self)
        try:
            self.rec.disconnect()
        finally:
            if self._tmp is not None:
                discard(self._tmp)
                self._tmp = None
            if self._server is not None:
                self._server.terminate()
                self._server = None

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
        raise ConfigError("--serve-web needs the `rerun` command, which is not installed here:"
                          " pip install rerun-sdk, or record to a file with --rrd")
    proc = subprocess.Popen(
        [exe, "--serve-web", "--bind", "127.0.0.1", "--port", str(GRPC_PORT),
         "--web-viewer-port", str(WEB_VIEWER_PORT)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.0)  # let the server bind before the SDK connects
    return proc
