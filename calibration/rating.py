"""The plain rating of a calibration and what to do about it.

The rating is the worst of five grades, so that "excellent" cannot be printed
while any of them is worse:
- the mean reprojection error [px] and the mean 3-D wand error [mm] (absolute);
- the residual against the noise floor, per camera: RMS / (noise floor x
  sqrt(1 - mean leverage)), 1 when the model leaves nothing but centroid noise
  (calibration.residuals); EXCESS_LIMITS bound excellent / great / good / fair;
- structure: a camera whose residuals vary with image position or radius
  (p < STRUCTURE_P and an amplitude above STRUCTURE_OF_NOISE x its noise) is at
  best "good";
- coverage: the lens model of a camera is extrapolated where no sighting measured
  it, which its residuals cannot show; a camera whose sightings leave a quadrant of
  its image thin (< MIN_QUADRANT of them) or stop short of the corners (< MIN_REACH
  of the half diagonal) is at best "great" (and the advice says where to add
  sightings); one with an empty quadrant (< EMPTY_QUADRANT), sightings only near the
  centre (< POOR_REACH) or fewer than MIN_SIGHTINGS at best "good";
- a wand whose middle LED is measured away from where --wand puts it is at best
  "fair".
Advice names the camera and the fix: a parameter to free (when the tests say the
data pins it and the model was forced), sightings to add where a camera has few
or none, the wand to check.
"""

from __future__ import annotations

import numpy as np

from calibration.model_selection import Decision
from calibration.residuals import QUADRANTS, CameraResiduals

RATINGS = ("excellent", "great", "good", "fair", "poor")
# upper bounds per rating: mean 3-D wand error [mm], mean reprojection error [px],
# RMS over the residual the noise floor alone would leave
WAND_LIMITS_MM = (0.1, 0.3, 0.6, 1.0)
REPROJECTION_LIMITS_PX = (0.15, 0.3, 0.6, 1.0)
EXCESS_LIMITS = (1.25, 1.6, 2.5, 4.0)
STRUCTURE_P = 1e-4
STRUCTURE_OF_NOISE = 0.3
MIN_QUADRANT = 0.05  # fraction of a camera's sightings in its emptiest quadrant
MIN_REACH = 0.6  # farthest sighting / half diagonal
EMPTY_QUADRANT = 0.01  # below this the quadrant is unmeasured
POOR_REACH = 0.4  # below this only the centre of the image is measured
MIN_SIGHTINGS = 200
NAMES = {("cx", "cy"): "the principal point (cx, cy)", ("k2",): "radial k2",
         ("p1", "p2"): "tangential p1, p2"}


def grade(value: float, limits) -> int:
    """Index into RATINGS of `value` against increasing `limits` (NaN: poor)."""
    if value is None or not np.isfinite(value):
        return len(RATINGS) - 1
    return int(np.searchsorted(np.asarray(limits), value, side="right"))


def structured(test, noise_px: float) -> bool:
    """A structure test that matters: significant and not tiny beside the noise."""
    return bool(np.isfinite(test.p_value) and test.p_value < STRUCTURE_P
                and test.amplitude_px > STRUCTURE_OF_NOISE * noise_px)


