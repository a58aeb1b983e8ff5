"""Tracking results against a dataset's truth files, when the dataset has them.

irtrack-synth writes beside the frames `truth_markers.csv` (frame, time_s, marker, x_mm, y_mm,
z_mm: every marker's true position in F_C) and, for the wing, `truth_wing.csv` (frame, time_s,
z1_mm..z12_mm, theta_deg, phi_deg, psi_deg, r_x_mm, r_y_mm, r_z_mm): the same columns and units
as irtrack-track's wing CSV (irtrack.io.export.wing_columns), plus F_B's origin. A recording of a
real rig has no such files, and `truth_error` then returns None.

Figures (`truth_error`), over the frames both have (a marker-frame the tracker lost counts as
missing, never as an error):
    marker_rms_mm, marker_max_mm: |tracked - true| of the 3-D positions [mm];
    labeled: share of true marker-frames the tracker gave a position;
    labeled_correctly: share within CORRECT_MM of the truth;
    within_std_interval_95: share of the measured coordinates (x, y, z of every marker-frame
      with a reported std) whose 95 % interval (+-1.96 std) holds the truth (~0.95 when the
      std is honest; the calibration's own error is not in it);
    z_rms_mm: z1..z12 error [mm] (against the scene's nominal shape, or the
      --baseline-frames capture); euler_max_abs_deg: largest error of F_B's Euler angles.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from irtrack.records.errors import FrameError
from irtrack.records.file_safety import read_text
from irtrack.records.markers import MarkerLayout

CORRECT_MM = 1.0  # a tracked marker this close to its true position carries the right label
TRUTH_MARKERS = "truth_markers.csv"
TRUTH_WING = "truth_wing.csv"
EULER = ("theta_deg", "phi_deg", "psi_deg")


def _rows(path: Path) -> list[dict]:
    return list(csv.DictReader(io.StringIO(read_text(path, "truth file", FrameError))))


def _num(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def truth_error(folder: Path, results: Sequence, layout: MarkerLayout) -> dict | None:
    """The figures of the module doc for `results` (pipeline.FrameResult, numbered by the
    dataset's frames) against `folder`'s truth files; None when it has no truth_markers.csv.
    FrameError naming the file when a truth file is unreadable or lacks a column."""
    folder = Path(folder)
    if not (folder / TRUTH_MARKERS).is_file():
        return None
    try:
        truth = {(int(r["frame"]), r["marker"]): [_num(r[k]) for k in ("x_mm", "y_mm", "z_mm")]
                 for r in _rows(folder / TRUTH_MARKERS)}
        wing = ({int(r["frame"]): r for r in _rows(folder / TRUTH_WING)}
                if (folder / TRUTH_WING).is_file() else {})
        stations = [f"z{i}_mm" for i in range(1, layout.n_stations + 1)]
        z_true = {f: np.array([_num(r[k]) for k in stations]) for f, r in wing.items()}
        e_true = {f: np.array([_num(r[k]) for k in EULER]) for f, r in wing.items()}
    except (KeyError, ValueError) as exc:
        raise FrameError(f"truth files of {folder} lack a column or hold a bad number ({exc});"
                         " write the dataset again with irtrack-synth") from exc
    by_frame = {r.frame: r for r in results}
    std = {f: getattr(r, "position_std_mm", None) for f, r in by_frame.items()}
    errors, z, n_true = [], [], 0
    for (frame, name), xyz in truth.items():
        if frame not in by_frame or name not in layout.names:
            continue
        n_true += 1
        i = layout.names.index(name)
        p = by_frame[frame].points_world_mm[i]
        if np.all(np.isfinite(p)):
            errors.append(float(np.linalg.norm(p - np.asarray(xyz))))
            s = None if std[frame] is None else std[frame][i]
            if s is not None and np.all(np.isfinite(s) & (s > 0)):
                z.append((p - np.asarray(xyz)) / s)
    err = np.asarray(errors)
    doc = {"source": TRUTH_MARKERS, "marker_frames": n_true,
           "marker_rms_mm": float(np.sqrt(np.mean(err ** 2))) if err.size else None,
           "marker_max_mm": float(err.max()) if err.size else None,
           "labeled": err.size / n_true if n_true else None,
           "labeled_correctly": float(np.sum(err < CORRECT_MM)) / n_true if n_true else None,
           "within_std_interval_95": float(np.mean(np.abs(np.asarray(z)) < 1.959964))
           if z else None}
    frames = [f for f in z_true if f in by_frame]
    if frames:
        dz = np.concatenate([by_frame[f].z_mm - z_true[f] for f in frames])
        de = np.concatenate([np.asarray(by_frame[f].shape.euler_deg) - e_true[f]
                             for f in frames])
        doc.update(source=f"{TRUTH_MARKERS}, {TRUTH_WING}",
                   z_rms_mm=float(np.sqrt(np.nanmean(dz ** 2))) if np.isfinite(dz).any()
                   else None,
                   euler_max_abs_deg=float(np.nanmax(np.abs(de))) if np.isfinite(de).any()
                   else None)
    return doc
