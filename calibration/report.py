"""Calibration quality report: a printed table and a JSON-able summary.

Reprojection figures are over the inlier observations, with the all-observation
figures beside them (outliers drive the headline number, SPEC.md section 6).
RMS = sqrt(mean |e|^2) and mean = mean |e| of the 2-D error norms |e| [px].
The wand figures come from re-triangulating each wand LED from its inlier
sightings with the final cameras, without any wand constraint, as Motive does:
wand length mean and std [mm], wand score 100 x std / mean, and mean 3-D wand
error = mean |measured - true| end-to-end length [mm].
"""

from __future__ import annotations

import numpy as np

from calibration.calibrate import CalibrationResult
from calibration.sighting_points import triangulate_sightings
from calibration.sightings import Sightings

RATINGS = ("excellent", "great", "good", "fair", "poor")
# upper bounds per rating: mean 3-D wand error [mm], mean reprojection error [px]
WAND_LIMITS_MM = (0.1, 0.3, 0.6, 1.0)
REPROJECTION_LIMITS_PX = (0.15, 0.3, 0.6, 1.0)


def _stats(e: np.ndarray) -> tuple[float, float]:
    if len(e) == 0:
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(e * e))), float(np.mean(e))


def _grade(value: float, limits) -> int:
    if not np.isfinite(value):
        return len(RATINGS) - 1
    return int(np.searchsorted(np.asarray(limits), value, side="right"))


def wand_lengths_mm(result: CalibrationResult, sightings: Sightings) -> np.ndarray:
    """(n_wand_frames,) end-to-end wand lengths re-triangulated from inlier sightings [mm]."""
    obs = result.observations
    uv = np.array(sightings.uv_px)
    out = ~result.inlier
    uv[obs.cam[out], obs.frame[out], obs.point[out]] = np.nan
    ends = uv[:, :, [0, -1]]
    C, F = ends.shape[:2]
    points = triangulate_sightings(result.state, ends.reshape(C, F * 2, 2)).reshape(F, 2, 3)
    lengths = np.linalg.norm(points[:, 1] - points[:, 0], axis=-1)
    return lengths[np.isfinite(lengths)]


def summarise(result: CalibrationResult, sightings: Sightings) -> dict:
    """JSON-able summary: per camera and overall reprojection, wand, outliers, rating."""
    obs = result.observations
    e_all = result.errors_px
    names = list(sightings.camera_names)
    per_camera = []
    for c, name in enumerate(names):
        mine = obs.cam == c
        rms, mean = _stats(e_all[mine & result.inlier])
        rms_all, mean_all = _stats(e_all[mine & np.isfinite(e_all)])
        cam = result.state.camera(c)
        per_camera.append({
            "name": name,
            "sightings": int(mine.sum()),
            "inliers": int((mine & result.inlier).sum()),
            "outliers": int((mine & ~result.inlier).sum()),
            "rms_px": rms, "mean_px": mean,
            "rms_all_px": rms_all, "mean_all_px": mean_all,
            "focal_px": float(cam.matrix[0, 0]),
            "principal_point_px": [float(cam.matrix[0, 2]), float(cam.matrix[1, 2])],
            "k1": float(cam.dist[0]), "k2": float(cam.dist[1]),
            "center_world_mm": cam.center_world_mm.tolist(),
        })
    rms, mean = _stats(e_all[result.inlier])
    rms_all, mean_all = _stats(e_all[np.isfinite(e_all)])
    summary = {
        "cameras": names,
        "units": "mm" if sightings.wand_offsets_mm is not None else "arbitrary (no wand)",
        "start": result.start,
        "reprojection_rms_px": rms,
        "reprojection_mean_px": mean,
        "reprojection_rms_all_px": rms_all,
        "reprojection_mean_all_px": mean_all,
        "observations": int(len(obs)),
        "outliers_rejected": result.n_outliers,
        "outlier_threshold_px": result.threshold_px,
        "per_camera": per_camera,
        "wand_offsets_mm": None if sightings.wand_offsets_mm is None
        else [float(v) for v in sightings.wand_offsets_mm],
        "wand_frames": 0,
        "wand_length_mean_mm": None,
        "wand_length_std_mm": None,
        "wand_score": None,
        "mean_3d_error_mm": None,
        "input_rejected": sightings.rejected,
        "bundle_iterations": int(sum(r.iterations for r in result.rounds)),
    }
    grade = _grade(mean, REPROJECTION_LIMITS_PX)
    basis = f"mean reprojection error {mean:.3g} px"
    if sightings.wand_offsets_mm is not None:
        lengths = wand_lengths_mm(result, sightings)
        true_length = float(sightings.wand_offsets_mm[-1] - sightings.wand_offsets_mm[0])
        if len(lengths):
            lmean, lstd = float(lengths.mean()), float(lengths.std())
            err = float(np.mean(np.abs(lengths - true_length)))
            summary.update(wand_frames=int(len(lengths)), wand_length_mean_mm=lmean,
                           wand_length_std_mm=lstd, wand_score=100.0 * lstd / lmean,
                           mean_3d_error_mm=err)
            grade = max(grade, _grade(err, WAND_LIMITS_MM))
            basis += f", mean 3-D wand error {err:.3g} mm"
        else:
            grade = len(RATINGS) - 1
            basis += ", no wand frame re-triangulated"
    summary["rating"] = RATINGS[grade]
    summary["rating_basis"] = basis
    return summary


def _f(value, fmt: str) -> str:
    return "-" if value is None or not np.isfinite(value) else format(value, fmt)


def format_table(summary: dict) -> str:
    """The summary as a plain-text table for the terminal."""
    lines = [f"{'camera':<12}{'sightings':>10}{'outliers':>9}{'rms px':>9}{'mean px':>9}"
             f"{'all rms':>9}{'focal px':>10}{'k1':>9}"]
    for cam in summary["per_camera"]:
        lines.append(
            f"{cam['name']:<12}{cam['sightings']:>10}{cam['outliers']:>9}"
            f"{_f(cam['rms_px'], '.3f'):>9}{_f(cam['mean_px'], '.3f'):>9}"
            f"{_f(cam['rms_all_px'], '.3f'):>9}{cam['focal_px']:>10.1f}{cam['k1']:>9.4f}")
    lines.append(
        f"{'all':<12}{summary['observations']:>10}{summary['outliers_rejected']:>9}"
        f"{_f(summary['reprojection_rms_px'], '.3f'):>9}"
        f"{_f(summary['reprojection_mean_px'], '.3f'):>9}"
        f"{_f(summary['reprojection_rms_all_px'], '.3f'):>9}")
    lines.append(f"outliers rejected: {summary['outliers_rejected']} of {summary['observations']}"
                 f" sightings (threshold {summary['outlier_threshold_px']:.3g} px)")
    if summary["wand_frames"]:
        lines.append(
            f"wand: {summary['wand_frames']} frames, length {summary['wand_length_mean_mm']:.3f}"
            f" +- {summary['wand_length_std_mm']:.3f} mm, score {summary['wand_score']:.4f},"
            f" mean 3-D wand error {summary['mean_3d_error_mm']:.4f} mm")
    elif summary["wand_offsets_mm"] is None:
        lines.append("no wand: the scale is arbitrary (1000 units between two cameras)")
    for key in ("camera_center_error_mm_max", "rotation_error_deg_max", "focal_error_pct_max"):
        if key in summary:
            lines.append(f"demo vs truth: {key} = {summary[key]:.4g}")
    lines.append(f"rating: {summary['rating']} ({summary['rating_basis']})")
    return "\n".join(lines)
