"""Brightness advice per camera: saturated and merged blob counts, and what to change.

The paper tunes LED intensity to ~20 % so that blobs of two markers do not merge in
far views (Sun et al. 2022, Sec. II-B). Too bright: blobs saturate (flat tops) and
grow until neighbours touch; too dim: far, oblique LEDs drop below the threshold.
`brightness_report` counts both over any number of frames and says which way to go:
it takes Detections of any cameras and frames and gives, per camera, the counts of
blobs, saturated and merged ones, the median peak above background [DN] and one line
of advice.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from irtrack.records.detections import FLAG_MERGED, FLAG_SATURATED, Detections


@dataclass(frozen=True)
class CameraBrightness:
    """Blob statistics of one camera over the frames seen.

    Attributes:
        camera: camera name.
        n_frames: images counted.
        n_blobs: observations (a split merged blob counts once per LED).
        n_saturated: observations with FLAG_SATURATED.
        n_merged: observations with FLAG_MERGED.
        median_peak_dn: median blob peak above background [DN] (NaN without blobs).
        advice: one line for the user.
    """

    camera: str
    n_frames: int
    n_blobs: int
    n_saturated: int
    n_merged: int
    median_peak_dn: float
    advice: str


class BrightnessCounter:
    """Running per-camera counts for `brightness_report` without keeping the blobs.

    add(Detections) per image; report(...) -> {camera: CameraBrightness}.
    """

    def __init__(self):
        self._acc: dict[str, list] = {}

    def add(self, det: Detections) -> None:
        entry = self._acc.setdefault(det.camera, [0, 0, 0, 0, []])
        entry[0] += 1
        entry[1] += len(det)
        entry[2] += int(np.count_nonzero(det.flags & FLAG_SATURATED))
        entry[3] += int(np.count_nonzero(det.flags & FLAG_MERGED))
        entry[4].append(np.asarray(det.peak, dtype=np.float32))

    def report(self, max_saturated_fraction: float = 0.05, max_merged_fraction: float = 0.0,
               min_peak_dn: float = 40.0) -> dict[str, CameraBrightness]:
        out = {}
        for cam, (n_frames, n, n_sat, n_merged, peaks) in self._acc.items():
            p = np.concatenate(peaks) if peaks else np.zeros(0)
            median_peak = float(np.median(p)) if len(p) else float("nan")
            out[cam] = CameraBrightness(cam, n_frames, n, n_sat, n_merged, median_peak,
                                        _advice(n, n_sat, n_merged, median_peak,
                                                max_saturated_fraction, max_merged_fraction,
                                                min_peak_dn))
        return out


def brightness_report(detections: Iterable[Detections], max_saturated_fraction: float = 0.05,
                      max_merged_fraction: float = 0.0, min_peak_dn: float = 40.0
                      ) -> dict[str, CameraBrightness]:
    """Per-camera saturated / merged counts and advice from any number of Detections.

    Args:
        detections: Detections of any cameras and frames (grouped by .camera).
        max_saturated_fraction: more saturated blobs than this fraction -> "lower".
        max_merged_fraction: more merged blobs than this fraction -> "lower" (merges
            also come from geometry: then move or re-aim the camera).
        min_peak_dn: median peak below this [DN] -> "raise".
    Returns {camera: CameraBrightness}, cameras in first-seen order.
    """
    counter = BrightnessCounter()
    for det in detections:
        counter.add(det)
    return counter.report(max_saturated_fraction, max_merged_fraction, min_peak_dn)


def _advice(n, n_sat, n_merged, median_peak, max_sat, max_merged, min_peak) -> str:
    if n == 0:
        return "no blobs: check that the LEDs are on and in view, or raise LED intensity"
    notes = []
    if n_sat > max_sat * n:
        notes.append(f"{100.0 * n_sat / n:.1f} % of blobs saturated")
    if n_merged > max_merged * n:
        notes.append(f"{100.0 * n_merged / n:.1f} % of blobs merged")
    if notes:
        return ("lower LED intensity or exposure (" + ", ".join(notes) + "; the paper runs"
                " ~20 % so far views do not merge)")
    if median_peak < min_peak:
        return (f"raise LED intensity or exposure: median peak {median_peak:.0f} DN above"
                f" background is below {min_peak:.0f} DN")
    return f"ok: median peak {median_peak:.0f} DN, no saturated or merged blobs to speak of"


def format_report(report: dict[str, CameraBrightness]) -> str:
    """One line per camera: counts and advice."""
    lines = []
    for b in report.values():
        lines.append(f"{b.camera}: {b.n_blobs} blobs in {b.n_frames} frames, {b.n_saturated}"
                     f" saturated, {b.n_merged} merged -> {b.advice}")
    return "\n".join(lines)
