"""What a calibration is asked to do (CalibrationOptions) and what it returns
(CalibrationResult): shared by the wand, single-LED and surveyed-target paths."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibration.bundle import BundleInfo, Observations
from calibration.covariance import Uncertainty
from calibration.model import RigState, model_of
from calibration.model_selection import Decision
from calibration.residuals import CameraResiduals
from irtrack.records.camera import Camera


@dataclass(frozen=True)
class CalibrationOptions:
    """Model and solver settings.

    model: the intrinsics every camera frees (names of calibration.model.INTRINSICS),
        or None to choose them per camera from the data (calibration.model_selection),
        starting from the fit_* flags: f unless fit_focal is off, k1 unless fit_k1 is
        off, and the principal point / k2 always when fit_principal_point / fit_k2.
    select_model: with model None, test and free the other candidates (False: the
        fit_* flags are the model).
    noise_px: the detector's centroid noise, RMS of the 2-D error [px] (None: the
        noise floor is estimated from neighbouring residuals).
    wand_sigma_mm: expected sigma of the wand-length / middle-LED residuals [mm].
    outlier_px: final rejection threshold on the reprojection error [px]; None
        = max(min_outlier_px, outlier_sigmas x the robust noise sigma per axis).
    min_shared: fewest shared sightings linking two cameras.
    use_initial_poses: "auto" compares the initial rig's poses with the
        start-up reconstruction and keeps the better; "yes" / "no" force it.
    """

    model: tuple[str, ...] | None = None
    select_model: bool = True
    fit_focal: bool = True
    fit_principal_point: bool = False
    fit_k1: bool = True
    fit_k2: bool = False
    noise_px: float | None = None
    wand_sigma_mm: float = 0.02
    outlier_px: float | None = None
    min_outlier_px: float = 0.25
    outlier_sigmas: float = 4.5
    min_shared: int = 30
    use_initial_poses: str = "auto"
    max_iterations: int = 100
    tolerance: float = 1e-9
    progress: bool = False

    def base_model(self) -> tuple[str, ...]:
        """The intrinsics freed before any test."""
        if self.model is not None:
            return tuple(self.model)
        names = []
        if self.fit_focal:
            names.append("f")
        if self.fit_principal_point:
            names += ["cx", "cy"]
        if self.fit_k1:
            names.append("k1")
        if self.fit_k2:
            names.append("k2")
        return tuple(names)

    def forced(self) -> set[str]:
        """Intrinsics whose state (free or fixed) the user decided."""
        if self.model is not None or not self.select_model:
            return {"f", "cx", "cy", "k1", "k2", "p1", "p2"}
        return set(self.base_model())


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Calibrated cameras and what the solve saw.

    state: final cameras and points (scene units: mm with a wand or a target).
    observations: every sighting; errors_px (n,) its final reprojection error;
    inlier (n,) bool: kept by the outlier rejection.
    threshold_px: the final rejection threshold; rounds: BundleInfo per solve.
    free: (n_cams, 13) the parameters bundle adjustment moved (the models).
    decisions: per camera, the test of each candidate group (model_selection).
    uncertainty: covariance of the camera parameters; residuals: per camera
    analysis against the noise floor; noise_source: where the floor comes from.
    """

    state: RigState
    observations: Observations
    errors_px: np.ndarray
    inlier: np.ndarray
    threshold_px: float
    gauge_camera: int | None
    start: str
    rounds: list[BundleInfo] = field(default_factory=list)
    free: np.ndarray | None = None
    decisions: list[dict[tuple, Decision]] = field(default_factory=list)
    uncertainty: Uncertainty | None = None
    residuals: list[CameraResiduals] = field(default_factory=list)
    noise_source: str = ""
    selection_rounds: int = 0
    target: object | None = None

    @property
    def cameras(self) -> list[Camera]:
        return self.state.cameras

    @property
    def n_outliers(self) -> int:
        return int((~self.inlier).sum())

    def model(self, camera: int) -> tuple[str, ...]:
        """The intrinsics freed for one camera."""
        return model_of(self.free[camera]) if self.free is not None else ()
