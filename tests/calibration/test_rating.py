"""The rating weighs coverage (calibration.rating.rate): a calibration whose sightings leave
part of an image unmeasured is not "excellent", whatever its residuals."""

import pytest

from calibration.rating import (
    EMPTY_QUADRANT,
    MIN_QUADRANT,
    MIN_REACH,
    MIN_SIGHTINGS,
    POOR_REACH,
    camera_advice,
    rate,
)
from calibration.residuals import CameraResiduals, StructureTest

FLAT = StructureTest(chi2=10.0, dof=10, p_value=0.4, amplitude_px=0.001)


def camera(quadrants=(0.25, 0.25, 0.25, 0.25), reach=0.9, n=2000) -> CameraResiduals:
    """A camera whose residuals are its noise floor alone (0.03 px), no structure."""
    return CameraResiduals(n=n, rms_px=0.03, expected_rms_px=0.03, noise_px=0.03,
                           fit_noise_px=0.03, mean_leverage=0.01, position=FLAT, radial=FLAT,
                           quadrants=quadrants, max_radius=reach)


def test_noise_floor_residuals_with_full_coverage_are_excellent_with_no_advice():
    cams = [camera() for _ in range(3)]
    assert rate(0.02, 0.01, cams, [False] * 3)[0] == "excellent"
    assert all(camera_advice(f"cam{i}", c, {}, ("f", "k1"))[0] == [] for i, c in
               enumerate(cams))


@pytest.mark.parametrize("poor, best", [
    (camera(quadrants=(0.5, 0.3, 0.17, MIN_QUADRANT - 0.02)), "great"),  # a thin quadrant
    (camera(reach=MIN_REACH - 0.05), "great"),  # short of the corners
    (camera(quadrants=(0.5, 0.3, 0.2, EMPTY_QUADRANT / 2)), "good"),  # an empty quadrant
    (camera(reach=POOR_REACH - 0.05), "good"),  # sightings near the centre only
    (camera(n=MIN_SIGHTINGS - 1), "good"),  # too few
])
def test_one_poorly_covered_camera_caps_the_rating_and_the_advice_says_where(poor, best):
    """The same noise-floor residuals; one camera's sightings leave a quadrant thin or stop
    short of the corners ("great" at best), leave a quadrant empty, reach only the centre or
    are too few ("good" at best): the basis says why, that camera's advice names the fix."""
    rating, basis = rate(0.02, 0.01, [camera(), poor, camera()], [False] * 3)
    assert rating == best
    assert "sightings missing from part of the image in 1 camera(s)" in basis
    advice, _ = camera_advice("cam1", poor, {}, ("f", "k1"))
    assert len(advice) == 1 and advice[0].startswith("camera cam1")
