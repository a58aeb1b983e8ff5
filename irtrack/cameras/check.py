"""`irtrack-cameras check`: every camera of a rig grabbed for a while, and what it showed.

Per camera: frame rate [Hz], exposure [us] (the rig file's; None = the device's own),
share of saturated pixels (at the pixel format's maximum), blobs seen per frame (the
full-frame detector), drops (views missing from frame sets), and a PNG thumbnail
(`<thumbnails>/<camera>.png`, 320 px wide; in Rerun too with --rrd).
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from irtrack.cameras.live import LiveRig
from irtrack.cameras.rig_file import RigFile
from irtrack.records.errors import FrameError
from irtrack.records.file_safety import atomic_write, check_folder

BITS = {"Mono8": 8, "Mono10": 10, "Mono12": 12, "Mono16": 16}
THUMB_WIDTH_PX = 320


def check_rig(rig: RigFile, seconds: float, thumbnails: Path, rrd: Path | None = None) -> dict:
    """Grab `seconds` of frame sets from every camera; returns the per-camera report."""
    from irtrack.detect.full_frame import detect_image

    check_folder(thumbnails, "--thumbnails")
    blobs = {n: [] for n in rig.names}
    saturated = {n: [] for n in rig.names}
    last: dict[str, np.ndarray] = {}
    with LiveRig(rig) as live:
        t_end = time.perf_counter() + seconds
        for fs in live.frame_sets():
            for cam, g in fs.grabs.items():
                fmt = live.cameras[cam].settings.pixel_format
                top = (1 << BITS.get(fmt, 8 * g.image.dtype.itemsize)) - 1
                saturated[cam].append(float(np.mean(g.image >= top)))
                try:
                    blobs[cam].append(len(detect_image(g.image, cam)))
                except FrameError:
                    blobs[cam].append(0)
                last[cam] = g.image
            if time.perf_counter() > t_end:
                break
        report = live.report()
        settings = {n: c.settings for n, c in live.cameras.items()}
    out = {}
    for cam in rig.names:
        r = report.get(cam, {"frames": 0, "drops": 0, "rate_hz": float("nan")})
        thumb = None
        if cam in last:
            thumb = thumbnails / f"{cam}.png"
            _write_thumbnail(thumb, last[cam])
        out[cam] = {"rate_hz": r["rate_hz"], "frames": r["frames"], "drops": r["drops"],
                    "exposure_us": settings[cam].exposure_us,
                    "saturated_share": float(np.mean(saturated[cam])) if saturated[cam] else 0.0,
                    "blobs_mean": float(np.mean(blobs[cam])) if blobs[cam] else 0.0,
                    "thumbnail": str(thumb) if thumb else None}
    if rrd is not None:
        _write_rrd(rrd, last)
    return {"seconds": seconds, "cameras": out}


def thumbnail(image: np.ndarray) -> np.ndarray:
    """An 8-bit copy THUMB_WIDTH_PX wide (area-averaged; 16-bit scaled to its maximum)."""
    img = image
    if img.dtype != np.uint8:
        img = (img.astype(np.float64) * (255.0 / max(float(img.max()), 1.0))).astype(np.uint8)
    h = max(1, round(img.shape[0] * THUMB_WIDTH_PX / img.shape[1]))
    return cv2.resize(img, (THUMB_WIDTH_PX, h), interpolation=cv2.INTER_AREA)


def _write_thumbnail(path: Path, image: np.ndarray) -> None:
    ok, png = cv2.imencode(".png", thumbnail(image))
    atomic_write(path, lambda tmp: tmp.write_bytes(png.tobytes()), "thumbnail")


def _write_rrd(path: Path, images: dict[str, np.ndarray]) -> None:
    from irtrack.io.recording import Recorder

    recorder = Recorder(path)
    try:
        for cam, image in images.items():
            recorder.log_image(cam, image)
        recorder.close()
    except BaseException:
        recorder.abort()
        raise