def camera_advice(name: str, analysis: CameraResiduals, decisions: dict[tuple, Decision],
                  model: tuple[str, ...]) -> tuple[list[str], bool]:
    """What to do about one camera, and whether its residuals show structure."""
    advice = []
    for g, d in decisions.items():
        if d.forced and not d.freed and d.passes:
            advice.append(f"camera {name}: free {NAMES[g]} (drop --model, or add"
                          f" {','.join(g)}): the data pins it (chi2 {d.chi2:.0f} on {d.dof}"
                          f" dof, std {d.std_px:.2g} px)")
    radial = structured(analysis.radial, analysis.noise_px)
    position = structured(analysis.position, analysis.noise_px)
    if radial:
        fix = ("free radial k2" if "k2" not in model else
               "the lens distorts beyond k1, k2, or the centroids near the image edge are"
               " biased; check the edge sightings")
        advice.append(f"camera {name}: residuals vary with the radius"
                      f" ({analysis.radial.amplitude_px:.3g} px): {fix}")
    if position:
        if "cx" not in model:
            fix = "free the principal point"
        elif "p1" not in model:
            fix = "free tangential p1, p2"
        else:
            fix = ("check that the camera did not move during the recording and that its"
                   " frames are synchronised with the others")
        advice.append(f"camera {name}: residuals vary across the image"
                      f" ({analysis.position.amplitude_px:.3g} px): {fix}")
    if analysis.excess > EXCESS_LIMITS[1] and not (radial or position):
        advice.append(f"camera {name}: residual RMS {analysis.rms_px:.3g} px is"
                      f" {analysis.excess:.1f} x what its noise floor"
                      f" ({analysis.noise_px:.3g} px) leaves; check the frame"
                      " synchronisation, the wand (--wand) and the outlier threshold")
    q = np.asarray(analysis.quadrants)
    if analysis.n and q.size and q.min() < MIN_QUADRANT:
        worst = QUADRANTS[int(np.argmin(q))]
        advice.append(f"camera {name}: more sightings near the image corners (the {worst}"
                      f" quadrant holds {100 * q.min():.0f} % of its sightings)")
    elif analysis.n and analysis.max_radius < MIN_REACH:
        advice.append(f"camera {name}: sightings reach only {100 * analysis.max_radius:.0f} %"
                      " of the way to the image corners; add sightings nearer the edges of"
                      " its view")
    if analysis.n < MIN_SIGHTINGS:
        advice.append(f"camera {name} has only {analysis.n} inlier sightings; record more"
                      " where it sees the wand (or the target)")
    return advice, radial or position


def coverage_grade(analysis: CameraResiduals) -> int:
    """The best RATINGS index one camera's coverage allows (module docstring): 0, 1 or 2."""
    thinnest = float(np.min(analysis.quadrants)) if len(analysis.quadrants) else 0.0
    if (analysis.n < MIN_SIGHTINGS or thinnest < EMPTY_QUADRANT
            or analysis.max_radius < POOR_REACH):
        return 2
    return int(thinnest < MIN_QUADRANT or analysis.max_radius < MIN_REACH)


def rate(mean_px: float, wand_error_mm: float | None, analyses: list[CameraResiduals],
         structure: list[bool], wand_ok: bool = True) -> tuple[str, str]:
    """(rating, basis) from the figures (module docstring)."""
    grades = [grade(mean_px, REPROJECTION_LIMITS_PX)]
    basis = [f"mean reprojection error {mean_px:.3g} px"]
    excess = [a.excess for a in analyses if a.n]
    worst = max(excess) if excess else float("nan")
    grades.append(grade(worst, EXCESS_LIMITS))
    noise = [a.noise_px for a in analyses if a.n]
    basis.append(f"residual RMS up to {worst:.2f} x the noise floor"
                 f" ({min(noise):.3g}-{max(noise):.3g} px)" if noise else "no residuals")
    if wand_error_mm is not None:
        grades.append(grade(wand_error_mm, WAND_LIMITS_MM))
        basis.append(f"mean 3-D wand error {wand_error_mm:.3g} mm")
    if any(structure):
        grades.append(2)
        basis.append(f"structured residuals in {sum(structure)} camera(s)")
    coverage = [coverage_grade(a) for a in analyses]
    if any(coverage):
        grades.append(max(coverage))
        basis.append(f"sightings missing from part of the image in"
                     f" {sum(g > 0 for g in coverage)} camera(s)")
    if not wand_ok:
        grades.append(3)
        basis.append("the wand disagrees with --wand")
    return RATINGS[max(grades)], ", ".join(basis)
