"""The detections the camera monitor (track.camera_health, track.recalibration) takes.

The tracker detects in windows around the markers' projections; a camera knocked off its
calibration sees its markers elsewhere, so its windows find nothing and the monitor would
see no residual at all. `monitor_detections` gives, per camera, the tracker's detections,
and for a camera whose windows found nothing but whose frame has light, its whole frame
searched (object frames: their tiles; whole images: the full-frame detector).
"""

from __future__ import annotations

import numpy as np

from irtrack.detect.full_frame import detect_image
from irtrack.detect.object_frame import detect_object_frame
from irtrack.records.frames import ObjectFrame


def monitor_detections(detections, frames, detector, skip=()) -> list:
    """detections: the tracker's per camera (FrameResult.detections, rig order); frames: the
    set's frames in the same order (ObjectFrame, (h, w) image, Detections or None);
    detector: the tracker's DetectorConfig; skip: camera indices not to search."""
    out = list(detections)
    for c, (det, frame) in enumerate(zip(out, frames, strict=True)):
        if len(det) or c in skip or frame is None:
            continue
        if isinstance(frame, ObjectFrame):
            if len(frame.tiles):
                out[c] = detect_object_frame(frame, detector)
        elif isinstance(frame, np.ndarray):
            out[c] = detect_image(frame, det.camera, detector)
    return out
