"""Bundle adjustment: sparse Levenberg-Marquardt on the normal equations.

Why not `scipy.optimize.least_squares`: on this problem (thousands of points,
a focal-length column ~1e4 smaller than the rotation columns) trf + lsmr had
not converged after 300 evaluations (SPEC.md section 6). LM on the normal
equations with purely relative (Marquardt) damping, A + lambda diag(A), solved
by the Schur complement on the camera block, converges in tens of iterations;
an absolute damping floor would freeze f, so there is none.

Residuals (the cost is pixel_sigma^2 x chi^2 once pixel_sigma and the camera
weights are the measured centroid noise):
- reprojection, per observation (2,) [px], under a Huber loss on its norm,
  weighted per camera by (pixel_sigma / sigma_camera)^2;
- wand length |X_last - X_first| - L and middle-LED position
  X_k - (X_0 + rho_k (X_last - X_0)), each divided by its expected sigma [mm];
- without a wand, a scale prior on the baseline of one camera to the gauge
  camera (the scene scale is otherwise free);
- a surveyed target's points: fixed, or pulled to their surveyed positions.
The gauge camera's pose is fixed and a wand (or the prior) fixes the scale; a
surveyed target fixes the gauge itself, and every pose is free.

Observations: flat arrays cam (n,), frame (n,), point (n,), uv_px (n, 2).
Points are grouped by frame: a frame's points form one (3 m x 3 m) block of
the point matrix (the wand residuals couple them), m = points per frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calibration.model import (
    N_CAMERA_PARAMETERS,
    RigState,
    apply_step,
    camera_runs,
    project,
    skew,
)
from calibration.sightings import Sightings
from irtrack.records.errors import CalibrationError


@dataclass(frozen=True, eq=False)
class Observations:
    """Flat observations: cam, frame, point (n,) int; uv_px (n, 2) pixels."""

    cam: np.ndarray
    frame: np.ndarray
    point: np.ndarray
    uv_px: np.ndarray
    n_cams: int
    n_frames: int
    n_points: int

    @staticmethod
    def from_sightings(sightings: Sightings) -> Observations:
        c, f, p = np.nonzero(sightings.seen)
        return Observations(c, f, p, sightings.uv_px[c, f, p], sightings.n_cams,
                            sightings.n_frames, sightings.n_points)

    def __len__(self) -> int:
        return len(self.cam)


@dataclass(frozen=True, eq=False)
class BundleOptions:
    """What bundle adjustment fits and how.

    wand_offsets_mm: LED offsets along the wand [mm] (None: no wand residuals).
    wand_sigma_mm: expected sigma of the wand length and of the middle LED's
        position on the bar [mm] (a rigid, measured wand: ~0.01-0.05 mm).
    gauge_camera: the camera whose pose is fixed (None: a target fixes the gauge).
    scale_prior: (camera index, baseline) fixing the scale without a wand.
    pixel_sigma: the reference centroid noise per axis [px]: the wand, scale and
        target residuals are in units of their sigma times this, so the cost is
        pixel_sigma^2 x chi^2 when it is the true noise (1.0 weighs them as if the
        noise were 1 px, i.e. stiffly, for the start-up solves).
    camera_weights: (n_cams,) weights of each camera's squared pixel residuals,
        (pixel_sigma / sigma_camera)^2 (None: all 1).
    points: "free" (wand or LED points, triangulated), "fixed" (a surveyed target,
        known), or "prior" (a surveyed target refined: each point pulled to
        `point_prior` (n_frames, n_points, 3) with sigma `point_prior_sigma` [mm]).
    """

    wand_offsets_mm: tuple[float, ...] | None = None
    wand_sigma_mm: float = 0.02
    gauge_camera: int | None = 0
    scale_prior: tuple[int, float] | None = None
    pixel_sigma: float = 1.0
    camera_weights: tuple[float, ...] | None = None
    points: str = "free"
    point_prior: np.ndarray | None = None
    point_prior_sigma: float = 0.1
    max_iterations: int = 100
    tolerance: float = 1e-10


@dataclass(frozen=True)
class BundleInfo:
    iterations: int
    cost_initial: float
    cost_final: float
    converged: bool


@dataclass(frozen=True, eq=False)
class Linearisation:
    """The normal equations of one state, over every camera parameter.

    U: (C P, C P) camera block; W: (F, C P, 3 m) camera-point block; V: (F, 3 m, 3 m)
    point blocks (wand and prior terms included); g_cam (C P,), g_point (F, 3 m):
    gradients; cost: the robust cost. Per used observation (k of them): sel (k,)
    its index in the Observations, J_cam (k, 2, P), J_point (k, 2, 3), weight (k,)
    (camera weight x Huber weight), residual_px (k, 2). P = N_CAMERA_PARAMETERS.
    """

    U: np.ndarray
    W: np.ndarray
    V: np.ndarray
    g_cam: np.ndarray
    g_point: np.ndarray
    cost: float
    sel: np.ndarray
    J_cam: np.ndarray
    J_point: np.ndarray
    weight: np.ndarray
    residual_px: np.ndarray
    points_fixed: bool


def huber(e: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Huber cost rho(e) (= e^2 inside delta) and IRLS weight rho'/(2e) of norms e."""
    inside = e <= delta
    rho = np.where(inside, e * e, 2.0 * delta * e - delta * delta)
    with np.errstate(divide="ignore", invalid="ignore"):
        weight = np.where(inside, 1.0, delta / e)
    return rho, weight


