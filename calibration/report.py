"""Calibration quality report: a printed table and a JSON-able summary.

Reprojection figures are over the inlier observations, with the all-observation
figures beside them (outliers drive the headline number, SPEC.md section 6).
RMS = sqrt(mean |e|^2) and mean = mean |e| of the 2-D error norms |e| [px].
The wand figures come from re-triangulating each wand LED from its inlier
sightings with the final cameras, without any wand constraint, as Motive does:
wand length mean and std [mm], wand score 100 x std / mean, mean 3-D wand error
= mean |measured - true| end-to-end length [mm], and where the middle LED is
measured along the bar (against --wand).

Per camera: the model (freed intrinsics) and why (calibration.model_selection),
standard deviations from the covariance (calibration.covariance; null for a
parameter held fixed), the noise floor and structure of the residuals
(calibration.residuals), coverage per image quadrant; the rating and advice
come from calibration.rating.
"""

from __future__ import annotations

import numpy as np

from calibration.rating import camera_advice, rate
from calibration.residuals import QUADRANTS
from calibration.result import CalibrationResult
from calibration.sighting_points import triangulate_sightings
from calibration.sightings import Sightings

WAND_MIDDLE_TOLERANCE = 0.002  # of the wand length, beside 5 standard errors


def _stats(e: np.ndarray) -> tuple[float, float]:
    if len(e) == 0:
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(e * e))), float(np.mean(e))


def wand_points_mm(result: CalibrationResult, sightings: Sightings) -> np.ndarray:
    """(n_frames, n_leds, 3) wand LEDs re-triangulated from inlier sightings [mm]."""
    obs = result.observations
    uv = np.array(sightings.uv_px)
    out = ~result.inlier
    uv[obs.cam[out], obs.frame[out], obs.point[out]] = np.nan
    C, F, m = uv.shape[:3]
    return triangulate_sightings(result.state, uv.reshape(C, F * m, 2)).reshape(F, m, 3)


def wand_middle(points: np.ndarray, offsets_mm: np.ndarray) -> dict | None:
    """Where the middle LED is measured along the bar against where --wand puts it."""
    off = np.asarray(offsets_mm, dtype=np.float64)
    d = np.linalg.norm(points[:, -1] - points[:, 0], axis=-1)
    ratio = np.linalg.norm(points[:, 1] - points[:, 0], axis=-1) / d
    ratio = ratio[np.isfinite(ratio)]
    if len(ratio) < 10:
        return None
    length = off[-1] - off[0]
    median = float(np.median(ratio))
    se = 1.4826 * float(np.median(np.abs(ratio - median))) / np.sqrt(len(ratio))
    measured = off[0] + median * length
    given = float(off[1])
    ok = abs(measured - given) <= max(5.0 * se * length, WAND_MIDDLE_TOLERANCE * length)
    return {"measured_mm": float(measured), "std_error_mm": float(se * length), "given_mm": given,
            "agrees": bool(ok)}


def _std(unc, c: int, name: str):
    return None if unc is None else unc.std(c, name)


