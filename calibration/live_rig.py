"""Wand sightings from a live rig (irtrack-calibrate --rig), with coverage feedback.

Each frame set is detected as `--frames` detects a folder (irtrack.detect.full_frame; edge
and merged blobs dropped); the per-camera coverage of the image (irtrack.cameras.coverage)
is printed every `report_s` seconds on stderr, and acquisition stops once every camera is
covered enough or after `max_sets` sets. The blobs are kept so that they are saved beside
the calibration (a detections CSV that `--detections` reads).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from calibration.sightings import Sightings, single_led_sightings, wand_sightings
from irtrack.records.detections import FLAG_EDGE, FLAG_MERGED


def sightings_from_blobs(blobs: dict[int, dict[str, np.ndarray]], cameras: list[str], offsets,
                         suspect: int) -> Sightings:
    """{frame: {camera: (n, 2) blobs}} -> Sightings of the wand (offsets) or a single LED."""
    frames = sorted(blobs)
    rows = [blobs[f] for f in frames]
    if offsets is None:
        s = single_led_sightings(rows, cameras, frames)
    else:
        s = wand_sightings(rows, cameras, offsets, frames)
    return Sightings(s.camera_names, s.uv_px, s.frame_ids, s.wand_offsets_mm,
                     {**s.rejected, "blobs_edge_or_merged": suspect})


def sightings_from_rig(rig_path, offsets, max_sets: int, report_s: float = 2.0,
                       quiet: bool = False):
    """Grab and detect a rig until its coverage suffices or max_sets: returns (Sightings,
    image size (w, h), the detections [(frame, Detections)], the coverage report)."""
    from irtrack.cameras.coverage import Coverage
    from irtrack.cameras.live import LiveRig
    from irtrack.cameras.rig_file import RigFile
    from irtrack.detect.full_frame import detect_image
    from irtrack.records.errors import FrameError

    blobs: dict[int, dict[str, np.ndarray]] = {}
    kept = []
    suspect = 0
    with LiveRig(RigFile.load(rig_path)) as live:
        sizes = {c: live.size_px(c) for c in live.names}
        coverage = Coverage(sizes)
        shown = time.perf_counter()
        for fs in live.frame_sets(max_sets):
            for cam, g in fs.grabs.items():
                try:
                    det = detect_image(g.image, cam)
                except FrameError:
                    continue
                kept.append((fs.key, det))
                bad = (det.flags & (FLAG_EDGE | FLAG_MERGED)) != 0
                suspect += int(bad.sum())
                blobs.setdefault(fs.key, {})[cam] = det.uv_px[~bad]
                coverage.add(cam, det.uv_px[~bad])
            if not quiet and time.perf_counter() - shown > report_s:
                print(coverage.text(), file=sys.stderr, flush=True)
                shown = time.perf_counter()
            if coverage.enough():
                break
        names = live.names
    if not quiet:
        print(coverage.text(), file=sys.stderr, flush=True)
    size = next(iter(sizes.values()))
    return sightings_from_blobs(blobs, names, offsets, suspect), size, kept, coverage.report()
