"""Calibration from a surveyed object (an L-frame, a two-plane target, a DLT frame).

Input: the target file, rows `point, x_mm, y_mm, z_mm` (header required; point = an
integer id), and sightings whose `point` column holds those ids, any number of
frames of the static target per camera. Cameras need not share any sighting.

1. Resection per camera from each point's mean sighting: with intrinsics (from
   --initial or a focal guess, principal point at the image centre) OpenCV's PnP;
   with the focal length unknown (--focal-px auto), a non-coplanar target gives
   it by the normalised DLT (the 3 x 4 projection matrix by SVD, split into K, R,
   t by cv2.decomposeProjectionMatrix), a planar one by cv2.initCameraMatrix2D
   (Zhang's homography constraints); then PnP with that focal length.
2. The refinement of calibration.solve with the target points fixed (the target is
   the world frame and fixes the gauge), or with --refine-target pulled to their
   surveyed positions with sigma --target-sigma-mm (a target of uncertain geometry).
   Observations are indexed by target point (calibration.bundle: frame = point,
   one point per "frame", repeated sightings of a static target accumulate).
Same report, JSON and anipose TOML as the wand path.
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calibration.bundle import BundleOptions, Observations, reprojection_errors
from calibration.model import RigState, free_mask
from calibration.result import CalibrationOptions, CalibrationResult
from calibration.sightings import Sightings
from calibration.solve import Refiner, final_threshold, model_masks
from irtrack.records.camera import Camera, rodrigues_from_rotation
from irtrack.records.errors import CalibrationError

MIN_POINTS = 6  # per camera, for a resection
MAX_TARGET_MM = 1e6  # a surveyed object spans less than a kilometre
COLLINEAR = 1e-6  # second singular value of the centred points / first: the points on a line


@dataclass(frozen=True, eq=False)
class Target:
    """A surveyed object: ids (n,) int and points_mm (n, 3) world [mm]."""

    ids: np.ndarray
    points_mm: np.ndarray

    @property
    def planar(self) -> bool:
        """All points on one plane (to 1e-6 of the target's size)."""
        p = self.points_mm - self.points_mm.mean(0)
        s = np.linalg.svd(p, compute_uv=False)
        return bool(s[-1] <= 1e-6 * s[0])


def read_target_csv(path: str | Path) -> Target:
    """Rows `point, x_mm, y_mm, z_mm` -> Target; CalibrationError naming the fault."""
    path = Path(path)
    try:
        handle = open(path, newline="")
    except OSError as exc:
        raise CalibrationError(f"cannot read target CSV {path}: {exc.strerror}") from exc
    with handle:
        reader = csv.reader(handle)
        header = [h.strip().lower() for h in next(reader, [])]
        need = ("point", "x_mm", "y_mm", "z_mm")
        missing = [k for k in need if k not in header]
        if missing:
            raise CalibrationError(f"target CSV {path}: missing column(s) {', '.join(missing)};"
                                   " expected a header 'point,x_mm,y_mm,z_mm'")
        col = [header.index(k) for k in need]
        ids, points = [], []
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                pid = float(row[col[0]])
                xyz = [float(row[k]) for k in col[1:]]
            except (ValueError, IndexError):
                raise CalibrationError(f"target CSV {path} line {line_no}: expected an integer"
                                       " point id and three numbers in mm") from None
            if pid != int(pid) or not np.all(np.isfinite(xyz)):
                raise CalibrationError(f"target CSV {path} line {line_no}: point id must be"
                                       " an integer and x, y, z finite")
            ids.append(int(pid))
            points.append(xyz)
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise CalibrationError(f"target CSV {path}: point id(s) {dup[:5]} appear twice; each"
                               " surveyed point needs one row")
    if len(ids) < MIN_POINTS:
        raise CalibrationError(f"target CSV {path} has {len(ids)} points; a resection needs"
                               f" >= {MIN_POINTS}")
    points = np.array(points, dtype=np.float64)
    check_target_geometry(points, f"target CSV {path}")
    return Target(np.array(ids), points)


def check_target_geometry(points_mm: np.ndarray, where: str) -> None:
    """CalibrationError naming the cause and the fix for a target no resection can use:
    coordinates of an absurd scale (|x| > MAX_TARGET_MM: the wrong units) or points on one
    line (the rotation about it is free). points_mm (n, 3) [mm]."""
    largest = float(np.abs(points_mm).max())
    if largest > MAX_TARGET_MM:
        raise CalibrationError(f"{where}: coordinates up to {largest:.3g} mm, but a surveyed"
                               f" target spans less than {MAX_TARGET_MM:g} mm (1 km); give x_mm,"
                               " y_mm, z_mm in millimetres")
    s = np.linalg.svd(points_mm - points_mm.mean(0), compute_uv=False)
    if not s[0] > 0:
        raise CalibrationError(f"{where}: every point is at one place; survey the target's"
                               " points where they are")
    if s[1] <= COLLINEAR * s[0]:
        raise CalibrationError(f"{where}: the points lie on one line, about which a resection"
                               " cannot fix a camera's rotation; survey points that span a"
                               " plane (an L-frame's two arms) or a volume")


def _dlt_focal(points_mm: np.ndarray, uv_px: np.ndarray) -> float:
    """Focal length [px] of the normalised DLT of a non-coplanar target."""
    def normaliser(x):
        c = x.mean(0)
        s = np.sqrt(x.shape[1]) / np.mean(np.linalg.norm(x - c, axis=1))
        T = np.eye(x.shape[1] + 1)
        T[:-1, :-1] *= s
        T[:-1, -1] = -s * c
        return T

    T3, T2 = normaliser(points_mm), normaliser(uv_px)
    X = (T3 @ np.c_[points_mm, np.ones(len(points_mm))].T).T
    u = (T2 @ np.c_[uv_px, np.ones(len(uv_px))].T).T
    rows = []
    for Xi, ui in zip(X, u, strict=True):
        rows.append(np.r_[Xi, np.zeros(4), -ui[0] * Xi])
        rows.append(np.r_[np.zeros(4), Xi, -ui[1] * Xi])
    Pn = np.linalg.svd(np.asarray(rows))[2][-1].reshape(3, 4)
    P = np.linalg.inv(T2) @ Pn @ T3
    K = cv2.decomposeProjectionMatrix(P)[0]
    K = K / K[2, 2]
    return float(0.5 * (abs(K[0, 0]) + abs(K[1, 1])))


def _planar_focal(points_mm: np.ndarray, uv_px: np.ndarray, size_px) -> float:
    """Focal length [px] of a planar target (cv2.initCameraMatrix2D, Zhang)."""
    p = points_mm - points_mm.mean(0)
    axes = np.linalg.svd(p)[2]
    plane = np.c_[p @ axes[:2].T, np.zeros(len(p))].astype(np.float32)
    K = cv2.initCameraMatrix2D([plane], [uv_px.astype(np.float32)], tuple(size_px))
    return float(0.5 * (K[0, 0] + K[1, 1]))


def resect(target: Target, uv_px: np.ndarray, camera: Camera | None, name: str,
           size_px: tuple[int, int] | None, focal_px: float | None) -> Camera:
    """One camera from the mean sighting of each target point.

    Args:
        target: the surveyed points.
        uv_px: (n, 2) mean sighting of each target point, NaN where unseen.
        camera: intrinsics to use (--initial), or None.
        name, size_px: the camera's name and image size (without `camera`).
        focal_px: a focal guess [px], or None to find it (DLT / Zhang).
    """
    seen = np.isfinite(uv_px).all(1)
    if seen.sum() < MIN_POINTS:
        raise CalibrationError(f"camera '{name}' sees {int(seen.sum())} target points; a"
                               f" resection needs >= {MIN_POINTS}: frame more of the target")
    X, uv = target.points_mm[seen], uv_px[seen]
    sub = Target(target.ids[seen], X)
    if camera is not None:
        K, dist, size = camera.matrix, camera.dist, camera.size_px
    else:
        w, h = size_px
        if focal_px is None:
            focal_px = (_planar_focal(X, uv, size_px) if sub.planar
                        else _dlt_focal(X, uv))
            if not (np.isfinite(focal_px) and focal_px > 0):
                raise CalibrationError(f"camera '{name}': no focal length from the target's"
                                       " sightings; give a guess with --focal-px F")
        K = np.array([[focal_px, 0.0, (w - 1) / 2], [0.0, focal_px, (h - 1) / 2],
                      [0.0, 0.0, 1.0]])
        dist, size = np.zeros(5), (w, h)
    flags = cv2.SOLVEPNP_IPPE if sub.planar else cv2.SOLVEPNP_ITERATIVE
    ok, rvec, tvec = cv2.solvePnP(X, uv, K, dist, flags=flags)
    if not ok:
        raise CalibrationError(f"camera '{name}': the resection from {len(X)} target points"
                               " failed; check that the point ids match the target file")
    rvec, tvec = cv2.solvePnPRefineLM(X, uv, K, dist, rvec, tvec)
    R = cv2.Rodrigues(rvec)[0]
    return Camera(name, tuple(size), K, dist, rodrigues_from_rotation(R), tvec.reshape(3))


def target_observations(sightings: Sightings) -> Observations:
    """Observations indexed by target point: frame = point index, point = 0."""
    c, _, p = np.nonzero(sightings.seen)
    uv = sightings.uv_px[sightings.seen]
    return Observations(c, p, np.zeros_like(p), uv, sightings.n_cams, sightings.n_points, 1)



def calibrate_target(
    sightings: Sightings,
    target: Target,
    initial_cameras: Sequence[Camera] | None = None,
    size_px: tuple[int, int] | None = None,
    focal_px: float | None = None,
    options: CalibrationOptions | None = None,
    refine_target: bool = False,
    target_sigma_mm: float = 0.1,
) -> CalibrationResult:
    """Calibrate each camera of `sightings` against the surveyed `target`.

    Args:
        sightings: (n_cams, n_frames, n_target_points, 2), points in `target` order.
        target: the surveyed points (the world frame).
        initial_cameras: per camera intrinsics to start from (poses ignored), or None
            with size_px and focal_px (None: found from the target).
        options: model and solver settings (the wand ones are unused).
        refine_target: also refine the target points, each pulled to its surveyed
            position with sigma target_sigma_mm [mm].
    """
    options = CalibrationOptions() if options is None else options
    if sightings.n_points != len(target.ids):
        raise CalibrationError(f"sightings have {sightings.n_points} points, the target"
                               f" {len(target.ids)}")
    cv2.setRNGSeed(0)
    with warnings.catch_warnings():  # points a camera never saw: NaN, as meant
        warnings.simplefilter("ignore", RuntimeWarning)
        mean_uv = np.nanmean(sightings.uv_px, axis=1)  # (C, n, 2) static target
    cams = []
    for c, name in enumerate(sightings.camera_names):
        initial = None if initial_cameras is None else initial_cameras[c]
        cams.append(resect(target, mean_uv[c], initial, name, size_px, focal_px))
    points = target.points_mm[:, None, :]
    state = RigState.from_cameras(cams, points)
    obs = target_observations(sightings)
    bundle_options = BundleOptions(
        gauge_camera=None, points="prior" if refine_target else "fixed",
        point_prior=points if refine_target else None, point_prior_sigma=target_sigma_mm,
        max_iterations=options.max_iterations, tolerance=options.tolerance)

    class _Quiet:
        def __call__(self, *_):
            pass

        def stage(self, _):
            pass

    refiner = Refiner(obs, None, bundle_options, options, _Quiet(), repeats=True)
    errors = reprojection_errors(state, obs)
    finite = np.isfinite(errors)
    if not finite.any():
        raise CalibrationError("no target sighting projects into its camera after the"
                               " resection; check the point ids and the target file")
    free = free_mask(sightings.n_cams, None, ("f",) if options.fit_focal else ())
    threshold0 = max(10.0 * float(np.median(errors[finite])), 5.0)
    state = refiner.bundle(state, finite & (errors < threshold0), free, threshold0,
                           tolerance=1e-6, max_iterations=40)
    errors = reprojection_errors(state, obs)
    finite = np.isfinite(errors)
    threshold = max(8.0 * float(np.median(errors[finite])),
                    4.0 * final_threshold(errors[finite], options))
    base, allowed = model_masks(sightings.n_cams, None, options)
    refined = refiner.run(state, base, allowed, threshold, "target")
    moved = refined.state.points[:, 0] - target.points_mm
    info = {"points": int(len(target.ids)), "refined": bool(refine_target),
            "sigma_mm": float(target_sigma_mm) if refine_target else None,
            "refined_rms_mm": float(np.sqrt(np.mean(np.sum(moved ** 2, axis=1)))),
            "planar": target.planar}
    if refine_target:
        info["refined_points_mm"] = [[int(i), *map(float, p)] for i, p in
                                     zip(target.ids, refined.state.points[:, 0], strict=True)]
    return CalibrationResult(
        refined.state, obs, refined.errors_px, refined.inlier, refined.threshold_px, None,
        "target resection", refiner.rounds, refined.free, refined.decisions,
        refined.uncertainty, refined.residuals, refined.noise_source,
        refined.selection_rounds, info)