def camera_summary(result: CalibrationResult, c: int) -> dict:
    obs, e_all = result.observations, result.errors_px
    mine = obs.cam == c
    rms, mean = _stats(e_all[mine & result.inlier])
    rms_all, mean_all = _stats(e_all[mine & np.isfinite(e_all)])
    cam = result.state.camera(c)
    unc = result.uncertainty
    pp_std = [_std(unc, c, "cx"), _std(unc, c, "cy")]
    out = {
        "name": cam.name,
        "sightings": int(mine.sum()),
        "inliers": int((mine & result.inlier).sum()),
        "outliers": int((mine & ~result.inlier).sum()),
        "rms_px": rms, "mean_px": mean,
        "rms_all_px": rms_all, "mean_all_px": mean_all,
        "model": list(result.model(c)),
        "model_reason": [d.reason() for d in result.decisions[c].values()]
        if result.decisions else [],
        "focal_px": float(cam.matrix[0, 0]),
        "focal_px_std": _std(unc, c, "f"),
        "principal_point_px": [float(cam.matrix[0, 2]), float(cam.matrix[1, 2])],
        "principal_point_px_std": None if pp_std[0] is None else pp_std,
        "k1": float(cam.dist[0]), "k1_std": _std(unc, c, "k1"),
        "k2": float(cam.dist[1]), "k2_std": _std(unc, c, "k2"),
        "p1": float(cam.dist[2]), "p1_std": _std(unc, c, "p1"),
        "p2": float(cam.dist[3]), "p2_std": _std(unc, c, "p2"),
        "center_world_mm": cam.center_world_mm.tolist(),
    }
    if unc is not None:
        out["center_world_mm_std"] = np.sqrt(np.clip(np.diag(unc.center_cov[c]), 0, None)
                                             ).tolist()
        out["rotation_deg_std"] = unc.rotation_std_deg(c).tolist()
    if result.residuals:
        a = result.residuals[c]
        out.update({
            "noise_floor_px": a.noise_px, "expected_rms_px": a.expected_rms_px,
            "rms_over_noise_floor": a.excess,
            "structure": {
                "position": {"p_value": a.position.p_value,
                             "amplitude_px": a.position.amplitude_px},
                "radius": {"p_value": a.radial.p_value, "amplitude_px": a.radial.amplitude_px}},
            "coverage_quadrants": dict(zip(QUADRANTS, a.quadrants, strict=True)),
            "coverage_reach": a.max_radius,
        })
    return out


def summarise(result: CalibrationResult, sightings: Sightings) -> dict:
    """JSON-able summary: per camera and overall reprojection, models, uncertainties,
    noise floor, wand, outliers, rating and advice."""
    obs = result.observations
    e_all = result.errors_px
    names = list(sightings.camera_names)
    per_camera = [camera_summary(result, c) for c in range(len(names))]
    rms, mean = _stats(e_all[result.inlier])
    rms_all, mean_all = _stats(e_all[np.isfinite(e_all)])
    target = result.target
    units = ("mm" if sightings.wand_offsets_mm is not None or target is not None
             else "arbitrary (no wand)")
    summary = {
        "cameras": names,
        "units": units,
        "start": result.start,
        "reprojection_rms_px": rms,
        "reprojection_mean_px": mean,
        "reprojection_rms_all_px": rms_all,
        "reprojection_mean_all_px": mean_all,
        "observations": int(len(obs)),
        "outliers_rejected": result.n_outliers,
        "outlier_threshold_px": result.threshold_px,
        "per_camera": per_camera,
        "noise_floor_source": result.noise_source,
        "covariance_gauge": result.uncertainty.gauge if result.uncertainty else None,
        "model_selection_rounds": result.selection_rounds,
        "wand_offsets_mm": None if sightings.wand_offsets_mm is None
        else [float(v) for v in sightings.wand_offsets_mm],
        "wand_frames": 0,
        "wand_length_mean_mm": None,
        "wand_length_std_mm": None,
        "wand_score": None,
        "wand_middle": None,
        "mean_3d_error_mm": None,
        "input_rejected": sightings.rejected,
        "bundle_iterations": int(sum(r.iterations for r in result.rounds)),
    }
    advice, structure = [], []
    for c, name in enumerate(names):
        if result.residuals:
            tips, s = camera_advice(name, result.residuals[c], result.decisions[c]
                                    if result.decisions else {}, result.model(c))
            advice += tips
            structure.append(s)
    wand_error, wand_ok = None, True
    if sightings.wand_offsets_mm is not None:
        points = wand_points_mm(result, sightings)
        lengths = np.linalg.norm(points[:, -1] - points[:, 0], axis=-1)
        lengths = lengths[np.isfinite(lengths)]
        true_length = float(sightings.wand_offsets_mm[-1] - sightings.wand_offsets_mm[0])
        if len(lengths):
            lmean, lstd = float(lengths.mean()), float(lengths.std())
            wand_error = float(np.mean(np.abs(lengths - true_length)))
            summary.update(wand_frames=int(len(lengths)), wand_length_mean_mm=lmean,
                           wand_length_std_mm=lstd, wand_score=100.0 * lstd / lmean,
                           mean_3d_error_mm=wand_error)
        else:
            wand_error = float("nan")
        middle = wand_middle(points, sightings.wand_offsets_mm) if len(lengths) else None
        summary["wand_middle"] = middle
        if middle is not None and not middle["agrees"]:
            wand_ok = False
            advice.insert(0, f"the wand's middle LED is measured at {middle['measured_mm']:.2f}"
                             f" mm along the bar, --wand puts it at {middle['given_mm']:.2f} mm:"
                             " check --wand (LED offsets along the wand, mm)")
    if target is not None:
        summary["target"] = target
    rating, basis = rate(mean, wand_error, result.residuals, structure, wand_ok)
    summary["rating"] = rating
    summary["rating_basis"] = basis
    summary["advice"] = advice
    return summary