def active_points(obs: Observations, inlier: np.ndarray, min_views: int = 2) -> np.ndarray:
    """(n_frames, n_points) bool: points with >= min_views inlier observations."""
    counts = np.zeros((obs.n_frames, obs.n_points), dtype=np.int64)
    np.add.at(counts, (obs.frame[inlier], obs.point[inlier]), 1)
    return counts >= min_views


def reprojection_errors(state: RigState, obs: Observations) -> np.ndarray:
    """(n,) reprojection error norms [px] of every observation (NaN if behind)."""
    uv = project(state, obs.cam, state.points[obs.frame, obs.point])
    return np.linalg.norm(uv - obs.uv_px, axis=-1)


def schur(U: np.ndarray, W: np.ndarray, V: np.ndarray, g_cam: np.ndarray,
          g_point: np.ndarray, free_index: np.ndarray, lam: float = 0.0):
    """Reduced camera system of the free parameters: (S, rhs, V^-1, W_free).

    S = U' - W V'^-1 W^T and rhs = -g_cam + W V'^-1 g_point, with the damping
    U' = U + lam diag(U), V' = V (1 + lam) on the diagonal; U, g_cam already over
    the free parameters, W (F, C P, 3m) over all; W_free (F, n_free, 3m).
    """
    Va = V.copy()
    diag = np.einsum("fii->fi", Va)
    diag *= 1.0 + lam
    Vinv = np.linalg.inv(Va)
    Wf = W[:, free_index, :]
    Y = np.matmul(Wf, Vinv)  # W V^-1, frame by frame
    S = U + lam * np.diag(np.diag(U)) - np.tensordot(Y, Wf, axes=([0, 2], [0, 2]))
    rhs = -g_cam + np.einsum("fai,fi->a", Y, g_point)
    return S, rhs, Vinv, Wf


