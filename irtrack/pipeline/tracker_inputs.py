"""The tracker's inputs: one frame set (images, ObjectFrames or Detections) -> its 2-D
observations, detected around the predicted pixels.

Takes a frame set (a mapping camera name -> frame, or a sequence in rig order; a frame is
an (h, w) uint8/uint16 image, an irtrack.records.frames.ObjectFrame, Detections, or None for
nothing seen) and the (n_cams, n_markers, 2) predicted pixels (u, v) [px] (NaN = none;
None when no marker is expected); gives `SetObservations`: per camera the (n_c, 2)
centroids [px] and, built only when asked for, its Detections.

    images        irtrack.detect.windows.WindowTracker: windows around the predictions,
                  with its full-frame fallback and refresh (a camera without a frame,
                  None, sees nothing: the other cameras' windows go on)
    ObjectFrames  irtrack.detect.tiles.tile_windows.ObjectWindowTracker: windows read from
                  the tiles, the compiled full search to acquire, as fallback and as
                  refresh ("tile_windows"); or tiles pasted into a reused canvas and
                  tracked like whole frames ("windows"); or every frame searched whole
                  by detect_object_frame ("tiles")
    Detections    as given
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from irtrack.records.detections import Detections
from irtrack.records.errors import FrameError
from irtrack.records.frames import ObjectFrame


@dataclass(frozen=True, eq=False)
class SetObservations:
    """The 2-D observations of one frame set.

    Attributes:
        uv_px: per camera the (n_c, 2) blob centroids (u, v) [px].
        make_detections: builds the per-camera Detections of those blobs (same order).
        area_px, roundness: per camera the (n_c,) blob areas [px] and roundness (minor /
            major axis) of those blobs, without building the Detections.
    """

    uv_px: list
    make_detections: Callable[[], list]
    area_px: list
    roundness: list

    def select(self, keep: list) -> SetObservations:
        """The observations of each camera's blobs `keep[c]` (an index or mask)."""
        make = self.make_detections
        return SetObservations(
            [uv[k] for uv, k in zip(self.uv_px, keep, strict=True)],
            lambda: [d.select(k) for d, k in zip(make(), keep, strict=True)],
            [a[k] for a, k in zip(self.area_px, keep, strict=True)],
            [r[k] for r, k in zip(self.roundness, keep, strict=True)])


def _given(dets: list[Detections]) -> SetObservations:
    return SetObservations([d.uv_px for d in dets], lambda: dets, [d.area_px for d in dets],
                           [d.roundness for d in dets])


