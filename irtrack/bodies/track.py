"""Tracking of several rigid bodies among unlabeled 3-D points, frame set after frame set.

Per frame set (points (m, 3) [mm], time [s]):
  1. predict every tracked body (irtrack.bodies.pose_filter, constant velocity);
  2. claim: each tracked body's markers at their predicted places, one point per marker and
     each point to one marker over all bodies (scipy's linear_sum_assignment on the
     distances within each marker's gate: tolerance + gate_sigma x the prediction's SD);
  3. fit: the robust rigid fit of irtrack.bodies.identify.refine on the claimed points
     (markers beyond tolerance dropped, others within tolerance picked up);
  4. bodies not measured so far (never found, coasting or lost): identification among the
     points nobody claimed (irtrack.bodies.identify), a body's prediction winning ties
     between near-identical sets, so identity is kept through crossings and re-acquired
     on the first frame set with >= 3 of its markers after an occlusion;
  5. update each measured body's filter with the fit and its covariance from the marker
     residuals; the pose reported is the filter's (the fit where it is well determined,
     the prediction along the directions a poor view leaves loose), with its covariance.

Status of a body in a frame set: "tracked" (measured), "predicted" (coasting, no pose
written), "lost", or "misfit": a marker claimed within the gate but beyond its tolerance
in `misfit_frames` frame sets in a row (a bent mount, a marker knocked off its place), or
no fit within tolerance of the markers claimed. A misfit body's pose is not reported (it is
still followed on its good markers, and the flag clears once the marker is back); or
"uncertain": measured, but the filtered pose's rotation SD exceeds max_rotation_sd_deg (3
markers nearly on a line, seen just after an occlusion, leave the rotation about that line
loose): not reported as a valid pose either.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.transform import Rotation

from irtrack.bodies.identify import MIN_MARKERS, BodyMatch, SetIndex, identify, refine
from irtrack.bodies.pose_filter import PoseFilter, PoseFilterConfig, pose_covariance
from irtrack.records.errors import ConfigError
from irtrack.records.marker_set import MarkerSet

STATUSES = ("tracked", "predicted", "lost", "misfit", "uncertain")


@dataclass(frozen=True)
class BodyTrackerConfig:
    """Settings of the body tracker.

    Attributes:
        filter: the pose filter's noise model.
        gate_sigma: claim gate growth in SDs of a predicted marker.
        max_gate_mm: largest claim gate [mm].
        max_gap_frames: frame sets a body coasts on its prediction before it is lost.
        prior_radius_mm: a lost body's last position wins identification ties within this
            radius plus its speed times the time since [mm].
        misfit_frames: frame sets in a row with a marker beyond tolerance that flag a misfit.
        max_rotation_sd_deg: a pose whose rotation SD (from the covariance) exceeds this is
            "uncertain", not reported [deg].
    """

    filter: PoseFilterConfig = field(default_factory=PoseFilterConfig)
    gate_sigma: float = 5.0
    max_gate_mm: float = 15.0
    max_gap_frames: int = 25
    prior_radius_mm: float = 60.0
    misfit_frames: int = 5
    max_rotation_sd_deg: float = 0.5

    def __post_init__(self):
        for name in ("gate_sigma", "max_gate_mm", "prior_radius_mm", "max_rotation_sd_deg"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ConfigError(f"BodyTrackerConfig.{name} must be > 0, found"
                                  f" {getattr(self, name)!r}")
        if self.max_gap_frames < 0 or self.misfit_frames < 1:
            raise ConfigError("BodyTrackerConfig: max_gap_frames >= 0 and misfit_frames >= 1")


@dataclass(frozen=True, eq=False)
class BodyPose:
    """One body in one frame set.

    Attributes:
        name: the set's name; status: one of STATUSES.
        position_mm: (3,) the pivot in the world [mm] (NaN unless tracked).
        R_world_from_body: (3, 3) (NaN unless tracked).
        residual_mm: RMS marker residual of the fit [mm]; mean_error_mm: mean distance.
        markers_used: markers in the fit; point_of_marker: (n_rigid,) point per rigid
            marker, -1 where none.
        cov_position_mm2: (3, 3) of the body origin; cov_rotation_rad2: (3, 3) of the
            rotation vector; the filter's, fed by the marker residuals
            (pose_filter.pose_covariance).
    """

    name: str
    status: str
    position_mm: np.ndarray
    R_world_from_body: np.ndarray
    residual_mm: float
    mean_error_mm: float
    markers_used: int
    point_of_marker: np.ndarray
    cov_position_mm2: np.ndarray
    cov_rotation_rad2: np.ndarray

    @property
    def valid(self) -> bool:
        return self.status == "tracked"

    @property
    def quaternion_wxyz(self) -> np.ndarray:
        """(4,) unit quaternion of R_world_from_body, w >= 0 (NaN unless tracked)."""
        if not self.valid:
            return np.full(4, np.nan)
        x, y, z, w = Rotation.from_matrix(self.R_world_from_body).as_quat()
        return np.array([w, x, y, z]) * (1.0 if w >= 0 else -1.0)


@dataclass(frozen=True, eq=False)
class BodyFrameResult:
    """Every body of one frame set, and the host time it took [s]."""

    frame: int
    time_s: float
    bodies: list[BodyPose]
    points_world_mm: np.ndarray
    timing_s: float


class _Track:
    def __init__(self):
        self.filter: PoseFilter | None = None
        self.gap = 0
        self.deviating: np.ndarray | None = None  # per rigid marker, frames in a row
        self.last_time_s = 0.0


class BodyTracker:
    """Rigid bodies among unlabeled 3-D points with identity between frame sets.

    Args:
        sets: the bodies' marker sets (their rigid parts are tracked).
        config: BodyTrackerConfig.
    """

    def __init__(self, sets: list[MarkerSet], config: BodyTrackerConfig | None = None):
        names = [s.name for s in sets]
        if len(set(names)) != len(names):
            raise ConfigError(f"body names must be unique, found {names}")
        self.config = config or BodyTrackerConfig()
        self.index = SetIndex(list(sets))
        self.sets = self.index.sets
        self.tracks = [_Track() for _ in self.sets]
        for tr, s in zip(self.tracks, self.sets, strict=True):
            tr.deviating = np.zeros(len(s), np.int64)
        self.last_time_s: float | None = None
        self.frame_index = 0

    def process(self, points_world_mm: np.ndarray, time_s: float) -> BodyFrameResult:
        """One frame set's unlabeled points (m, 3) [mm] (NaN rows ignored) -> every body."""
        t0 = time.perf_counter()
        P = np.asarray(points_world_mm, dtype=np.float64).reshape(-1, 3)
        cfg = self.config
        if self.last_time_s is not None:
            dt = max(float(time_s) - self.last_time_s, 1e-6)
            for tr in self.tracks:
                if tr.filter is not None:
                    tr.filter.predict(dt)
        claimed = ~np.isfinite(P).all(axis=1)
        claims = self._claim(P, claimed)
        fits: dict[int, BodyMatch] = {}
        misfit: set[int] = set()
        for b, pts in claims.items():
            s, tr = self.sets[b], self.tracks[b]
            if np.count_nonzero(pts >= 0) < MIN_MARKERS:
                continue
            fit = refine(P, s, b, pts, claimed)
            if fit is None:
                misfit.add(b)
                tr.deviating[pts >= 0] += 1
                continue
            beyond = (pts >= 0) & (fit.point_of_marker < 0)
            tr.deviating = np.where(beyond, tr.deviating + 1,
                                    np.where(fit.point_of_marker >= 0, 0, tr.deviating))
            if tr.deviating.max() >= cfg.misfit_frames:
                misfit.add(b)
            fits[b] = fit
            claimed[fit.point_of_marker[fit.point_of_marker >= 0]] = True
            claimed[pts[beyond]] = True  # the bent marker's point is not a stray
        missing = [b for b in range(len(self.sets)) if b not in fits and b not in misfit]
        if missing and not claimed.all():
            for match in identify(np.where(claimed[:, None], np.nan, P), self.index, missing,
                                  self._priors(missing, float(time_s))):
                fits[match.set_index] = match
                claimed[match.point_of_marker[match.point_of_marker >= 0]] = True
        bodies = [self._finish(b, P, fits.get(b), b in misfit, float(time_s))
                  for b in range(len(self.sets))]
        self.last_time_s = float(time_s)
        result = BodyFrameResult(self.frame_index, float(time_s), bodies, P,
                                 time.perf_counter() - t0)
        self.frame_index += 1
        return result

    def _claim(self, P: np.ndarray, claimed: np.ndarray) -> dict[int, np.ndarray]:
        """Tracked body -> (n,) point claimed by each of its markers (-1: none in the gate)."""
        cfg = self.config
        rows, owners, gates = [], [], []
        for b, (s, tr) in enumerate(zip(self.sets, self.tracks, strict=True)):
            f = tr.filter
            if f is None:
                continue
            rows.append(s.body_mm @ f.R.T + f.x[:3])
            lever = np.linalg.norm(s.body_mm, axis=1)
            sd = np.hypot(f.position_sd_mm, f.rotation_sd_rad * lever)
            gates.append(np.minimum(s.tolerance_mm + cfg.gate_sigma * sd, cfg.max_gate_mm))
            owners.append(np.full(len(s), b))
        if not rows or not len(P):
            return {}
        Q, owner, gate = np.concatenate(rows), np.concatenate(owners), np.concatenate(gates)
        d = np.linalg.norm(Q[:, None] - P[None], axis=-1)
        d[:, claimed] = np.inf
        ok = d <= gate[:, None]
        out = {int(b): np.full(len(self.sets[b]), -1, np.int64) for b in np.unique(owner)}
        if not ok.any():
            return out
        r_sel, c_sel = np.flatnonzero(ok.any(axis=1)), np.flatnonzero(ok.any(axis=0))
        cost = np.where(ok[np.ix_(r_sel, c_sel)], d[np.ix_(r_sel, c_sel)], 1e6)
        r, c = linear_sum_assignment(cost)
        first = {int(b): int(np.flatnonzero(owner == b)[0]) for b in out}
        for i, j in zip(r_sel[r], c_sel[c], strict=True):
            if ok[i, j]:
                out[int(owner[i])][i - first[int(owner[i])]] = j
        return out

    def _priors(self, bodies: list[int], time_s: float) -> dict:
        cfg = self.config
        priors = {}
        for b in bodies:
            f = self.tracks[b].filter
            if f is None:
                continue
            since = max(time_s - self.tracks[b].last_time_s, 0.0)
            speed = float(np.linalg.norm(f.x[3:]))
            priors[b] = (f.R @ self.sets[b].pivot_mm + f.x[:3],
                         cfg.prior_radius_mm + speed * since)
        return priors

    def _finish(self, b: int, P: np.ndarray, fit: BodyMatch | None, misfit: bool,
                time_s: float) -> BodyPose:
        s, tr, cfg = self.sets[b], self.tracks[b], self.config
        nan3, nan33 = np.full(3, np.nan), np.full((3, 3), np.nan)
        if fit is None:
            if tr.filter is not None:
                tr.gap += 1
                if tr.gap > cfg.max_gap_frames:
                    tr.filter = None
            status = "misfit" if misfit else ("predicted" if tr.filter is not None else "lost")
            return BodyPose(s.name, status, nan3, nan33, np.nan, np.nan, 0,
                            np.full(len(s), -1, np.int64), nan33, nan33)
        used = np.flatnonzero(fit.point_of_marker >= 0)
        R, t = fit.R_world_from_body, fit.t_mm
        resid = s.body_mm[used] @ R.T + t - P[fit.point_of_marker[used]]
        cov_t, cov_r = pose_covariance(s.body_mm[used], R, resid, cfg.filter.residual_floor_mm)
        # a misfit body is still followed on its good markers (so that the flag clears when
        # the marker is back within tolerance), but its pose is not given
        if tr.filter is None:
            tr.filter = PoseFilter(cfg.filter, t, R, cov_t, cov_r)
        else:
            tr.filter.update(t, R, cov_t, cov_r)
        tr.gap = 0
        tr.last_time_s = time_s
        if misfit:
            return BodyPose(s.name, "misfit", nan3, nan33, fit.rms_mm, np.nan, len(used),
                            fit.point_of_marker, nan33, nan33)
        # the filtered pose: the fit where it is well determined, the prediction along the
        # directions a poor view leaves loose (3 markers nearly on a line)
        f = tr.filter
        if np.degrees(f.rotation_sd_rad) > cfg.max_rotation_sd_deg:
            return BodyPose(s.name, "uncertain", nan3, nan33, fit.rms_mm, np.nan, len(used),
                            fit.point_of_marker, f.P_x[:3, :3].copy(), f.P_r[:3, :3].copy())
        return BodyPose(s.name, "tracked", f.R @ s.pivot_mm + f.x[:3], f.R.copy(), fit.rms_mm,
                        float(np.mean(np.linalg.norm(resid, axis=1))), len(used),
                        fit.point_of_marker, f.P_x[:3, :3].copy(), f.P_r[:3, :3].copy())
