"""Bundle adjustment: sparse Levenberg-Marquardt on the normal equations.

Why not `scipy.optimize.least_squares`: on this problem (thousands of points,
a focal-length column ~1e4 smaller than the rotation columns) trf + lsmr had
not converged after 300 evaluations (SPEC.md section 6). LM on the normal
equations with purely relative (Marquardt) damping, A + lambda diag(A), solved
by the Schur complement on the camera block, converges in tens of iterations;
an absolute damping floor would freeze f, so there is none.

Residuals:
- reprojection, per observation (2,) [px], under a Huber loss on its norm;
- wand length |X_last - X_first| - L and middle-LED position
  X_k - (X_0 + rho_k (X_last - X_0)), each divided by its expected sigma [mm];
- without a wand, a scale prior on the baseline of one camera to the gauge
  camera (the scene scale is otherwise free).
The gauge camera's pose is fixed; a wand (or the prior) fixes the scale.

Observations: flat arrays cam (n,), frame (n,), point (n,), uv_px (n, 2).
Points are grouped by frame: a frame's points form one (3 m x 3 m) block of
the point matrix (the wand residuals couple them), m = points per frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calibration.model import N_CAMERA_PARAMETERS, RigState, apply_step, project, skew
from calibration.sightings import Sightings
from irtrack.errors import CalibrationError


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


@dataclass(frozen=True)
class BundleOptions:
    """What bundle adjustment fits and how.

    wand_offsets_mm: LED offsets along the wand [mm] (None: no wand residuals).
    wand_sigma_mm: expected sigma of the wand length and of the middle LED's
        position on the bar [mm] (a rigid, measured wand: ~0.01-0.05 mm).
    scale_prior: (camera index, baseline) fixing the scale without a wand.
    """

    fit_focal: bool = True
    fit_principal_point: bool = False
    fit_k1: bool = True
    fit_k2: bool = False
    wand_offsets_mm: tuple[float, ...] | None = None
    wand_sigma_mm: float = 0.02
    gauge_camera: int = 0
    scale_prior: tuple[int, float] | None = None
    max_iterations: int = 100
    tolerance: float = 1e-10


@dataclass(frozen=True)
class BundleInfo:
    iterations: int
    cost_initial: float
    cost_final: float
    converged: bool


def huber(e: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Huber cost rho(e) (= e^2 inside delta) and IRLS weight rho'/(2e) of norms e."""
    inside = e <= delta
    rho = np.where(inside, e * e, 2.0 * delta * e - delta * delta)
    with np.errstate(divide="ignore", invalid="ignore"):
        weight = np.where(inside, 1.0, delta / e)
    return rho, weight


def active_points(obs: Observations, inlier: np.ndarray) -> np.ndarray:
    """(n_frames, n_points) bool: points with >= 2 inlier observations."""
    counts = np.zeros((obs.n_frames, obs.n_points), dtype=np.int64)
    np.add.at(counts, (obs.frame[inlier], obs.point[inlier]), 1)
    return counts >= 2


def reprojection_errors(state: RigState, obs: Observations) -> np.ndarray:
    """(n,) reprojection error norms [px] of every observation (NaN if behind)."""
    uv = project(state, obs.cam, state.points[obs.frame, obs.point])
    return np.linalg.norm(uv - obs.uv_px, axis=-1)


