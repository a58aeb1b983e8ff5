"""Wand (or single-LED) calibration of a camera rig: sightings -> cameras.

`calibrate` runs the whole solve: connectivity check, start-up reconstruction
(or the initial rig's poses, whichever reprojects better), a first bundle
adjustment of poses and focal lengths, then the refinement of calibration.solve
(outlier rounds, the noise floor, per-camera model selection, the covariance).
Deterministic: no random state is used (RANSAC in OpenCV is seeded).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import replace

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from calibration.bundle import BundleOptions, Observations, reprojection_errors
from calibration.covariance import transformed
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
from calibration.result import CalibrationOptions, CalibrationResult
from calibration.sightings import Sightings
from calibration.solve import Refiner, final_threshold, model_masks
from calibration.world import WorldTransform
from irtrack.records.camera import Camera
from irtrack.records.errors import CalibrationError

log = logging.getLogger(__name__)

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
    options: CalibrationOptions | None = None,
) -> CalibrationResult:
    """Calibrate the cameras of `sightings` (same order) from their initial guesses.

    Args:
        sightings: 2-D sightings; a wand gives the metric scale, otherwise the
            scene is scale-free (the baseline of two cameras is set to 1000 units).
        initial_cameras: per camera intrinsics (and optionally poses) to start from.
        options: model and solver settings.
    """
    # BLAS on one thread: the normal equations are small, so threads only contend (several
    # times slower on a loaded machine), and the same thread count everywhere keeps the
    # floating-point order, hence the result, the same on every machine
    with threadpool_limits(limits=1, user_api="blas"):
        return _calibrate(sightings, initial_cameras, options)


def _calibrate(sightings: Sightings, initial_cameras: Sequence[Camera],
               options: CalibrationOptions | None) -> CalibrationResult:
    options = CalibrationOptions() if options is None else options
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
    refiner = Refiner(obs, sightings, bundle_options, options, progress)
    try:
        errors = reprojection_errors(state, obs)
        inlier = np.isfinite(errors)
        # stage 1: poses, points and focal length only, a loose robust loss
        free = free_mask(sightings.n_cams, root, ("f",) if options.fit_focal else ())
        median = float(np.median(errors[inlier]))
        inlier &= errors < max(10.0 * median, 5.0)  # gross outliers out from the start
        progress.stage("bundle adjustment: poses + focal")
        state = refiner.bundle(state, inlier, free, max(2.0 * median, 1.0), tolerance=1e-5,
                               max_iterations=40)
        # stage 2: the models, outliers rejected under a shrinking threshold
        errors = reprojection_errors(state, obs)
        finite = np.isfinite(errors)
        threshold = max(8.0 * float(np.median(errors[finite])),
                        4.0 * final_threshold(errors[finite], options))
        base, allowed = model_masks(sightings.n_cams, root, options)
        refined = refiner.run(state, base, allowed, threshold,
                              "rigid" if wand is not None else "similarity")
    finally:
        progress.close()
    return CalibrationResult(
        refined.state, obs, refined.errors_px, refined.inlier, refined.threshold_px, root,
        start, refiner.rounds, refined.free, refined.decisions, refined.uncertainty,
        refined.residuals, refined.noise_source, refined.selection_rounds)


def result_with_state(result: CalibrationResult, state: RigState,
                      world: WorldTransform | None = None) -> CalibrationResult:
    """The same result with its cameras and points moved (e.g. into the world frame);
    with the `world` transform that moved them, the centres' covariances follow."""
    unc = result.uncertainty
    if world is not None and unc is not None:
        unc = transformed(unc, world.R_new_from_old, world.scale)
    return replace(result, state=state, uncertainty=unc)
