"""Continuous calibration: a moved camera re-estimated from the markers the others track.

`CameraHealth` (irtrack.track.camera_health) reports a camera whose detections stopped landing on
the markers' projections; the tracker then ignores it, and the other cameras keep measuring
the markers. `Recalibration(rig, window_s)` watches each frame set (`update(result)`): for a
moved camera it pairs each measured marker (k, 3) [mm] with that camera's detection nearest
to the marker's projection under the camera's current estimate (within match_px and
unambiguous: the next detection at least twice as far), and after window_s seconds of sets
solves the camera's pose (OpenCV solvePnP, Levenberg-Marquardt from the old pose, pairs
re-made with the new pose twice, residuals over 5x their median dropped). The pose's
uncertainty is sigma^2 (J^T J)^-1 (J: the reprojection Jacobian; sigma: the residuals'
RMS); the new pose is taken only when its residual RMS is under `accept_px` and under a
quarter of the old pose's over the same pairs, and it moved by more than 5 of its sigmas:
a camera that did not move is never changed by noise (and CameraHealth never reports one).
Each change is a `CalibrationChange` (camera, time, rotation [deg], centre shift [mm],
residuals before/after [px], sigmas), `rig` the rig with the new pose.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from irtrack.records.camera import Camera, rodrigues_from_rotation, rotation_from_rodrigues
from irtrack.records.errors import ConfigError
from irtrack.records.rig import Rig
from irtrack.track.camera_health import CameraHealth


@dataclass(frozen=True)
class CalibrationChange:
    """A camera's pose re-estimated while tracking."""

    camera: str
    time_s: float
    rotation_deg: float
    shift_mm: float
    rms_before_px: float
    rms_after_px: float
    sigma_rotation_deg: float
    sigma_centre_mm: float
    pairs: int

    def as_dict(self) -> dict:
        return dict(self.__dict__)

    @property
    def message(self) -> str:
        return (f"camera {self.camera} re-estimated at t = {self.time_s:.3f} s from {self.pairs}"
                f" marker sightings: turned {self.rotation_deg:.3f} deg (+-"
                f"{self.sigma_rotation_deg:.4f}), centre moved {self.shift_mm:.2f} mm (+-"
                f"{self.sigma_centre_mm:.2f}); residual {self.rms_before_px:.2f} ->"
                f" {self.rms_after_px:.3f} px")