def _f(value, fmt: str) -> str:
    return "-" if value is None or not np.isfinite(value) else format(value, fmt)


_SHORT = {"f": "f", "cx": "pp", "cy": None, "k1": "k1", "k2": "k2", "p1": "p12", "p2": None}


def _model_text(model) -> str:
    return " ".join(_SHORT[n] for n in model if _SHORT.get(n)) or "-"


def format_table(summary: dict) -> str:
    """The summary as plain-text tables for the terminal."""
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
    lines.append("")
    lines.append(f"{'camera':<12}{'model':<16}{'sd f px':>8}{'sd pp px':>9}{'sd c mm':>9}"
                 f"{'noise px':>9}{'rms/noise':>10}  {'quadrants %':<13}{'reach':>6}")
    for cam in summary["per_camera"]:
        pp = cam["principal_point_px_std"]
        c = cam.get("center_world_mm_std")
        q = cam.get("coverage_quadrants")
        quads = "/".join(f"{100 * v:.0f}" for v in q.values()) if q else "-"
        lines.append(
            f"{cam['name']:<12}{_model_text(cam['model']):<16}{_f(cam['focal_px_std'], '.3f'):>8}"
            f"{_f(max(pp) if pp else None, '.3f'):>9}{_f(max(c) if c else None, '.3f'):>9}"
            f"{_f(cam.get('noise_floor_px'), '.3f'):>9}"
            f"{_f(cam.get('rms_over_noise_floor'), '.2f'):>10}  {quads:<13}"
            f"{_f(cam.get('coverage_reach'), '.2f'):>6}")
    lines.append(f"outliers rejected: {summary['outliers_rejected']} of {summary['observations']}"
                 f" sightings (threshold {summary['outlier_threshold_px']:.3g} px)")
    if summary["wand_frames"]:
        lines.append(
            f"wand: {summary['wand_frames']} frames, length {summary['wand_length_mean_mm']:.3f}"
            f" +- {summary['wand_length_std_mm']:.3f} mm, score {summary['wand_score']:.4f},"
            f" mean 3-D wand error {summary['mean_3d_error_mm']:.4f} mm")
        middle = summary.get("wand_middle")
        if middle:
            lines.append(f"wand middle LED: measured at {middle['measured_mm']:.3f}"
                         f" +- {middle['std_error_mm']:.3f} mm, given {middle['given_mm']:.3f}")
    elif summary["wand_offsets_mm"] is None and "target" not in summary:
        lines.append("no wand: the scale is arbitrary (1000 units between two cameras)")
    if "target" in summary:
        t = summary["target"]
        lines.append(f"target: {t['points']} surveyed points"
                     + (f", refined: moved {t['refined_rms_mm']:.3f} mm RMS" if t.get("refined")
                        else ", held fixed"))
    for key in ("camera_center_error_mm_max", "rotation_error_deg_max", "focal_error_pct_max"):
        if key in summary:
            lines.append(f"demo vs truth: {key} = {summary[key]:.4g}")
    lines.append(f"rating: {summary['rating']} ({summary['rating_basis']})")
    for tip in summary.get("advice", []):
        lines.append(f"advice: {tip}")
    return "\n".join(lines)
