"""Start-up reconstruction: a first rig and points for bundle adjustment.

1. Pairwise essential matrices from shared sightings, each camera's rays
   undistorted with *its own* intrinsics (a peer used camera 0's for all).
2. A camera graph weighted by the essential-matrix inliers of each pair (a pair
   counts when most of its shared sightings agree with one pose); its maximum
   spanning tree (Prim) from the best-connected camera. A camera no consistent
   pair links is an error naming the pairs tried and what to check.
3. Poses chained along the tree: the rotation and baseline direction of each
   edge from its essential matrix, the baseline length from the points already
   triangulated (median of per-point solutions).
4. Metric scale from the wand (median end-to-end length), if there is one.

`estimate_focal_px` finds an unknown focal length from the image size alone by
scanning start-up reconstructions (SPEC.md section 6).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import cv2
import numpy as np
from scipy.optimize import minimize_scalar

from calibration.bundle import BundleOptions, Observations, bundle_adjust, reprojection_errors
from calibration.model import RigState, free_mask
from calibration.sighting_points import dlt, normalised_rays, triangulate_sightings
from calibration.sightings import Sightings
from irtrack.records.camera import Camera
from irtrack.records.errors import CalibrationError

log = logging.getLogger(__name__)

MAX_PAIR_POINTS = 3000  # correspondences per pair given to RANSAC (evenly subsampled)
BASELINE_UNITS = 1000.0  # length of the first baseline before the wand fixes the scale
MIN_CONSISTENT = 0.5  # fraction of a pair's shared sightings on its essential matrix


def check_connected(sightings: Sightings, min_shared: int) -> None:
    """Raise CalibrationError unless the cameras form one graph of pairs with
    >= `min_shared` shared sightings; the message names each group and counts."""
    shared = sightings.shared_counts()
    n = sightings.n_cams
    names = sightings.camera_names
    counts = np.diag(shared)
    low = [f"'{names[i]}' ({counts[i]})" for i in range(n) if counts[i] < min_shared]
    if low:
        raise CalibrationError(
            f"camera(s) {', '.join(low)} have too few sightings (need >= {min_shared}); wave"
            " the wand where they see it, or drop them from the recording"
        )
    group = -np.ones(n, dtype=int)
    for start in range(n):
        if group[start] >= 0:
            continue
        stack = [start]
        group[start] = start
        while stack:
            a = stack.pop()
            for b in range(n):
                if group[b] < 0 and shared[a, b] >= min_shared:
                    group[b] = start
                    stack.append(b)
    roots = sorted(set(group.tolist()))
    if len(roots) > 1:
        parts = []
        for r in roots:
            members = [i for i in range(n) if group[i] == r]
            parts.append("{" + ", ".join(f"{names[i]} ({counts[i]} sightings)"
                                         for i in members) + "}")
        best = max(((shared[a, b], a, b) for a in range(n) for b in range(n)
                    if group[a] != group[b]), default=(0, 0, 0))
        raise CalibrationError(
            f"cameras are not connected by shared sightings (need >= {min_shared} per link):"
            f" groups {' | '.join(parts)}; the best link between groups,"
            f" {names[best[1]]}-{names[best[2]]}, shares {best[0]}; wave the wand where"
            " cameras of different groups see it at the same time"
        )


def relative_pose(xy_a: np.ndarray, xy_b: np.ndarray, threshold: float):
    """Essential matrix of two cameras from (n, 2) normalised rays of the same points.

    Returns (R_b_from_a, unit t_b_from_a, inlier mask (n,)) with x_b = R x_a + t,
    or None when the pair does not give a pose.
    """
    if len(xy_a) < 8:
        return None
    E, mask = cv2.findEssentialMat(xy_a, xy_b, np.eye(3), method=cv2.RANSAC, prob=0.9999,
                                   threshold=threshold, maxIters=2000)
    if E is None or E.shape != (3, 3):
        return None
    n_good, R, t, mask_pose = cv2.recoverPose(E, xy_a, xy_b, np.eye(3), mask=mask.copy())
    if n_good < 8:
        return None
    return R, t.reshape(3), mask_pose.reshape(-1) > 0


def _startup_error(names, weights: np.ndarray, tried: dict, threshold_px: float):
    """CalibrationError naming the cameras the start-up could not link and the pairs tried."""
    n = len(names)
    linked = {0}
    stack = [0]
    while stack:
        a = stack.pop()
        for b in range(n):
            if b not in linked and weights[a, b] > 0:
                linked.add(b)
                stack.append(b)
    apart = [names[i] for i in range(n) if i not in linked]
    worst = sorted(tried.items(), key=lambda kv: kv[1][1] / max(kv[1][0], 1))[:4]
    pairs = ", ".join(f"{names[a]}-{names[b]} {100 * g / max(k, 1):.0f} % of {k}"
                      for (a, b), (k, g) in worst)
    return CalibrationError(
        f"start-up could not find a consistent camera pair for {', '.join(apart)}: no pair"
        f" linking it has >= {100 * MIN_CONSISTENT:.0f} % of its shared sightings on one"
        f" essential matrix at {threshold_px:g} px ({pairs}); check the intrinsics"
        " (--focal-px, --initial), that the cameras' frames are synchronised, and that"
        " the blobs are the wand (--wand)")


def _maximum_spanning_tree(weights: np.ndarray) -> tuple[int, list[tuple[int, int]]]:
    """Prim on a (n, n) weight matrix: root, edges (parent, child) in order of addition."""
    n = len(weights)
    root = int(np.argmax(weights.sum(1)))
    inside = {root}
    edges = []
    while len(inside) < n:
        best = (-1.0, -1, -1)
        for a in sorted(inside):
            for b in range(n):
                if b not in inside and weights[a, b] > best[0]:
                    best = (weights[a, b], a, b)
        if best[0] <= 0:
            raise CalibrationError("camera graph is disconnected after the essential matrices")
        inside.add(best[2])
        edges.append((best[1], best[2]))
    return root, edges


def initialise(
    sightings: Sightings,
    cameras: Sequence[Camera],
    min_shared: int = 30,
    threshold_px: float = 2.0,
) -> tuple[RigState, int]:
    """Start-up rig from essential matrices, in the root camera's frame.

    Args:
        sightings: 2-D sightings (n_cams, n_frames, n_points, 2).
        cameras: per camera the intrinsics to use (poses ignored).
        min_shared: fewest shared sightings for a pair to count.
        threshold_px: RANSAC epipolar threshold [px].

    Returns:
        (state with triangulated points, index of the root camera).
    """
    check_connected(sightings, min_shared)
    state0 = RigState.from_cameras(cameras, np.zeros((sightings.n_frames,
                                                      sightings.n_points, 3)))
    C = sightings.n_cams
    xy = normalised_rays(state0, sightings.uv_px).reshape(C, -1, 2)
    seen = np.isfinite(xy).all(-1)
    pairs: dict[tuple[int, int], tuple] = {}
    tried: dict[tuple[int, int], tuple[int, int]] = {}  # (shared, consistent) per pair
    weights = np.zeros((C, C))
    for a in range(C):
        for b in range(a + 1, C):
            both = np.flatnonzero(seen[a] & seen[b])
            if len(both) < min_shared:
                continue
            if len(both) > MAX_PAIR_POINTS:
                both = both[np.linspace(0, len(both) - 1, MAX_PAIR_POINTS).astype(int)]
            threshold = threshold_px / np.sqrt(state0.f[a] * state0.f[b])
            result = relative_pose(xy[a, both], xy[b, both], threshold)
            n_good = 0 if result is None else int(result[2].sum())
            tried[(a, b)] = (len(both), n_good)
            if result is None or n_good < MIN_CONSISTENT * len(both):
                continue  # no pose most of the pair's sightings agree with
            pairs[(a, b)] = result
            weights[a, b] = weights[b, a] = n_good
    try:
        root, edges = _maximum_spanning_tree(weights)
    except CalibrationError:
        raise _startup_error(sightings.camera_names, weights, tried, threshold_px) from None
    R = np.tile(np.eye(3), (C, 1, 1))
    t = np.zeros((C, 3))
    placed = [root]
    for parent, child in edges:
        if (parent, child) in pairs:
            R_rel, t_rel, _ = pairs[(parent, child)]
        else:  # stored as child -> parent: invert x_p = R x_c + t
            R_cp, t_cp, _ = pairs[(child, parent)]
            R_rel, t_rel = R_cp.T, -R_cp.T @ t_cp
        R[child] = R_rel @ R[parent]
        if len(placed) == 1:
            t[child] = R_rel @ t[parent] + BASELINE_UNITS * t_rel
        else:
            points = dlt(R[placed], t[placed], xy[placed])
            use = np.isfinite(points).all(1) & seen[child]
            if use.sum() < 8:
                raise CalibrationError(
                    f"camera '{sightings.camera_names[child]}' shares only {int(use.sum())}"
                    " triangulated sightings with the cameras placed before it; need >= 8"
                )
            ray = np.concatenate([xy[child, use], np.ones((use.sum(), 1))], axis=1)
            a_vec = points[use] @ R[child].T + R_rel @ t[parent]
            xa = np.cross(ray, a_vec)
            xb = np.cross(ray, t_rel[None, :])
            s = -np.einsum("ni,ni->n", xa, xb) / np.einsum("ni,ni->n", xb, xb)
            t[child] = R_rel @ t[parent] + float(np.median(s)) * t_rel
        placed.append(child)
    state = RigState(R, t, state0.f, state0.aspect, state0.pp, state0.dist,
                     state0.points, state0.names, state0.sizes)
    state = with_triangulated_points(state, sightings)
    if sightings.wand_offsets_mm is not None:
        state = scaled_to_wand(state, sightings.wand_offsets_mm, root)
    return state, root


def with_triangulated_points(state: RigState, sightings: Sightings) -> RigState:
    """The state with every point triangulated from its sightings (0 where < 2 views)."""
    C, F, m = sightings.uv_px.shape[:3]
    points = triangulate_sightings(state, sightings.uv_px.reshape(C, F * m, 2), refine_iterations=1)
    return state.with_points(np.nan_to_num(points, nan=0.0).reshape(F, m, 3))


def scaled_to_wand(state: RigState, offsets_mm, root: int) -> RigState:
    """Scale the scene about the root camera so the median wand length is right."""
    off = np.asarray(offsets_mm, dtype=np.float64)
    lengths = np.linalg.norm(state.points[:, -1] - state.points[:, 0], axis=-1)
    lengths = lengths[np.isfinite(lengths) & (lengths > 0)]
    if len(lengths) == 0:
        raise CalibrationError("no frame has both wand ends triangulated; cannot set the scale")
    scale = (off[-1] - off[0]) / float(np.median(lengths))
    c_root = state.centers[root]
    return state.transformed(np.eye(3), -scale * c_root, scale).transformed(
        np.eye(3), c_root)


def startup_score(state: RigState, sightings: Sightings, root: int,
                  iterations: int = 8) -> float:
    """Median reprojection error [px] after a short pose-only bundle adjustment."""
    obs = Observations.from_sightings(sightings)
    errors = reprojection_errors(state, obs)
    inlier = np.isfinite(errors)
    if inlier.sum() < 10:
        return np.inf
    free = free_mask(len(state.names), root, ())
    options = BundleOptions(gauge_camera=root, max_iterations=iterations,
                            scale_prior=(farthest_camera(state, root), BASELINE_UNITS)
                            if sightings.wand_offsets_mm is None else None,
                            wand_offsets_mm=None if sightings.wand_offsets_mm is None
                            else tuple(sightings.wand_offsets_mm))
    if options.scale_prior is not None:
        state = normalise_baseline(state, root, options.scale_prior[0])
    state, _ = bundle_adjust(state, obs, inlier, free, options, huber_px=2.0)
    errors = reprojection_errors(state, obs)
    return float(np.median(np.where(np.isfinite(errors), errors, 1e6)))


def farthest_camera(state: RigState, root: int) -> int:
    d = np.linalg.norm(state.centers - state.centers[root], axis=1)
    return int(np.argmax(d))


def normalise_baseline(state: RigState, root: int, other: int) -> RigState:
    """Scale the scene about the root camera so |c_other - c_root| = BASELINE_UNITS."""
    c = state.centers
    scale = BASELINE_UNITS / np.linalg.norm(c[other] - c[root])
    return state.transformed(np.eye(3), -scale * c[root], scale).transformed(np.eye(3), c[root])


def guess_cameras(names: Sequence[str], image_size_px: tuple[int, int],
                  focal_px: float) -> list[Camera]:
    """Cameras with a focal guess, the principal point at the image centre, no distortion."""
    w, h = image_size_px
    K = np.array([[focal_px, 0.0, (w - 1) / 2], [0.0, focal_px, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return [Camera(n, (w, h), K) for n in names]


def estimate_focal_px(
    sightings: Sightings,
    image_size_px: tuple[int, int],
    min_shared: int = 30,
    max_frames: int = 400,
    candidates: int = 13,
) -> float:
    """Focal length [px] from the image size alone (same f for every camera).

    A coarse geometric scan of 0.25 .. 4 x the image width, each candidate scored
    by the median reprojection error of a start-up reconstruction (essential
    matrices + short bundle adjustment with f fixed), then a bounded 1-D
    refinement (Brent) of log f between the best candidate's neighbours.
    """
    check_connected(sightings, min_shared)
    sub = sightings
    if sightings.n_frames > max_frames:
        sub = sightings.subset_frames(np.linspace(0, sightings.n_frames - 1, max_frames)
                                      .astype(int))
    width = float(max(image_size_px))
    grid = width * np.geomspace(0.25, 4.0, candidates)

    def score(f: float) -> float:
        cams = guess_cameras(sub.camera_names, image_size_px, f)
        try:
            state, root = initialise(sub, cams, min_shared=min(min_shared, 8))
        except CalibrationError:
            return np.inf
        return startup_score(state, sub, root)

    scores = np.array([score(f) for f in grid])
    log.info("focal scan: %s", ", ".join(f"{f:.0f} px: {s:.3g}" for f, s in zip(grid, scores,
                                                                                  strict=True)))
    if not np.isfinite(scores).any():
        raise CalibrationError(
            f"--focal-px auto: no focal length between {grid[0]:.0f} and {grid[-1]:.0f} px gave"
            " a start-up reconstruction; give a guess with --focal-px F"
        )
    best = int(np.argmin(scores))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    result = minimize_scalar(lambda lf: score(float(np.exp(lf))), bounds=(np.log(lo), np.log(hi)),
                             method="bounded", options={"xatol": 0.005, "maxiter": 14})
    f_best = float(np.exp(result.x)) if result.fun <= scores[best] else float(grid[best])
    log.info("focal estimate %.1f px (median start-up error %.3g px)", f_best,
             min(result.fun, scores[best]))
    return f_best