class Recalibration:
    """Watches a tracker's results; re-estimates the cameras CameraHealth reports moved.

    Args:
        rig: the calibration the tracker starts with.
        window_s: frame sets collected before a moved camera is solved [s].
        match_px: a detection farther than this from a marker's projection is not paired.
        accept_px: largest residual RMS of an accepted pose [px].
        health: the CameraHealth to follow (default: one of the rig).
    """

    def __init__(self, rig: Rig, window_s: float = 1.0, match_px: float = 60.0,
                 accept_px: float = 0.5, health: CameraHealth | None = None):
        if not (np.isfinite(window_s) and window_s > 0):
            raise ConfigError(f"Recalibration.window_s must be > 0, found {window_s!r}")
        self.rig = rig
        self.window_s, self.match_px, self.accept_px = float(window_s), float(match_px), \
            float(accept_px)
        self.health = health or CameraHealth(rig)
        self._pairs: dict[str, list] = {}  # camera -> [(time, points (k, 3), uv (k, 2))]
        self.changes: list[CalibrationChange] = []

    @property
    def moved(self) -> set:
        """Cameras reported moved and not re-estimated yet (the tracker should ignore them)."""
        return set(self.health.moved)

    def update(self, result, detections: list | None = None) -> list[CalibrationChange]:
        """Take one frame set's pipeline.FrameResult; the cameras re-estimated with it.
        detections: per camera, in place of result.detections (as CameraHealth.update)."""
        detections = detections or result.detections
        for event in self.health.update(result, detections):
            self._pairs[event.camera] = []
        points = result.points_world_mm[result.measured]
        t = float(result.time_s)
        done = []
        for name, pairs in self._pairs.items():
            cam = self.rig[name]
            det = detections[self.rig.names.index(name)].uv_px
            pairs.append((t, *_pair(cam, points, det, self.match_px)))
            if t - pairs[0][0] >= self.window_s:
                change = self._solve(name, pairs, t)
                if change is None:
                    pairs.clear()  # not better: try again with fresh sets
                else:
                    done.append(change)
        for change in done:
            del self._pairs[change.camera]
            self.health.rig = self.rig
            self.health.recalibrated(change.camera)
            self.changes.append(change)
        return done

    def _solve(self, name: str, pairs: list, t: float) -> CalibrationChange | None:
        cam = self.rig[name]
        X = np.concatenate([p[1] for p in pairs])
        if len(X) < 30:
            return None
        rvec, tvec = cam.rvec.copy(), cam.tvec_mm.copy()
        rms_before = _rms(cam, X, np.concatenate([p[2] for p in pairs]))
        for _ in range(3):
            trial = replace(cam, rvec=rvec, tvec_mm=tvec)
            both = [_pair(trial, p[1], p[2], self.match_px) for p in pairs]
            Xs = np.concatenate([b[0] for b in both])
            uv = np.concatenate([b[1] for b in both])
            if len(Xs) < 30:
                return None
            err = np.linalg.norm(trial.project(Xs) - uv, axis=1)
            keep = err <= max(5 * np.median(err), 0.05)
            ok, rvec, tvec = cv2.solvePnP(Xs[keep], uv[keep], cam.matrix, cam.dist,
                                          rvec.reshape(3, 1), tvec.reshape(3, 1),
                                          useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
            if not ok:
                return None
            rvec, tvec = rvec.reshape(3), tvec.reshape(3)
        new = replace(cam, rvec=rvec, tvec_mm=tvec)
        Xs, uv = Xs[keep], uv[keep]
        rms_after = _rms(new, Xs, uv)
        rms_old = _rms(cam, Xs, uv)
        sig_rot, sig_c = _pose_sigma(new, Xs, rms_after)
        R0, R1 = rotation_from_rodrigues(cam.rvec), rotation_from_rodrigues(rvec)
        turn = float(np.degrees(np.linalg.norm(rodrigues_from_rotation(R1 @ R0.T))))
        shift = float(np.linalg.norm(new.center_world_mm - cam.center_world_mm))
        better = rms_after <= self.accept_px and rms_after < 0.25 * rms_old
        real = turn > 5 * sig_rot or shift > 5 * sig_c
        if not (better and real):
            return None
        cams = [new if c.name == name else c for c in self.rig]
        self.rig = self.rig.replace_cameras(cams)
        return CalibrationChange(name, t, turn, shift, float(rms_before), float(rms_after),
                                 sig_rot, sig_c, int(len(Xs)))


def _pair(cam: Camera, points: np.ndarray, det_px: np.ndarray, match_px: float):
    """(points (k, 3), uv (k, 2)): each marker with the camera's detection nearest its
    projection, within match_px and with the next one at least twice as far."""
    if not len(points) or len(det_px) < 1:
        return np.zeros((0, 3)), np.zeros((0, 2))
    uv = cam.project(points)
    d = np.linalg.norm(uv[:, None, :] - det_px[None, :, :], axis=2)
    order = np.argsort(d, axis=1)
    rows = np.arange(len(points))
    first = d[rows, order[:, 0]]
    second = d[rows, order[:, 1]] if det_px.shape[0] > 1 else np.full(len(points), np.inf)
    ok = np.isfinite(first) & (first <= match_px) & (second >= 2 * first)
    return points[ok], det_px[order[ok, 0]]


def _rms(cam: Camera, X: np.ndarray, uv: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((cam.project(X) - uv) ** 2, axis=1)))) if len(X) \
        else float("nan")


def _pose_sigma(cam: Camera, X: np.ndarray, rms_px: float) -> tuple[float, float]:
    """1-sigma of the pose fitted to X (k, 3) with residual RMS rms_px [px]: (rotation [deg],
    centre [mm]), from sigma^2 (J^T J)^-1 of the reprojection Jacobian."""
    _, jac = cv2.projectPoints(X, cam.rvec, cam.tvec_mm, cam.matrix, cam.dist)
    J = jac[:, :6]  # d(u, v) / d(rvec, tvec)
    sigma = rms_px / np.sqrt(2.0)  # per coordinate
    cov = sigma ** 2 * np.linalg.pinv(J.T @ J)
    sig_rot = float(np.degrees(np.sqrt(np.trace(cov[:3, :3]))))
    # centre C = -R^T t: its covariance through t (and R, to first order small at the mm level)
    R = rotation_from_rodrigues(cam.rvec)
    sig_c = float(np.sqrt(np.trace(R.T @ cov[3:, 3:] @ R)))
    return sig_rot, sig_c
