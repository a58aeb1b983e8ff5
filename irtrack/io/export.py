"""Writers of tracking results: markers CSV, wing CSV, C3D, JSON summary.

Markers CSV columns: frame, time_s, marker, x_mm, y_mm, z_mm, reproj_px, n_views,
flags, x_std_mm, y_std_mm, z_std_mm (F_C world frame; empty cells where unknown, flags as
'predicted|lost' text; the stds from the marker's views and the set's residuals,
FrameResult.position_std_mm, empty for a marker not measured this set).
Wing CSV columns: frame, time_s, z1_mm..z12_mm, theta_deg, phi_deg, psi_deg (the columns and
units of a synthetic dataset's truth_wing.csv).
C3D: one point per marker, residual = reprojection error [px] (the format's -1
marks a missing sample), camera mask = bits of the cameras used is not known
per marker here, so it is 0; opens in any mocap tool.

`results` is the tracker's FrameResults in frame order (irtrack.pipeline.tracker; read by
their attributes, so that io sits below the pipeline, which reads datasets through it).
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Sequence

import numpy as np

from irtrack.io.files import Outputs
from irtrack.records.detections import FLAG_NAMES
from irtrack.records.file_safety import atomic_write
from irtrack.records.marker_flags import MARKER_FLAG_NAMES, marker_flag_text
from irtrack.records.markers import MarkerLayout

MARKER_COLUMNS = ("frame", "time_s", "marker", "x_mm", "y_mm", "z_mm", "reproj_px", "n_views",
                  "flags", "x_std_mm", "y_std_mm", "z_std_mm")


def _num(x: float, fmt: str = "{:.6f}") -> str:
    return fmt.format(x) if np.isfinite(x) else ""


def _emit(path, write, what: str, outputs: Outputs | None) -> None:
    """Stage in `outputs` (all or nothing with the run's other outputs), else write alone."""
    if outputs is None:
        atomic_write(path, write, what)
    else:
        outputs.write(path, write, what)


def write_markers_csv(path, results: Sequence, layout: MarkerLayout,
                      outputs: Outputs | None = None) -> None:
    """One row per frame set and marker (MARKER_COLUMNS), written atomically."""
    def write(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(MARKER_COLUMNS)
            for r in results:
                std = r.position_std_mm
                for i, name in enumerate(layout.names):
                    x, y, z = r.points_world_mm[i]
                    w.writerow([r.frame, f"{r.time_s:.6f}", name, _num(x), _num(y), _num(z),
                                _num(r.reproj_px[i], "{:.4f}"), int(r.n_views[i]),
                                marker_flag_text(r.flags[i]),
                                *(_num(v, "{:.5f}") for v in std[i])])
    _emit(path, write, "markers CSV", outputs)


def wing_columns(layout: MarkerLayout) -> list[str]:
    return (["frame", "time_s"] + [f"z{i}_mm" for i in range(1, layout.n_stations + 1)]
            + ["theta_deg", "phi_deg", "psi_deg"])


def write_wing_csv(path, results: Sequence, layout: MarkerLayout,
                   outputs: Outputs | None = None) -> None:
    """One row per frame set: z1..z12 [mm] and the Euler angles of F_B [deg], atomically."""
    def write(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(wing_columns(layout))
            for r in results:
                w.writerow([r.frame, f"{r.time_s:.6f}"] + [_num(z) for z in r.z_mm]
                           + [_num(a, "{:.6f}") for a in r.shape.euler_deg])
    _emit(path, write, "wing CSV", outputs)


def write_c3d(path, results: Sequence, layout: MarkerLayout,
              frame_rate_hz: float, outputs: Outputs | None = None) -> None:
    """Labeled trajectories as C3D (float, mm), one point per marker, written atomically."""
    write_c3d_points(path, list(layout.names),
                     np.array([r.points_world_mm for r in results]).reshape(-1, len(layout), 3),
                     np.array([r.reproj_px for r in results]).reshape(-1, len(layout)),
                     frame_rate_hz, outputs)


def write_c3d_points(path, labels: list[str], points_mm: np.ndarray, residual: np.ndarray,
                     frame_rate_hz: float, outputs: Outputs | None = None) -> None:
    """C3D (float, mm) of points_mm (n_frames, n, 3), NaN where unknown, with their labels
    (n,) and residuals (n_frames, n) (NaN -> 0), written atomically."""
    import c3d

    writer = c3d.Writer(point_rate=float(frame_rate_hz), analog_rate=0.0, point_scale=-1.0,
                        point_units="mm  ")
    writer.set_point_labels([n[:30] for n in labels])
    frames = []
    for p, e in zip(points_mm, residual, strict=True):
        pts = np.zeros((len(labels), 5), dtype=np.float32)
        ok = np.isfinite(p[:, 0])
        pts[ok, :3] = p[ok]
        pts[ok, 3] = np.nan_to_num(e[ok], nan=0.0)
        pts[~ok, 3] = -1.0  # C3D's own marker for an invalid sample
        frames.append((pts, np.zeros((0, 0), dtype=np.float32)))
    if frames:
        writer.add_frames(frames)

    def write(tmp):
        with open(tmp, "wb") as f, warnings.catch_warnings():
            warnings.filterwarnings("ignore", "No analog data", UserWarning)  # none by design
            writer.write(f)
    _emit(path, write, "C3D file", outputs)


def latency_percentiles_ms(results: Sequence, skip_acquire: bool = True):
    """(p50, p99) of the per-frame-set host time [ms] (tracking frame sets only by
    default; all when there are none)."""
    t = [r.timing_s["total"] for r in results if not (skip_acquire and r.mode == "acquire")]
    if not t:
        t = [r.timing_s["total"] for r in results]
    if not t:
        return float("nan"), float("nan")
    return float(np.percentile(t, 50) * 1e3), float(np.percentile(t, 99) * 1e3)


def blob_flag_counts(results: Sequence) -> dict:
    """Per camera, how many blobs carry each detection flag (irtrack.records.detections.FLAG_NAMES:
    saturated, merged, edge, split, and the tracker's inconsistent / unclaimed) and the
    blob count, over all frame sets (builds every set's Detections)."""
    out: dict = {}
    for r in results:
        for d in r.detections:
            counts = out.setdefault(d.camera, dict.fromkeys(["blobs", *FLAG_NAMES.values()], 0))
            counts["blobs"] += len(d)
            for bit, name in FLAG_NAMES.items():
                counts[name] += int(np.count_nonzero(d.flags & bit))
    return out


def summary(results: Sequence, layout: MarkerLayout, extra: dict | None = None):
    """JSON-able summary: frames, labeled_fraction (marker-frames with a position,
    bridged ones included), measured_fraction (triangulated), mean_reprojection_px,
    latency_ms_p50/p99 (tracking frame sets), per-stage median times [ms], flag counts."""
    n = len(layout)
    frames = len(results)
    measured = np.array([np.isfinite(r.points_world_mm[:, 0]) for r in results]).reshape(-1, n)
    reproj = np.concatenate([r.reproj_px for r in results]) if results else np.zeros(0)
    p50, p99 = latency_percentiles_ms(results)
    stages = {}
    if results:
        for k in results[0].timing_s:
            stages[k] = float(np.median([r.timing_s[k] for r in results]) * 1e3)
    flags = np.concatenate([r.flags for r in results]) if results else np.zeros(0, np.uint8)
    out = {
        "frames": frames,
        "markers": n,
        "labeled_fraction": float(measured.mean()) if frames else 0.0,
        "measured_fraction": float(np.mean([r.measured for r in results])) if frames else 0.0,
        "mean_reprojection_px": float(np.nanmean(reproj)) if np.isfinite(reproj).any() else None,
        "latency_ms_p50": p50,
        "latency_ms_p99": p99,
        "latency_includes": "host processing per frame set, detections/images to wing shape",
        "stage_ms_median": stages,
        "acquisitions": int(sum(r.mode == "acquire" for r in results)),
        "unlabeled_points": int(sum(len(r.unlabeled_world_mm) for r in results)),
        "flag_counts": {name: int(np.count_nonzero(flags & bit))
                        for bit, name in MARKER_FLAG_NAMES.items()},
    }
    if extra:
        out.update(extra)
    return out
