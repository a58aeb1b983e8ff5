"""Cross-view correspondence of unlabeled 2-D points (acquisition).

- `correspond`: no prior. Candidate pairs by epipolar distance in
  every camera pair, each candidate triangulated and projected into every other
  view to collect support, hypotheses re-triangulated over all supporting views,
  then accepted greedily (most views, then smallest error) with uniqueness: each
  2-D observation is used at most once. Hypotheses with fewer than `min_views`
  agreeing views (ghosts: reflections, stray blobs) are rejected.

Complexity of `correspond` for C cameras with about n observations each, per pass
(irtrack.correspond.search_kernels): O(C^2 n log n) epipolar work (the observations of each
camera pair indexed by their angle about the epipole), K = O(C^2 n) candidate
hypotheses (each true point gives one per camera pair, plus the epipolar false
matches), O(K C log n) growth (a grid of cells one tolerance wide per camera),
O(K C log K) to merge duplicates, O(U log U + U C) for the greedy assignment of the U
distinct hypotheses. No enumeration of camera subsets: support is grown from pairs.
`correspond_reference` is the exhaustive numpy form: O(C^2 n^2) epipolar tests and
O(K C n) reprojection tests.

Observations are ideal normalised coordinates (`RigArrays.undistort`); pixel
tolerances are converted with each camera's focal length. In outputs, arrays
over (n_cams, n_points) carry a boolean `seen` mask; an index is only meaningful
where its mask is True.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irtrack.correspond.search_kernels import search_pass
from irtrack.records.errors import ConfigError
from irtrack.records.rig import RigArrays
from irtrack.triangulate.triangulation import Triangulation, triangulate

# rig.metadata keys a calibration may use for its mean reprojection error [px]
# (irtrack-calibrate writes reprojection_rms_px / reprojection_mean_px)
_CALIBRATION_ERROR_KEYS = ("reprojection_rms_px", "reprojection_mean_px", "mean_reprojection_px",
                           "reprojection_error_px", "rms_px")


@dataclass(frozen=True)
class CorrespondConfig:
    """Tolerances of the acquisition search.

    Attributes:
        epipolar_tol_px: max distance of an observation from the epipolar line [px].
        reproj_tol_px: max reprojection error of a supporting view [px].
        min_views: fewest agreeing views for a point (capped at the camera count).
        allow_two_view: after the >= min_views pass, also accept points seen by
            exactly two cameras from the observations left over (flagged by n_views).
        max_rounds: search rounds over the observations left after each round.
    """

    epipolar_tol_px: float = 2.0
    reproj_tol_px: float = 2.0
    min_views: int = 3
    allow_two_view: bool = False
    max_rounds: int = 2

    def __post_init__(self):
        for name in ("epipolar_tol_px", "reproj_tol_px"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"CorrespondConfig.{name} must be > 0 px, found {v!r}")
        if self.min_views < 2:
            raise ConfigError(f"CorrespondConfig.min_views must be >= 2, found {self.min_views}")

    @staticmethod
    def from_calibration(metadata: dict, noise_px: float = 0.1, **kwargs) -> CorrespondConfig:
        """Tolerances from the calibration's reprojection error (rig metadata, default
        0.25 px): 4 x (calibration error + centroid noise), at least 1 px."""
        err = 0.25  # px, SPEC.md's wand calibration when the file does not say
        for key in _CALIBRATION_ERROR_KEYS:
            value = metadata.get(key)
            if isinstance(value, int | float) and np.isfinite(value) and value >= 0:
                err = float(value)
                break
        tol = max(1.0, 4.0 * (err + noise_px))
        return CorrespondConfig(epipolar_tol_px=tol, reproj_tol_px=tol, **kwargs)


@dataclass(frozen=True, eq=False)
class Correspondence:
    """Unlabeled 3-D points found from 2-D observations.

    Attributes:
        triangulation: the m points (points_world_mm (m, 3), reproj_px, n_views, used).
        index: (n_cams, m) int64, the observation of each camera used by each
            point; valid only where `triangulation.used` is True.
    """

    triangulation: Triangulation
    index: np.ndarray

    def __len__(self) -> int:
        return len(self.triangulation.points_world_mm)

    @property
    def points_world_mm(self) -> np.ndarray:
        return self.triangulation.points_world_mm


def _essential(extrinsics: np.ndarray, i: int, j: int) -> np.ndarray:
    """E with x_j^T E x_i = 0 for normalised homogeneous x (cameras i -> j)."""
    Ri, ti = extrinsics[i, :, :3], extrinsics[i, :, 3]
    Rj, tj = extrinsics[j, :, :3], extrinsics[j, :, 3]
    R = Rj @ Ri.T
    t = tj - R @ ti
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    return tx @ R


def epipolar_distance_px(
    extrinsics: np.ndarray, focal_px: np.ndarray, i: int, j: int, xi: np.ndarray, xj: np.ndarray
) -> np.ndarray:
    """Symmetric epipolar distance [px] of every pair of observations.

    Args:
        xi: (a, 2) normalised observations in camera i; xj: (b, 2) in camera j.
    Returns:
        (a, b) max of the two point-to-epipolar-line distances, each in its own
        camera's pixels.
    """
    E = _essential(extrinsics, i, j)
    hi = np.concatenate([xi, np.ones((len(xi), 1))], axis=1)
    hj = np.concatenate([xj, np.ones((len(xj), 1))], axis=1)
    lj = hi @ E.T  # (a, 3) lines in camera j
    li = hj @ E  # (b, 3) lines in camera i
    alg = lj @ hj.T  # (a, b) x_j^T E x_i
    dj = np.abs(alg) / np.hypot(lj[:, 0], lj[:, 1])[:, None] * focal_px[j]
    di = np.abs(alg) / np.hypot(li[:, 0], li[:, 1])[None, :] * focal_px[i]
    return np.maximum(di, dj)


def _stack(observations: list[np.ndarray], available: list[np.ndarray]) -> np.ndarray:
    """Per-camera (n_k, 2) -> (C, max_n, 2), NaN where padded or not available."""
    n = max((len(o) for o in observations), default=0)
    out = np.full((len(observations), n, 2), np.nan)
    for k, (o, a) in enumerate(zip(observations, available, strict=True)):
        out[k, : len(o)][a] = o[a]
    return out


def _search(rig: RigArrays, obs: np.ndarray, config: CorrespondConfig, min_views: int):
    """One round: candidate pairs -> grown hypotheses -> triangulated (C, K) supports."""
    n_cams = len(rig)
    seeds = []  # (K, C) observation index, -1 = not in the hypothesis
    valid = ~np.isnan(obs[..., 0])  # (C, max_n)
    for i in range(n_cams):
        ai = np.flatnonzero(valid[i])
        if not len(ai):
            continue
        for j in range(i + 1, n_cams):
            aj = np.flatnonzero(valid[j])
            if not len(aj):
                continue
            d = epipolar_distance_px(rig.extrinsics, rig.focal_px, i, j, obs[i, ai], obs[j, aj])
            a, b = np.nonzero(d < config.epipolar_tol_px)
            if not len(a):
                continue
            s = np.full((len(a), n_cams), -1, dtype=np.int64)
            s[:, i] = ai[a]
            s[:, j] = aj[b]
            seeds.append(s)
    if not seeds:
        return None
    support = np.concatenate(seeds)  # (K, C)
    cam = np.arange(n_cams)[:, None]
    seen = support.T >= 0  # (C, K)
    pair_obs = np.where(seen[..., None], obs[cam, np.maximum(support.T, 0)], np.nan)
    seed_tri = triangulate(rig, pair_obs, method="linear", max_view_error_px=np.inf)
    X = seed_tri.points_world_mm
    front = np.all(np.isfinite(X), axis=1)
    # grow: nearest unused-by-seed observation in every other view, within tolerance
    proj = rig.project_normalised(np.where(front[:, None], X, 0.0))  # (C, K, 2)
    dx = proj[:, :, 0, None] - obs[:, None, :, 0]
    dy = proj[:, :, 1, None] - obs[:, None, :, 1]
    d2 = dx * dx + dy * dy  # (C, K, max_n) normalised^2
    d2[np.isnan(d2)] = np.inf
    nearest = np.argmin(d2, axis=2)
    dmin_px = np.sqrt(d2.min(axis=2)) * rig.focal_px[:, None]
    grow = ~seen & (dmin_px < config.reproj_tol_px) & front[None, :]
    support = np.where(grow.T, nearest.T, support)
    seen = support.T >= 0
    keep = front & (seen.sum(axis=0) >= min_views)
    if not keep.any():
        return None
    # a point seen by v views grows from each of its v (v - 1) / 2 seed pairs: keep one
    support = np.unique(support[keep], axis=0)
    seen = support.T >= 0
    grown_obs = np.where(seen[..., None], obs[cam, np.maximum(support.T, 0)], np.nan)
    tri = triangulate(rig, grown_obs, max_view_error_px=config.reproj_tol_px,
                      min_views=min_views)
    return support, tri


def _accept(support: np.ndarray, tri: Triangulation, taken: np.ndarray):
    """Greedy unique assignment: most views first, then smallest error.

    Marks the observations of the accepted hypotheses in `taken` (C, max_n).
    """
    ok = np.all(np.isfinite(tri.points_world_mm), axis=1)
    order = np.lexsort((tri.reproj_px, -tri.n_views))
    order = order[ok[order]]
    n_max = taken.shape[1]
    # observation keys cam * n_max + index of every hypothesis' used views
    keys = np.where(tri.used.T, np.arange(support.shape[1]) * n_max + support, -1)
    used_keys = set(np.flatnonzero(taken.ravel()).tolist())
    chosen = []
    for h, row in zip(order.tolist(), keys[order].tolist(), strict=True):
        obs_keys = [k for k in row if k >= 0]
        if used_keys.isdisjoint(obs_keys):
            used_keys.update(obs_keys)
            chosen.append(h)
    flat = np.zeros(taken.size, bool)
    flat[list(used_keys)] = True
    taken |= flat.reshape(taken.shape)
    return np.array(chosen, dtype=np.int64)


def correspond(
    rig: RigArrays, observations: list[np.ndarray], config: CorrespondConfig | None = None,
    available: list[np.ndarray] | None = None,
) -> Correspondence:
    """Find 3-D points from unlabeled normalised observations of every camera.

    The search of the module docstring in compiled code with spatial indexes
    (irtrack.correspond.search_kernels: O(C^2 n log n) epipolar work and O(K C log n) growth per
    pass), equal to `correspond_reference` (tests).

    Args:
        rig: stacked cameras, C of them.
        observations: C arrays (n_k, 2) of ideal normalised coordinates.
        config: tolerances.
        available: C bool arrays (n_k,), observations that may be used (None = all).
    Returns:
        Correspondence with m points; `index` refers into `observations`.
    """
    return _correspond(rig, observations, config, available, _compiled_pass)


def correspond_reference(
    rig: RigArrays, observations: list[np.ndarray], config: CorrespondConfig | None = None,
    available: list[np.ndarray] | None = None,
) -> Correspondence:
    """`correspond` in numpy, exhaustively (every pair of observations of every camera
    pair tested, every hypothesis grown against every observation): the statement of the
    algorithm and the twin the compiled search is tested against."""
    return _correspond(rig, observations, config, available, _numpy_pass)


def _numpy_pass(rig, free, taken, config, min_views):
    found = _search(rig, free, config, min_views)
    if found is None:
        return None
    support, tri = found
    c = _accept(support, tri, taken)
    return support[c], Triangulation(tri.points_world_mm[c], tri.reproj_px[c], tri.n_views[c],
                                     tri.used[:, c], tri.view_error_px[:, c])


def _compiled_pass(rig, free, taken, config, min_views):
    support, points, rms, n_views, used, err = search_pass(
        rig.extrinsics, rig.focal_px, np.ascontiguousarray(free), taken,
        float(config.epipolar_tol_px), float(config.reproj_tol_px), int(min_views))
    return support, Triangulation(points, rms, n_views, used, err)


def _correspond(rig, observations, config, available, one_pass) -> Correspondence:
    config = config or CorrespondConfig()
    n_cams = len(rig)
    if len(observations) != n_cams:
        raise ConfigError(f"correspond: expected {n_cams} observation arrays (one per camera),"
                          f" found {len(observations)}")
    if available is None:
        available = [np.ones(len(o), bool) for o in observations]
    obs = _stack(observations, available)
    taken = np.isnan(obs[..., 0])  # padded / unavailable count as taken
    min_views = min(config.min_views, n_cams)
    passes = [min_views] * config.max_rounds
    if config.allow_two_view and min_views > 2:
        passes.append(2)
    points, rms, n_views, used, err, index = [], [], [], [], [], []
    for mv in passes:
        free = np.where(taken[..., None], np.nan, obs)
        found = one_pass(rig, free, taken, config, mv)
        if found is None or not len(found[0]):
            continue
        support, tri = found
        points.append(tri.points_world_mm)
        rms.append(tri.reproj_px)
        n_views.append(tri.n_views)
        used.append(tri.used)
        err.append(tri.view_error_px)
        index.append(np.maximum(support.T, 0))
    if not points:
        tri = Triangulation(np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64),
                            np.zeros((n_cams, 0), bool), np.zeros((n_cams, 0)))
        return Correspondence(tri, np.zeros((n_cams, 0), np.int64))
    tri = Triangulation(np.concatenate(points), np.concatenate(rms), np.concatenate(n_views),
                        np.concatenate(used, axis=1), np.concatenate(err, axis=1))
    return Correspondence(tri, np.concatenate(index, axis=1))
