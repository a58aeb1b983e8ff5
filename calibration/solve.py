"""The refinement shared by the wand and the surveyed-target paths.

From a started rig (poses, points, focal lengths roughly right):
1. the base model (f + k1, or what is forced) under outlier rejection with a
   shrinking threshold: each round re-admits every observation whose error is
   below the new threshold and re-solves on the inliers;
2. the noise floor per camera from neighbouring residuals (calibration.residuals),
   which weighs the cameras and the wand or target terms honestly from here on;
3. per-camera model selection (calibration.model_selection), one re-solve per round;
4. outlier rounds again with the final model, then the covariance, the leverage
   and the residual analysis of the final state.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calibration.bundle import (
    BundleInfo,
    BundleOptions,
    Linearisation,
    Observations,
    active_points,
    bundle_adjust,
    linearise,
    reprojection_errors,
)
from calibration.covariance import Uncertainty, leverage, scaled, uncertainty
from calibration.model import INDEX, RigState, free_mask
from calibration.model_selection import (
    CANDIDATES,
    Decision,
    Selection,
    score_tests,
    select_models,
)
from calibration.residuals import (
    CameraResiduals,
    analyse_camera,
    camera_sigmas,
    variance_factor,
)
from calibration.result import CalibrationOptions
from calibration.sighting_points import robust_triangulate_sightings
from calibration.sightings import Sightings

RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))  # median of |2-D N(0, s^2 I)| / s


@dataclass(frozen=True, eq=False)
class Refined:
    state: RigState
    errors_px: np.ndarray
    inlier: np.ndarray
    threshold_px: float
    free: np.ndarray
    decisions: list[dict[tuple, Decision]]
    uncertainty: Uncertainty
    residuals: list[CameraResiduals]
    noise_source: str
    selection_rounds: int


def final_threshold(errors: np.ndarray, options: CalibrationOptions) -> float:
    """Final outlier threshold [px]: fixed, or outlier_sigmas robust sigmas per axis."""
    if options.outlier_px is not None:
        return float(options.outlier_px)
    if len(errors) == 0:
        return options.min_outlier_px
    sigma = float(np.median(errors)) / RAYLEIGH_MEDIAN
    return max(options.min_outlier_px, options.outlier_sigmas * sigma)


class Refiner:
    """Runs the refinement of one calibration; `rounds` collects every solve's summary.

    sightings: the (n_cams, n_frames, n_points, 2) sightings the observations came from,
    to re-triangulate points left out (None when the points are a surveyed target).
    repeats: the points are seen repeatedly (a static target): the noise floor is their
    scatter (calibration.residuals.repeat_sigma).
    """

    def __init__(self, obs: Observations, sightings: Sightings | None,
                 bundle_options: BundleOptions, options: CalibrationOptions, progress,
                 repeats: bool = False):
        self.obs = obs
        self.groups = obs.frame * obs.n_points + obs.point if repeats else None
        self.sightings = sightings
        self.bundle_options = bundle_options
        self.options = options
        self.progress = progress
        self.rounds: list[BundleInfo] = []

    def bundle(self, state: RigState, inlier: np.ndarray, free: np.ndarray,
               threshold: float, **overrides) -> RigState:
        state, info = bundle_adjust(state, self.obs, inlier, free,
                                    replace(self.bundle_options, **overrides),
                                    huber_px=threshold, progress=self.progress)
        self.rounds.append(info)
        return state

    def outlier_rounds(self, state: RigState, free: np.ndarray, threshold: float):
        """Solve under a shrinking threshold until the inliers are stable.

        Returns (state, errors (n,), threshold)."""
        obs, options = self.obs, self.options
        errors = reprojection_errors(state, obs)
        finite = np.isfinite(errors)
        solved = None
        for _ in range(12):
            inlier = finite & (errors < threshold)
            if solved is not None and np.array_equal(inlier, solved):
                if threshold <= final_threshold(errors[inlier], options) * (1.0 + 1e-9):
                    break
                threshold = max(final_threshold(errors[inlier], options), threshold / 2.0)
                continue  # same inliers as the last solve: nothing to re-solve
            solved = inlier
            self.progress.stage(f"bundle adjustment: threshold {threshold:.3g} px")
            state = self.bundle(state, inlier, free, threshold)
            state = self._retriangulate_inactive(state, inlier, threshold)
            errors = reprojection_errors(state, obs)
            finite = np.isfinite(errors)
            final = final_threshold(errors[finite & (errors < threshold)], options)
            if threshold <= final * (1.0 + 1e-9):
                changed = int(((finite & (errors < final)) != inlier).sum())
                if changed <= max(2, len(obs) // 5000):  # stable: a few flip at the border
                    threshold = final
                    break
            threshold = max(final, threshold / 2.0)
        return state, errors, threshold

    def _retriangulate_inactive(self, state: RigState, inlier: np.ndarray,
                                threshold_px: float) -> RigState:
        """Points that bundle adjustment left out (< 2 inliers) re-triangulated robustly,
        so their good sightings can come back in the next round."""
        if self.sightings is None:
            return state
        inactive = ~active_points(self.obs, inlier)
        if not inactive.any():
            return state
        f, p = np.nonzero(inactive)
        points = robust_triangulate_sightings(state, self.sightings.uv_px[:, f, p],
                                              threshold_px)
        ok = np.isfinite(points).all(1)
        new = state.points.copy()
        new[f[ok], p[ok]] = points[ok]
        return state.with_points(new)

    def analyse(self, state: RigState, lin: Linearisation, free: np.ndarray,
                h: np.ndarray | None = None) -> list[CameraResiduals]:
        """Residual analysis per camera of the observations `lin` used."""
        obs = self.obs
        if h is None:
            h = leverage(lin, obs.cam, obs.frame, obs.point, free, None, len(obs))
        sel = lin.sel
        out = []
        for c in range(obs.n_cams):
            mine = sel[obs.cam[sel] == c]
            rows = obs.cam[sel] == c
            out.append(analyse_camera(obs.uv_px[mine], lin.residual_px[rows], h[mine],
                                      obs.frame[mine], state.sizes[c], state.pp[c],
                                      self.options.noise_px,
                                      None if self.groups is None else self.groups[mine]))
        return out

    def weights(self, analyses: list[CameraResiduals]) -> dict:
        """Bundle options that weigh each camera by its noise floor."""
        sig, ref = camera_sigmas(analyses)
        return {"pixel_sigma": ref, "camera_weights": tuple((ref / sig) ** 2)}

    def run(self, state: RigState, base: np.ndarray, allowed: np.ndarray, threshold: float,
            datum: str) -> Refined:
        """The whole refinement (module docstring) from a started state.

        base: (C, 13) the model before any test; allowed: (C, 13) candidates that may be
        freed; threshold: the first outlier threshold [px]; datum: of the uncertainties
        ("rigid", "similarity" or "target", calibration.covariance).
        """
        obs = self.obs
        errors = reprojection_errors(state, obs)
        inlier = np.isfinite(errors) & (errors < threshold)
        if allowed.any():  # the base model on loose inliers: enough to test the others
            state = self.bundle(state, inlier, base, threshold, tolerance=1e-4,
                                max_iterations=8)
        else:
            state, errors, threshold = self.outlier_rounds(state, base, threshold)
            inlier = np.isfinite(errors) & (errors < threshold)
        lin = linearise(state, obs, inlier, base, self.bundle_options, threshold)
        self.bundle_options = replace(self.bundle_options,
                                      **self.weights(self.analyse(state, lin, base)))
        start = (state, linearise(state, obs, inlier, base, self.bundle_options, threshold),
                 self.bundle_options.pixel_sigma)

        def solve(free):
            nonlocal state
            self.progress.stage("bundle adjustment: model selection")
            # the score test allows for what is left to converge (its q0 term)
            state = self.bundle(state, inlier, free, threshold, tolerance=1e-6,
                                max_iterations=6)
            return state, linearise(state, obs, inlier, free, self.bundle_options,
                                    threshold), self.bundle_options.pixel_sigma

        free = base
        selection = None
        for _ in range(2):  # outlier rounds after a selection can make one more group pass
            if allowed.any():
                selection = _merge(selection, select_models(free, allowed, solve, obs,
                                                            start)[0])
                start = None
                free = selection.free
            state, errors, threshold = self.outlier_rounds(state, free, threshold)
            inlier = np.isfinite(errors) & (errors < threshold)
            lin = linearise(state, obs, inlier, free, self.bundle_options, threshold)
            self.bundle_options = replace(self.bundle_options,
                                          **self.weights(self.analyse(state, lin, free)))
            lin = linearise(state, obs, inlier, free, self.bundle_options, threshold)
            if not allowed.any() or not any(
                    d.passes for d in score_tests(state, lin, obs, free, allowed & ~free,
                                                  self.bundle_options.pixel_sigma).values()):
                break
        unc = uncertainty(state, lin, free, self.bundle_options.pixel_sigma, obs, datum,
                          consider=allowed)
        analyses = self.analyse(state, lin, free, unc.leverage)
        unc = scaled(unc, variance_factor(analyses))
        # every candidate not in the model, tested at the final state (for the advice)
        everything = np.zeros_like(free)
        for g in CANDIDATES:
            everything[:, [INDEX[n] for n in g]] = True
        tests = score_tests(state, lin, obs, free, everything, self.bundle_options.pixel_sigma)
        decisions = []
        for c in range(obs.n_cams):
            mine = dict(selection.decisions[c]) if selection is not None else {}
            for g in CANDIDATES:
                if g in mine and mine[g].freed:
                    continue
                if (c, g) in tests:
                    d = tests[(c, g)]
                    mine[g] = replace(d, forced=not allowed[c, INDEX[g[0]]])
                elif free[c, INDEX[g[0]]]:
                    mine.setdefault(g, Decision(g, float("nan"), len(g), float("nan"),
                                                float("nan"), float("nan"), freed=True,
                                                forced=True))
                else:
                    mine[g] = Decision(g, float("nan"), len(g), float("nan"), float("nan"),
                                       float("nan"), freed=False, note="fixed: tested only"
                                       " with the principal point free")
            decisions.append(mine)
        source = ("given (--noise-px)" if self.options.noise_px is not None
                  else "neighbouring residuals")
        return Refined(state, errors, inlier, float(threshold), free, decisions, unc,
                       analyses, source, selection.rounds if selection is not None else 0)


def _merge(old: Selection | None, new: Selection) -> Selection:
    """A second selection after the first: the groups freed by either."""
    if old is None:
        return new
    decisions = []
    for a, b in zip(old.decisions, new.decisions, strict=True):
        mine = dict(b)
        mine.update({g: d for g, d in a.items() if d.freed})
        decisions.append(mine)
    return Selection(new.free, decisions, old.rounds + new.rounds)


def model_masks(n_cams: int, gauge_camera: int | None, options: CalibrationOptions):
    """(base, allowed) free masks: the model before any test, and the candidates."""
    base = free_mask(n_cams, gauge_camera, options.base_model())
    allowed = np.zeros_like(base)
    if options.model is None and options.select_model:
        forced = options.forced()
        for g in CANDIDATES:
            if not set(g) & forced:
                allowed[:, [INDEX[n] for n in g]] = True
    return base, allowed
