"""Wand (or single-LED) calibration of a camera rig: sightings -> cameras.

`calibrate` runs the whole solve: connectivity check, start-up reconstruction
(or the initial rig's poses, whichever reprojects better), a first bundle
adjustment of poses and focal lengths, then the full model with iterative
outlier rejection under a shrinking threshold (each round re-admits every
observation whose error is below the new threshold, and re-solves on the
inliers). Deterministic: no random state is used (RANSAC in OpenCV is seeded).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from calibration.bundle import (
    BundleInfo,
    BundleOptions,
    Observations,
    active_points,
    bundle_adjust,
    reprojection_errors,
)
from calibration.initialise import (
    BASELINE_UNITS,
    check_connected,
    farthest_camera,
    initialise,
    normalise_baseline,
    scaled_to_wand,
    with_triangulated_points,
)
from calibration.model import RigState, free_mask
from calibration.sighting_points import robust_triangulate_sightings
from calibration.sightings import Sightings
from irtrack.camera import Camera
from irtrack.errors import CalibrationError

log = logging.getLogger(__name__)

RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))  # median of |2-D N(0, s^2 I)| / s


@dataclass(frozen=True)
class CalibrationOptions:
    """Model and solver settings.

    fit_*: which intrinsics bundle adjustment frees (focal always unless fixed).
    wand_sigma_mm: expected sigma of the wand-length / middle-LED residuals [mm].
    outlier_px: final rejection threshold on the reprojection error [px]; None
        = max(min_outlier_px, outlier_sigmas x the robust noise sigma per axis).
    min_shared: fewest shared sightings linking two cameras.
    use_initial_poses: "auto" compares the initial rig's poses with the
        start-up reconstruction and keeps the better; "yes" / "no" force it.
    """

    fit_focal: bool = True
    fit_principal_point: bool = False
    fit_k1: bool = True
    fit_k2: bool = False
    wand_sigma_mm: float = 0.02
    outlier_px: float | None = None
    min_outlier_px: float = 0.25
    outlier_sigmas: float = 4.5
    min_shared: int = 30
    use_initial_poses: str = "auto"
    max_iterations: int = 100
    tolerance: float = 1e-9
    progress: bool = False


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Calibrated cameras and what the solve saw.

    state: final cameras and points (scene units: mm with a wand).
    observations: every sighting; errors_px (n,) its final reprojection error;
    inlier (n,) bool: kept by the outlier rejection.
    threshold_px: the final rejection threshold; rounds: BundleInfo per solve.
    """

    state: RigState
    observations: Observations
    errors_px: np.ndarray
    inlier: np.ndarray
    threshold_px: float
    gauge_camera: int
    start: str
    rounds: list[BundleInfo] = field(default_factory=list)

    @property
    def cameras(self) -> list[Camera]:
        return self.state.cameras

    @property
    def n_outliers(self) -> int:
        return int((~self.inlier).sum())


def _poses_usable(cameras: Sequence[Camera]) -> bool:
    centers = np.stack([c.center_world_mm for c in cameras])
    spread = np.linalg.norm(centers - centers.mean(0), axis=1)
    return bool(np.all(spread > 1e-6 * max(1.0, spread.max())) and spread.max() > 0)


def _median_error(state: RigState, obs: Observations) -> float:
    e = reprojection_errors(state, obs)
    return float(np.median(np.where(np.isfinite(e), e, 1e6)))