def solve_scaled(S: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """S x = rhs with Jacobi scaling (columns differ by ~1e4); least squares if singular."""
    scale = 1.0 / np.sqrt(np.maximum(np.diag(S), 1e-300))
    A = S * scale[:, None] * scale[None, :]
    try:
        return scale * np.linalg.solve(A, rhs * scale)
    except np.linalg.LinAlgError:
        return scale * np.linalg.lstsq(A, rhs * scale, rcond=None)[0]


class _Problem:
    """Residuals and normal equations of one bundle adjustment (pure given inputs)."""

    def __init__(self, obs: Observations, inlier: np.ndarray, options: BundleOptions,
                 free: np.ndarray, huber_px: float):
        self.obs = obs
        self.options = options
        self.free = free
        self.free_index = np.flatnonzero(free.reshape(-1))
        self.huber_px = huber_px
        if options.points not in ("free", "fixed", "prior"):
            raise CalibrationError(f"bundle points={options.points!r}: expected free, fixed"
                                   " or prior")
        self.points_fixed = options.points == "fixed"
        self.active = active_points(obs, inlier, 2 if options.points == "free" else 1)
        self.use = inlier & self.active[obs.frame, obs.point]
        weights = (np.ones(obs.n_cams) if options.camera_weights is None
                   else np.asarray(options.camera_weights, dtype=np.float64))
        self.obs_weight = weights[obs.cam]
        key = (obs.cam[self.use] * obs.n_frames + obs.frame[self.use]) * obs.n_points \
            + obs.point[self.use]
        self.unique = len(np.unique(key)) == len(key)  # repeated sightings: accumulate W
        m = obs.n_points
        self.wand_frames = np.zeros(0, dtype=np.int64)
        if options.wand_offsets_mm is not None and options.points == "free":
            off = np.asarray(options.wand_offsets_mm, dtype=np.float64)
            self.length = off[-1] - off[0]
            self.rho = (off[1:-1] - off[0]) / self.length
            self.wand_frames = np.flatnonzero(self.active.all(axis=1))
            if m != len(off):
                raise CalibrationError(f"wand has {len(off)} LEDs, sightings {m} points")
        if options.points == "prior":
            self.prior = np.asarray(options.point_prior, dtype=np.float64)
            self.prior_weight = (options.pixel_sigma / options.point_prior_sigma) ** 2

    # -- residual pieces
    def _wand(self, points: np.ndarray, jacobians: bool):
        """Wand residuals (n_wf, 1 + 3 (m - 2)) and their Jacobian (n_wf, r, 3 m), in
        units of pixel_sigma x their sigma."""
        P = points[self.wand_frames]  # (n_wf, m, 3)
        sigma = self.options.wand_sigma_mm / self.options.pixel_sigma
        d = P[:, -1] - P[:, 0]
        dist = np.linalg.norm(d, axis=-1)
        r_len = (dist - self.length) / sigma
        mids = P[:, 1:-1] - (P[:, :1] + self.rho[None, :, None] * d[:, None, :])
        res = np.concatenate([r_len[:, None], mids.reshape(len(P), -1) / sigma], axis=1)
        if not jacobians:
            return res, None
        m = P.shape[1]
        J = np.zeros((len(P), res.shape[1], 3 * m))
        u = d / dist[:, None]
        J[:, 0, 0:3] = -u / sigma
        J[:, 0, 3 * (m - 1):] = u / sigma
        eye = np.eye(3) / sigma
        for k, rho in enumerate(self.rho):
            rows = slice(1 + 3 * k, 4 + 3 * k)
            J[:, rows, 0:3] = -(1.0 - rho) * eye
            J[:, rows, 3 * (k + 1):3 * (k + 2)] = eye
            J[:, rows, 3 * (m - 1):] = -rho * eye
        return res, J

    def _scale_prior(self, state: RigState, jacobian: bool):
        if self.options.scale_prior is None:
            return 0.0, None
        g, baseline = self.options.scale_prior
        root = self.options.gauge_camera
        c = state.centers
        d = c[g] - c[root]
        sigma = 1e-4 * baseline / self.options.pixel_sigma
        r = (np.linalg.norm(d) - baseline) / sigma
        if not jacobian:
            return r, None
        u = d / np.linalg.norm(d)
        J = np.zeros(N_CAMERA_PARAMETERS)
        J[0:3] = u @ (-state.R[g].T @ skew(state.t[g])) / sigma
        J[3:6] = u @ (-state.R[g].T) / sigma
        return r, J

    def cost(self, state: RigState) -> float:
        obs = self.obs
        uv = project(state, obs.cam[self.use], state.points[obs.frame[self.use],
                                                            obs.point[self.use]])
        e = np.linalg.norm(uv - obs.uv_px[self.use], axis=-1)
        if not np.all(np.isfinite(e)):
            return np.inf
        rho, _ = huber(e, self.huber_px)
        total = float((self.obs_weight[self.use] * rho).sum())
        if len(self.wand_frames):
            res, _ = self._wand(state.points, False)
            total += float((res * res).sum())
        if self.options.points == "prior":
            total += self.prior_weight * float(((state.points - self.prior) ** 2).sum())
        r, _ = self._scale_prior(state, False)
        return 0.5 * (total + r * r)

    def linearise(self, state: RigState) -> Linearisation:
        """The normal equations over every camera parameter (see Linearisation)."""
        obs = self.obs
        C, F, m = obs.n_cams, obs.n_frames, obs.n_points
        P = N_CAMERA_PARAMETERS
        sel = np.flatnonzero(self.use)
        cam, frame, point = obs.cam[sel], obs.frame[sel], obs.point[sel]
        uv, Jc, Jp = project(state, cam, state.points[frame, point], jacobians=True)
        r = uv - obs.uv_px[sel]
        e = np.linalg.norm(r, axis=-1)
        rho, w = huber(e, self.huber_px)
        a = self.obs_weight[sel]
        cost = 0.5 * float((a * rho).sum())
        w = w * a
        Jc_w = Jc * w[:, None, None]
        Jp_w = Jp * w[:, None, None]
        U = np.zeros((C * P, C * P))
        g_cam = np.zeros((C, P))
        for c, mine in camera_runs(cam):
            Jw = Jc_w[mine].reshape(-1, P)
            U[c * P:(c + 1) * P, c * P:(c + 1) * P] = Jw.T @ Jc[mine].reshape(-1, P)
            g_cam[c] = Jw.T @ r[mine].reshape(-1)
        flat = frame * m + point  # several cameras see one point: accumulate
        Jp_wT = Jp_w.transpose(0, 2, 1)
        JtJ = np.matmul(Jp_wT, Jp).reshape(-1, 9)
        Jtr = np.matmul(Jp_wT, r[:, :, None])[:, :, 0]
        V_diag = np.stack([np.bincount(flat, JtJ[:, i], F * m) for i in range(9)], axis=-1)
        V_diag = V_diag.reshape(F, m, 3, 3)
        V = np.zeros((F, m, 3, m, 3))
        for k in range(m):
            V[:, k, :, k, :] = V_diag[:, k]
        g_point = np.stack([np.bincount(flat, Jtr[:, i], F * m) for i in range(3)], axis=-1)
        # W (F, C P, 3 m) filled as (F C m, P, 3) blocks, one per observation
        W = np.zeros((F * C * m, P, 3))
        cross = np.matmul(Jc_w.transpose(0, 2, 1), Jp)
        block = (frame * C + cam) * m + point
        if self.unique:
            W[block] = cross
        else:
            np.add.at(W, block, cross)
        W = W.reshape(F, C, m, P, 3).transpose(0, 1, 3, 2, 4).reshape(F, C * P, 3 * m)
        V = V.reshape(F, 3 * m, 3 * m)
        g_point = g_point.reshape(F, 3 * m)
        if len(self.wand_frames):
            res, J = self._wand(state.points, True)
            cost += 0.5 * float((res * res).sum())
            V[self.wand_frames] += np.einsum("nki,nkj->nij", J, J)
            g_point[self.wand_frames] += np.einsum("nki,nk->ni", J, res)
        if self.options.points == "prior":
            d = (state.points - self.prior).reshape(F, 3 * m)
            cost += 0.5 * self.prior_weight * float((d * d).sum())
            V += self.prior_weight * np.eye(3 * m)[None]
            g_point += self.prior_weight * d
        g_cam = g_cam.reshape(-1)
        r_prior, J_prior = self._scale_prior(state, True)
        if J_prior is not None:
            g = self.options.scale_prior[0]
            block = slice(g * P, (g + 1) * P)
            U[block, block] += np.outer(J_prior, J_prior)
            g_cam[block] += J_prior * r_prior
            cost += 0.5 * r_prior * r_prior
        inactive = ~self.active.reshape(F, m)
        if inactive.any():  # no residuals: keep these points where they are
            diag = np.repeat(inactive, 3, axis=1).astype(np.float64)
            V += diag[:, :, None] * np.eye(3 * m)[None]
        return Linearisation(U, W, V, g_cam, g_point, cost, sel, Jc, Jp, w, r,
                             self.points_fixed)

    def solve(self, lin: Linearisation, lam: float):
        """Damped step (d_cam (C, 13), d_points (F, m, 3)), by the Schur complement
        (or on the cameras alone when the points are fixed)."""
        idx = self.free_index
        C, F = self.obs.n_cams, self.obs.n_frames
        P = N_CAMERA_PARAMETERS
        U, g_cam = lin.U[np.ix_(idx, idx)], lin.g_cam[idx]
        d_cam = np.zeros(C * P)
        if self.points_fixed:
            d_cam[idx] = solve_scaled(U + lam * np.diag(np.diag(U)), -g_cam)
            return d_cam.reshape(C, P), np.zeros((F, self.obs.n_points, 3))
        S, rhs, Vinv, Wf = schur(U, lin.W, lin.V, g_cam, lin.g_point, idx, lam)
        dc = solve_scaled(S, rhs)
        dp = np.einsum("fij,fj->fi", Vinv, -lin.g_point - np.einsum("fai,a->fi", Wf, dc))
        d_cam[idx] = dc
        return d_cam.reshape(C, P), dp.reshape(F, self.obs.n_points, 3)


def linearise(state: RigState, obs: Observations, inlier: np.ndarray, free: np.ndarray,
              options: BundleOptions, huber_px: float = 1.0) -> Linearisation:
    """The normal equations of `state` under the same cost as bundle_adjust."""
    return _Problem(obs, np.asarray(inlier, bool), options, free, huber_px).linearise(state)


def bundle_adjust(
    state: RigState,
    obs: Observations,
    inlier: np.ndarray,
    free: np.ndarray,
    options: BundleOptions,
    huber_px: float = 1.0,
    progress: Callable[[int, float], None] | None = None,
) -> tuple[RigState, BundleInfo]:
    """Minimise the robust cost from `state`; returns the new state and a summary.

    Args:
        state: initial cameras and points.
        obs: observations; inlier (n,) bool selects those used.
        free: (n_cams, 13) bool, free camera parameters (model.free_mask).
        options: wand / scale residuals and stopping rule.
        huber_px: Huber threshold on the reprojection error norm [px].
        progress: called (iteration, cost) after each iteration.
    """
    problem = _Problem(obs, np.asarray(inlier, bool), options, free, huber_px)
    cost = problem.cost(state)
    cost0 = cost
    lam = 1e-3
    converged = False
    it = 0
    for it in range(1, options.max_iterations + 1):
        lin = problem.linearise(state)
        cost = lin.cost
        improved = False
        while lam < 1e12:
            d_cam, d_points = problem.solve(lin, lam)
            trial = apply_step(state, d_cam, d_points)
            new_cost = problem.cost(trial)
            if new_cost < cost:
                improved = True
                break
            lam *= 6.0
        if progress is not None:
            progress(it, min(cost, new_cost) if improved else cost)
        if not improved:
            converged = True  # no descent direction left at machine precision
            break
        relative = (cost - new_cost) / max(cost, 1e-300)
        state = trial
        lam = max(lam / 4.0, 1e-12)
        if relative < options.tolerance:
            cost = new_cost
            converged = True
            break
        cost = new_cost
    return state, BundleInfo(it, cost0, cost, converged)