class _Problem:
    """Residuals and normal equations of one bundle adjustment (pure given inputs)."""

    def __init__(self, obs: Observations, inlier: np.ndarray, options: BundleOptions,
                 free: np.ndarray, huber_px: float):
        self.obs = obs
        self.options = options
        self.free = free
        self.free_index = np.flatnonzero(free.reshape(-1))
        self.huber_px = huber_px
        self.active = active_points(obs, inlier)
        self.use = inlier & self.active[obs.frame, obs.point]
        m = obs.n_points
        self.wand_frames = np.zeros(0, dtype=np.int64)
        if options.wand_offsets_mm is not None:
            off = np.asarray(options.wand_offsets_mm, dtype=np.float64)
            self.length = off[-1] - off[0]
            self.rho = (off[1:-1] - off[0]) / self.length
            self.wand_frames = np.flatnonzero(self.active.all(axis=1))
            if m != len(off):
                raise CalibrationError(f"wand has {len(off)} LEDs, sightings {m} points")

    # -- residual pieces
    def _wand(self, points: np.ndarray, jacobians: bool):
        """Wand residuals (n_wf, 1 + 3 (m - 2)) and their Jacobian (n_wf, r, 3 m)."""
        P = points[self.wand_frames]  # (n_wf, m, 3)
        sigma = self.options.wand_sigma_mm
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
        sigma = 1e-4 * baseline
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
        total = float(rho.sum())
        if len(self.wand_frames):
            res, _ = self._wand(state.points, False)
            total += float((res * res).sum())
        r, _ = self._scale_prior(state, False)
        return 0.5 * (total + r * r)

    def normal_equations(self, state: RigState):
        """U (n_free, n_free), W (C, F, 11, 3m), V (F, 3m, 3m), g_cam, g_point, cost."""
        obs = self.obs
        C, F, m = obs.n_cams, obs.n_frames, obs.n_points
        P = N_CAMERA_PARAMETERS
        sel = np.flatnonzero(self.use)
        cam, frame, point = obs.cam[sel], obs.frame[sel], obs.point[sel]
        uv, Jc, Jp = project(state, cam, state.points[frame, point], jacobians=True)
        r = uv - obs.uv_px[sel]
        e = np.linalg.norm(r, axis=-1)
        rho, w = huber(e, self.huber_px)
        cost = 0.5 * float(rho.sum())
        Jc_w = Jc * w[:, None, None]
        Jp_w = Jp * w[:, None, None]
        U_blocks = np.zeros((C, P, P))
        g_cam = np.zeros((C, P))
        for c in range(C):
            mine = cam == c
            Jw = Jc_w[mine].reshape(-1, P)
            U_blocks[c] = Jw.T @ Jc[mine].reshape(-1, P)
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
        W = np.zeros((C, F, P, m, 3))
        W[cam, frame, :, point, :] = np.matmul(Jc_w.transpose(0, 2, 1), Jp)
        V = V.reshape(F, 3 * m, 3 * m)
        g_point = g_point.reshape(F, 3 * m)
        W = W.reshape(C, F, P, 3 * m)
        if len(self.wand_frames):
            res, J = self._wand(state.points, True)
            cost += 0.5 * float((res * res).sum())
            V[self.wand_frames] += np.einsum("nki,nkj->nij", J, J)
            g_point[self.wand_frames] += np.einsum("nki,nk->ni", J, res)
        U = np.zeros((C * P, C * P))
        for c in range(C):
            U[c * P:(c + 1) * P, c * P:(c + 1) * P] = U_blocks[c]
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
        idx = self.free_index
        return U[np.ix_(idx, idx)], W, V, g_cam[idx], g_point, cost

    def solve(self, U, W, V, g_cam, g_point, lam: float):
        """Damped step (d_cam (C, 11), d_points (F, m, 3)) by the Schur complement."""
        C, F = W.shape[0], W.shape[1]
        P = N_CAMERA_PARAMETERS
        Ua = U + lam * np.diag(np.diag(U))
        Va = V.copy()
        diag = np.einsum("fii->fi", Va)
        diag *= 1.0 + lam
        Vinv = np.linalg.inv(Va)
        Wf = W.transpose(0, 2, 1, 3).reshape(C * P, F, -1)[self.free_index]  # (n_free, F, 3m)
        Y = np.matmul(Wf.transpose(1, 0, 2), Vinv).transpose(1, 0, 2)  # W V^-1
        n_free = len(self.free_index)
        Yf = Y.reshape(n_free, -1)
        S = Ua - Yf @ Wf.reshape(n_free, -1).T
        rhs = -g_cam + Yf @ g_point.reshape(-1)
        scale = 1.0 / np.sqrt(np.maximum(np.diag(S), 1e-300))
        try:
            dc = scale * np.linalg.solve(S * scale[:, None] * scale[None, :], rhs * scale)
        except np.linalg.LinAlgError:
            dc = scale * np.linalg.lstsq(S * scale[:, None] * scale[None, :], rhs * scale,
                                         rcond=None)[0]
        dp = np.einsum("fij,fj->fi", Vinv, -g_point - np.einsum("afi,a->fi", Wf, dc))
        d_cam = np.zeros(C * P)
        d_cam[self.free_index] = dc
        return d_cam.reshape(C, P), dp.reshape(F, self.obs.n_points, 3)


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
        free: (n_cams, 11) bool, free camera parameters (model.free_mask).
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
        U, W, V, g_cam, g_point, cost = problem.normal_equations(state)
        improved = False
        while lam < 1e12:
            d_cam, d_points = problem.solve(U, W, V, g_cam, g_point, lam)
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