class FrameInputs:
    """Detection of a rig's frame sets, with the detectors' state between sets.

    Args:
        names: camera names in rig order.
        object_frames: "tile_windows", "windows" or "tiles" (TrackerConfig's).
        detector: DetectorConfig or None (the detectors' defaults).
        threads: threads of the tile-window kernel and of OpenCV (cv2.setNumThreads).
    """

    def __init__(self, names: Sequence[str], object_frames: str = "tile_windows",
                 detector=None, threads: int = 1):
        self.names = tuple(names)
        self.object_frames = object_frames
        self.detector = detector
        self.threads = int(threads)
        # OpenCV's pool (process-wide) too: its idle workers spin after each frame's
        # threshold, taking the CPU the next frame set needs
        cv2.setNumThreads(self.threads)
        self.windows = None  # WindowTracker of whole frames
        self.tile_windows = None  # ObjectWindowTracker of object frames
        self._canvases: dict = {}

    def items(self, frame_set) -> list:
        """The frame set's entries in rig order (None for a camera without one)."""
        names = self.names
        if isinstance(frame_set, Mapping):
            unknown = sorted(set(frame_set) - set(names))
            if unknown:
                raise FrameError(f"frame set has camera(s) {unknown} that are not in the"
                                 f" calibration ({', '.join(names)}); pass the matching"
                                 " calibration file")
            return [frame_set.get(n) for n in names]  # a missing camera sees nothing
        if isinstance(frame_set, Sequence):
            if len(frame_set) != len(names):
                raise FrameError(f"frame set has {len(frame_set)} entries, the rig has"
                                 f" {len(names)} cameras ({', '.join(names)})")
            return list(frame_set)
        raise FrameError("frame set must be a mapping camera name -> frame or a sequence in"
                         f" rig order, found {type(frame_set).__name__}")

    def observe(self, frame_set, predicted_px: np.ndarray | None) -> SetObservations:
        """The observations of one frame set around predicted_px (n_cams, n_markers, 2) [px]
        (None: acquisition)."""
        items = self.items(frame_set)
        if any(isinstance(item, np.ndarray) for item in items) and all(
                item is None or isinstance(item, np.ndarray) for item in items):
            return _given(self._detect_images(items, predicted_px))  # None: nothing seen
        if self.object_frames != "tiles" and all(isinstance(item, ObjectFrame)
                                                 for item in items):
            if self.object_frames == "windows":
                return _given(self._detect_images(self._paste(items), predicted_px))
            return self._detect_tiles(items, predicted_px)
        out = []
        for name, item in zip(self.names, items, strict=True):
            if item is None:
                out.append(Detections.empty(name))
            elif isinstance(item, Detections):
                out.append(item)
            elif isinstance(item, ObjectFrame):
                from irtrack.detect.object_frame import detect_object_frame

                out.append(detect_object_frame(item, self.detector))
            elif isinstance(item, np.ndarray):
                from irtrack.detect.full_frame import detect_image

                out.append(detect_image(item, name, self.detector))
            else:
                raise FrameError(f"camera '{name}': expected an image, ObjectFrame or"
                                 f" Detections, found {type(item).__name__}")
        return _given(out)

    def finish_set(self) -> None:
        """The detectors' work of the last set that only the next set uses (the levels of
        a tile-window refresh: ObjectWindowTracker.finish_set); the next `observe` does it
        first when not called."""
        if self.tile_windows is not None:
            self.tile_windows.finish_set()

    def _kw(self) -> dict:
        return {} if self.detector is None else {"config": self.detector}

    def _detect_images(self, images: list[np.ndarray], predicted_px) -> list[Detections]:
        """Whole frames: tracking windows around the predictions (WindowTracker)."""
        from irtrack.detect.windows import WindowTracker

        if self.windows is None:
            self.windows = WindowTracker(list(self.names), **self._kw())
        return self.windows.detect(images, predicted_px).detections

    def _detect_tiles(self, frames: list[ObjectFrame], predicted_px) -> SetObservations:
        """Object frames: tile windows around the predictions (ObjectWindowTracker)."""
        from irtrack.detect.tiles.tile_windows import ObjectWindowTracker

        if self.tile_windows is None:
            self.tile_windows = ObjectWindowTracker(list(self.names), threads=self.threads,
                                                    **self._kw())
        step = self.tile_windows.step(frames, predicted_px)
        return SetObservations(step.uv_px(), step.detections, *step.shapes())

    def _paste(self, frames: list[ObjectFrame]) -> list[np.ndarray]:
        """Object-mode tiles pasted into one reused full-size canvas per camera (the
        tiles of the previous frame set reset to background first): the same pixels
        as ObjectFrame.to_image() without allocating 4 MP per camera and frame."""
        out = []
        for k, fr in enumerate(frames):
            w, h = fr.size_px
            t = fr.tile_px
            bg = round(fr.background_dn)
            canvas, last, last_bg = self._canvases.get(k, (None, None, None))
            if canvas is None or canvas.shape != (h, w) or canvas.dtype != fr.tiles.dtype \
                    or last_bg != bg:
                canvas, last = np.full((h, w), bg, dtype=fr.tiles.dtype), np.zeros((0, 2), int)
            for u0, v0 in last:
                canvas[v0 : v0 + t, u0 : u0 + t] = bg
            for (u0, v0), tile in zip(fr.origins_px.tolist(), fr.tiles, strict=True):
                hh, ww = min(t, h - v0), min(t, w - u0)
                canvas[v0 : v0 + hh, u0 : u0 + ww] = tile[:hh, :ww]
            self._canvases[k] = (canvas, fr.origins_px.tolist(), bg)
            out.append(canvas)
        return out