class _Progress:
    def __init__(self, enabled: bool, total: int):
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc="bundle adjustment", unit="it", leave=False,
                            disable=None, mininterval=0.25)  # None: off when not a terminal

    def __call__(self, iteration: int, cost: float) -> None:
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(cost=f"{cost:.4g}")

    def stage(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_description(text)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def calibrate(
    sightings: Sightings,
    initial_cameras: Sequence[Camera],
    options: CalibrationOptions = CalibrationOptions(),
) -> CalibrationResult:
    """Calibrate the cameras of `sightings` (same order) from their initial guesses.

    Args:
        sightings: 2-D sightings; a wand gives the metric scale, otherwise the
            scene is scale-free (the baseline of two cameras is set to 1000 units).
        initial_cameras: per camera intrinsics (and optionally poses) to start from.
        options: model and solver settings.
    """
    cv2.setRNGSeed(0)
    cams = list(initial_cameras)
    if [c.name for c in cams] != list(sightings.camera_names):
        raise CalibrationError(
            f"initial cameras {[c.name for c in cams]} do not match the sightings' cameras"
            f" {list(sightings.camera_names)}; give an initial calibration with the same names"
        )
    check_connected(sightings, options.min_shared)
    obs = Observations.from_sightings(sightings)
    wand = sightings.wand_offsets_mm
    candidates = []
    if options.use_initial_poses != "yes":
        state, root = initialise(sightings, cams, options.min_shared)
        candidates.append(("essential matrices", state, root))
    if options.use_initial_poses != "no" and _poses_usable(cams):
        state = with_triangulated_points(RigState.from_cameras(cams, np.zeros(
            (sightings.n_frames, sightings.n_points, 3))), sightings)
        root = 0
        if wand is not None:
            state = scaled_to_wand(state, wand, root)
        candidates.append(("initial poses", state, root))
    if not candidates:
        raise CalibrationError("use_initial_poses='yes' but the initial cameras have no poses"
                               " (all at one place); give --initial with poses")
    scored = [(_median_error(s, obs), i) for i, (_, s, _) in enumerate(candidates)]
    start, state, root = candidates[min(scored)[1]]
    log.info("start-up from %s (median error %.3g px)", start, min(scored)[0])

    scale_prior = None
    if wand is None:
        other = farthest_camera(state, root)
        if start == "initial poses":  # keep the initial rig's units
            baseline = float(np.linalg.norm(state.centers[other] - state.centers[root]))
        else:
            state = normalise_baseline(state, root, other)
            baseline = BASELINE_UNITS
        scale_prior = (other, baseline)
    bundle_options = BundleOptions(
        wand_offsets_mm=None if wand is None else tuple(wand),
        wand_sigma_mm=options.wand_sigma_mm, gauge_camera=root, scale_prior=scale_prior,
        max_iterations=options.max_iterations, tolerance=options.tolerance)
    progress = _Progress(options.progress, total=options.max_iterations)
    rounds: list[BundleInfo] = []
    try:
        errors = reprojection_errors(state, obs)
        inlier = np.isfinite(errors)
        # stage 1: poses, points and focal length only, a loose robust loss
        free = free_mask(sightings.n_cams, root, fit_focal=options.fit_focal, fit_k1=False)
        median = float(np.median(errors[inlier]))
        inlier &= errors < max(10.0 * median, 5.0)  # gross outliers out from the start
        progress.stage("bundle adjustment: poses + focal")
        state, info = bundle_adjust(
            state, obs, inlier, free, replace(bundle_options, tolerance=1e-5, max_iterations=40),
            max(2.0 * median, 1.0), progress)
        rounds.append(info)
        # stage 2: the full model, outliers rejected under a shrinking threshold
        free = free_mask(sightings.n_cams, root, fit_focal=options.fit_focal,
                         fit_principal_point=options.fit_principal_point,
                         fit_k1=options.fit_k1, fit_k2=options.fit_k2)
        errors = reprojection_errors(state, obs)
        finite = np.isfinite(errors)
        threshold = max(8.0 * float(np.median(errors[finite])),
                        4.0 * _final_threshold(errors[finite], options))
        solved = None
        for _ in range(12):
            inlier = finite & (errors < threshold)
            if solved is not None and np.array_equal(inlier, solved):
                if threshold <= _final_threshold(errors[inlier], options) * (1.0 + 1e-9):
                    break
                threshold = max(_final_threshold(errors[inlier], options), threshold / 2.0)
                continue  # same inliers as the last solve: nothing to re-solve
            solved = inlier
            progress.stage(f"bundle adjustment: threshold {threshold:.3g} px")
            state, info = bundle_adjust(state, obs, inlier, free, bundle_options,
                                        huber_px=threshold, progress=progress)
            rounds.append(info)
            state = _retriangulate_inactive(state, sightings, obs, inlier, threshold)
            errors = reprojection_errors(state, obs)
            finite = np.isfinite(errors)
            final = _final_threshold(errors[finite & (errors < threshold)], options)
            if threshold <= final * (1.0 + 1e-9):
                changed = int(((finite & (errors < final)) != inlier).sum())
                if changed <= max(2, len(obs) // 5000):  # stable: a few flip at the border
                    threshold = final
                    break
            threshold = max(final, threshold / 2.0)
    finally:
        progress.close()
    inlier = np.isfinite(errors) & (errors < threshold)
    return CalibrationResult(state, obs, errors, inlier, float(threshold), root, start, rounds)


def _retriangulate_inactive(state: RigState, sightings: Sightings, obs: Observations,
                            inlier: np.ndarray, threshold_px: float) -> RigState:
    """Points that bundle adjustment left out (< 2 inliers) re-triangulated robustly,
    so their good sightings can come back in the next round."""
    inactive = ~active_points(obs, inlier)
    if not inactive.any():
        return state
    f, p = np.nonzero(inactive)
    points = robust_triangulate_sightings(state, sightings.uv_px[:, f, p], threshold_px)
    ok = np.isfinite(points).all(1)
    new = state.points.copy()
    new[f[ok], p[ok]] = points[ok]
    return state.with_points(new)


def _final_threshold(errors: np.ndarray, options: CalibrationOptions) -> float:
    """Final outlier threshold [px]: fixed, or outlier_sigmas robust sigmas per axis."""
    if options.outlier_px is not None:
        return float(options.outlier_px)
    if len(errors) == 0:
        return options.min_outlier_px
    sigma = float(np.median(errors)) / RAYLEIGH_MEDIAN
    return max(options.min_outlier_px, options.outlier_sigmas * sigma)


def result_with_state(result: CalibrationResult, state: RigState) -> CalibrationResult:
    """The same result with its cameras and points moved (e.g. into the world frame)."""
    return replace(result, state=state)
