"""What the body tracker writes: the poses CSV, C3D of the bodies' markers, a summary, and
the Rerun entities (axes and trails).

Poses CSV, one row per frame and body (`POSE_COLUMNS`): the pivot's position [mm] and the
orientation R_world_from_body as a unit quaternion (w >= 0) in the world frame, the RMS
marker residual [mm], the markers used; then the status (irtrack.bodies.track.STATUSES) and
the SDs of position [mm] and rotation [deg] from the marker residuals. Pose columns are
empty unless the status is "tracked".
"""

from __future__ import annotations

import csv
from collections.abc import Sequence

import numpy as np

from irtrack.bodies.track import STATUSES, BodyFrameResult
from irtrack.io.export import _emit, _num, write_c3d_points
from irtrack.io.files import Outputs
from irtrack.records.marker_set import MarkerSet

POSE_COLUMNS = ("frame", "body", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz", "residual_mm",
                "markers_used", "status", "position_sd_mm", "rotation_sd_deg")
TRAIL_FRAMES = 250  # frame sets of trail behind each body in the Rerun recording


def write_poses_csv(path, results: Sequence[BodyFrameResult],
                    outputs: Outputs | None = None) -> None:
    def write(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(POSE_COLUMNS)
            for r in results:
                for b in r.bodies:
                    sd_p = np.sqrt(np.trace(b.cov_position_mm2) / 3)
                    sd_r = np.degrees(np.sqrt(np.trace(b.cov_rotation_rad2) / 3))
                    w.writerow([r.frame, b.name, *(_num(v) for v in b.position_mm),
                                *(_num(v, "{:.9f}") for v in b.quaternion_wxyz),
                                _num(b.residual_mm), b.markers_used, b.status, _num(sd_p),
                                _num(sd_r)])
    _emit(path, write, "poses CSV", outputs)


def marker_tracks(results: Sequence[BodyFrameResult], sets: Sequence[MarkerSet]):
    """(labels (n,) "body/marker", points (n_frames, n, 3) [mm] NaN where not used,
    residuals (n_frames, n) [mm]) of every rigid marker of every body."""
    labels = [f"{s.name}/{m}" for s in sets for m in s.names]
    pts = np.full((len(results), len(labels), 3), np.nan)
    res = np.full((len(results), len(labels)), np.nan)
    for f, r in enumerate(results):
        col = 0
        for s, b in zip(sets, r.bodies, strict=True):
            k = b.point_of_marker
            if b.valid:
                used = np.flatnonzero(k >= 0)
                pts[f, col + used] = r.points_world_mm[k[used]]
                fitted = s.body_mm[used] @ b.R_world_from_body.T + (
                    b.position_mm - b.R_world_from_body @ s.pivot_mm)
                res[f, col + used] = np.linalg.norm(fitted - pts[f, col + used], axis=1)
            col += len(s)
    return labels, pts, res


def write_bodies_c3d(path, results, sets, frame_rate_hz: float,
                     outputs: Outputs | None = None) -> None:
    """C3D of the bodies' markers, labeled "body/marker" (irtrack.io.export.write_c3d_points)."""
    labels, pts, res = marker_tracks(results, sets)
    write_c3d_points(path, labels, pts, res, frame_rate_hz, outputs)


def bodies_summary(results: Sequence[BodyFrameResult], extra: dict | None = None) -> dict:
    """Per body: frame sets of each status (track.STATUSES), mean residual; tracker host
    time."""
    names = [b.name for b in results[0].bodies] if results else []
    per = {}
    for i, n in enumerate(names):
        status = [r.bodies[i].status for r in results]
        res = [r.bodies[i].residual_mm for r in results if r.bodies[i].valid]
        per[n] = {s: status.count(s) for s in STATUSES}
        per[n]["mean_residual_mm"] = float(np.mean(res)) if res else None
    ms = np.array([r.timing_s for r in results]) * 1e3
    return {"frames": len(results), "bodies": per,
            "tracker_ms_p50": float(np.median(ms)) if len(ms) else None,
            "tracker_ms_p99": float(np.percentile(ms, 99)) if len(ms) else None,
            **(extra or {})}


def log_bodies(recorder, result: BodyFrameResult, trails: dict) -> None:
    """One frame set's bodies in a Recorder: axes at each tracked pose, its markers, and a
    trail of its last TRAIL_FRAMES positions; `trails` (name -> list) is kept by the caller."""
    import rerun as rr

    rec = recorder.rec
    for b in result.bodies:
        trail = trails.setdefault(b.name, [])
        path = f"world/bodies/{b.name}"
        if b.valid:
            trail.append(b.position_mm.copy())
            del trail[:-TRAIL_FRAMES]
            rec.log(path, rr.Transform3D(translation=b.position_mm,
                                         mat3x3=b.R_world_from_body), rr.TransformAxes3D(40.0))
            k = b.point_of_marker
            rec.log(f"world/body_markers/{b.name}",
                    rr.Points3D(result.points_world_mm[k[k >= 0]], radii=4.0))
        rec.log(f"world/trails/{b.name}", rr.LineStrips3D([np.array(trail).reshape(-1, 3)],
                                                          radii=1.0))
