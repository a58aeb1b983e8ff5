"""Calibration sightings: which pixel each camera saw each calibration point at.

Array convention of the whole package: `uv_px` is (n_cams, n_frames, n_points, 2)
distorted OpenCV pixels (u, v), NaN where a camera did not see a point. A
"point" is one wand LED (n_points = number of wand LEDs, in `offsets_mm` order)
or the single LED of a self-calibration (n_points = 1).

Three sources:
- `identify_wand`/`wand_sightings`: blobs per camera per frame -> the wand LEDs,
  found by collinearity and their known spacing ratio; frames with extra or
  missing blobs are rejected for that camera.
- `single_led_sightings`: one blob per camera per frame (MultiCamSelfCal-like).
- `read_sightings_csv`: rows `frame, camera, u_px, v_px[, point]` from any system.
"""

from __future__ import annotations

import csv
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from irtrack.records.detections import FLAG_EDGE, FLAG_MERGED
from irtrack.records.errors import CalibrationError

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Sightings:
    """2-D sightings of calibration points by several cameras.

    Attributes:
        camera_names: (n_cams,) names, in the order of `uv_px`.
        uv_px: (n_cams, n_frames, n_points, 2) float64 pixels, NaN where unseen.
        frame_ids: (n_frames,) int64 frame numbers of the source.
        wand_offsets_mm: (n_points,) LED positions along the wand [mm], or None
            when the points are not on a wand (single LED, scale-free).
        rejected: counts of input that was dropped (e.g. {"csv_rows": 3,
            "frames_wrong_blob_count": {...}}), for the report.
    """

    camera_names: tuple[str, ...]
    uv_px: np.ndarray
    frame_ids: np.ndarray
    wand_offsets_mm: np.ndarray | None = None
    rejected: dict = field(default_factory=dict)

    def __post_init__(self):
        uv = np.asarray(self.uv_px, dtype=np.float64)
        names = tuple(self.camera_names)
        if uv.ndim != 4 or uv.shape[-1] != 2 or uv.shape[0] != len(names):
            raise CalibrationError(
                f"sightings uv_px: expected shape ({len(names)}, n_frames, n_points, 2)"
                f" but found {uv.shape}"
            )
        frame_ids = np.asarray(self.frame_ids, dtype=np.int64).reshape(-1)
        if len(frame_ids) != uv.shape[1]:
            raise CalibrationError(
                f"sightings frame_ids: expected {uv.shape[1]} ids, found {len(frame_ids)}"
            )
        uv = uv.copy()
        uv[~np.isfinite(uv).all(-1)] = np.nan  # one NaN coordinate = unseen
        uv.setflags(write=False)
        object.__setattr__(self, "camera_names", names)
        object.__setattr__(self, "uv_px", uv)
        object.__setattr__(self, "frame_ids", frame_ids)
        if self.wand_offsets_mm is not None:
            off = np.asarray(self.wand_offsets_mm, dtype=np.float64).reshape(-1)
            if len(off) != uv.shape[2]:
                raise CalibrationError(
                    f"wand has {len(off)} LEDs but the sightings have {uv.shape[2]} points"
                )
            object.__setattr__(self, "wand_offsets_mm", off)

    @property
    def n_cams(self) -> int:
        return self.uv_px.shape[0]

    @property
    def n_frames(self) -> int:
        return self.uv_px.shape[1]

    @property
    def n_points(self) -> int:
        return self.uv_px.shape[2]

    @property
    def seen(self) -> np.ndarray:
        """(n_cams, n_frames, n_points) bool: the camera saw the point."""
        return np.isfinite(self.uv_px[..., 0])

    def counts(self) -> dict[str, int]:
        """Sightings (observed points) per camera name."""
        return {n: int(c) for n, c in zip(self.camera_names, self.seen.sum((1, 2)), strict=True)}

    def shared_counts(self) -> np.ndarray:
        """(n_cams, n_cams) int: points seen by both cameras (diagonal: by each)."""
        s = self.seen.reshape(self.n_cams, -1).astype(np.int64)
        return s @ s.T

    def subset_frames(self, index: np.ndarray) -> Sightings:
        """Sightings of the frames `index` (int indices or a bool mask)."""
        return Sightings(self.camera_names, self.uv_px[:, index], self.frame_ids[index],
                         self.wand_offsets_mm, self.rejected)


def parse_wand(text: str) -> np.ndarray:
    """'0,166,500' -> (3,) offsets [mm]; CalibrationError with the fix if invalid."""
    try:
        offsets = np.array([float(v) for v in str(text).split(",")])
    except ValueError as exc:
        raise CalibrationError(
            f"--wand {text!r} is not a list of numbers; give the LED offsets along the wand"
            " in mm, e.g. --wand 0,166,500"
        ) from exc
    check_wand(offsets)
    return offsets


def check_wand(offsets_mm) -> np.ndarray:
    """Validate wand offsets: 3 increasing finite values, the middle one off-centre."""
    off = np.asarray(offsets_mm, dtype=np.float64).reshape(-1)
    if len(off) != 3 or not np.all(np.isfinite(off)) or not np.all(np.diff(off) > 0):
        raise CalibrationError(
            f"wand offsets {off.tolist()}: expected 3 increasing values in mm, e.g. 0,166,500"
        )
    ratio = (off[1] - off[0]) / (off[2] - off[0])
    if abs(ratio - 0.5) < 0.05:
        raise CalibrationError(
            f"wand offsets {off.tolist()}: the middle LED is at {ratio:.2f} of the length, too"
            " close to the centre to tell the two ends apart; use an asymmetric wand"
            " (e.g. 0,166,500)"
        )
    return off


def identify_wand(
    uv_px: np.ndarray, offsets_mm, ratio_tolerance: float = 0.08, line_tolerance: float = 0.02
) -> np.ndarray | None:
    """Find the wand in one camera's blobs of one frame.

    Args:
        uv_px: (n_blobs, 2) pixels.
        offsets_mm: (3,) wand LED offsets [mm].
        ratio_tolerance: allowed |ratio - expected| of the middle LED's position
            along the bar in the image (perspective moves it by a few percent).
        line_tolerance: allowed distance of the middle blob from the line through
            the ends, as a fraction of the end-to-end length in the image.

    Returns:
        (3, 2) pixels in `offsets_mm` order, or None when the blobs are not
        exactly three collinear points with the wand's spacing.
    """
    uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
    uv = uv[np.isfinite(uv).all(1)]
    if len(uv) != 3:
        return None
    off = np.asarray(offsets_mm, dtype=np.float64)
    expected = (off[1] - off[0]) / (off[2] - off[0])
    d = np.linalg.norm(uv[:, None] - uv[None], axis=-1)
    i, j = np.unravel_index(np.argmax(d), d.shape)  # the two ends
    k = 3 - i - j
    length = d[i, j]
    if length <= 1.0:
        return None
    axis = (uv[j] - uv[i]) / length
    rel = uv[k] - uv[i]
    off_line = abs(rel[0] * axis[1] - rel[1] * axis[0])
    if off_line > line_tolerance * length:
        return None
    ratio = float(rel @ axis) / length  # middle's position from end i, 0..1
    if abs(ratio - expected) <= ratio_tolerance:
        return uv[[i, k, j]]
    if abs((1.0 - ratio) - expected) <= ratio_tolerance:
        return uv[[j, k, i]]
    return None


def wand_sightings(
    blobs: Sequence[Mapping[str, np.ndarray]],
    camera_names: Sequence[str],
    offsets_mm,
    frame_ids: Sequence[int] | None = None,
    **tolerances,
) -> Sightings:
    """Wand sightings from blobs: `blobs[f][camera]` is a (n_blobs, 2) pixel array.

    A camera's frame counts only if its blobs are exactly the three wand LEDs
    (`identify_wand`); the rest are counted in `rejected`. Raises
    CalibrationError when no frame of any camera matches the wand.
    """
    off = check_wand(offsets_mm)
    names = tuple(camera_names)
    uv = np.full((len(names), len(blobs), 3, 2), np.nan)
    wrong_count = dict.fromkeys(names, 0)
    not_wand = dict.fromkeys(names, 0)
    for f, frame in enumerate(blobs):
        for c, name in enumerate(names):
            points = frame.get(name)
            if points is None:
                continue
            points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
            n_finite = int(np.isfinite(points).all(1).sum())
            if n_finite == 0:
                continue
            if n_finite != 3:
                wrong_count[name] += 1
                continue
            found = identify_wand(points, off, **tolerances)
            if found is None:
                not_wand[name] += 1
            else:
                uv[c, f] = found
    matched = int(np.isfinite(uv[..., 0, 0]).sum())
    three = matched + sum(not_wand.values())
    if matched == 0 or matched < 0.1 * three:  # a wrong wand still matches a few by chance
        head = "no frame matches" if matched == 0 else (
            f"only {matched} of {three} camera frames with 3 blobs match")
        raise CalibrationError(
            f"{head} the wand {off.tolist()} mm: {sum(not_wand.values())} camera frames had"
            " 3 blobs not collinear with middle ratio"
            f" {(off[1] - off[0]) / (off[2] - off[0]):.3f}, {sum(wrong_count.values())} had"
            " another number of blobs; check --wand (LED offsets along the wand, mm) or use"
            " --no-wand for a single LED"
        )
    ids = np.arange(len(blobs)) if frame_ids is None else np.asarray(frame_ids)
    return Sightings(names, uv, ids, off, {"camera_frames_wrong_blob_count": wrong_count,
                                            "camera_frames_not_wand": not_wand})


def single_led_sightings(
    blobs: Sequence[Mapping[str, np.ndarray]],
    camera_names: Sequence[str],
    frame_ids: Sequence[int] | None = None,
) -> Sightings:
    """Single-LED sightings: a camera's frame counts only with exactly one blob."""
    names = tuple(camera_names)
    uv = np.full((len(names), len(blobs), 1, 2), np.nan)
    wrong_count = dict.fromkeys(names, 0)
    for f, frame in enumerate(blobs):
        for c, name in enumerate(names):
            points = frame.get(name)
            if points is None:
                continue
            points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
            points = points[np.isfinite(points).all(1)]
            if len(points) == 1:
                uv[c, f, 0] = points[0]
            elif len(points) > 1:
                wrong_count[name] += 1
    ids = np.arange(len(blobs)) if frame_ids is None else np.asarray(frame_ids)
    return Sightings(names, uv, ids, None, {"camera_frames_wrong_blob_count": wrong_count})


def _natural_key(name: str):
    digits = "".join(ch for ch in name if ch.isdigit())
    return (name.rstrip("0123456789"), int(digits) if digits else -1, name)


def read_sightings_csv(path: str | Path, wand_offsets_mm=None,
                       point_ids: Sequence[int] | None = None) -> Sightings:
    """Read rows `frame, camera, u_px, v_px[, point]` (header required).

    point_ids: the labels of a surveyed target in column order; the `point` column
    then holds these labels (any integers) and one not among them is an error.

    With a `point` column the points are labelled (0.. in wand order); without
    one, each camera's rows of a frame are its blobs, and the wand (or a single
    LED when `wand_offsets_mm` is None) is found in them. Rows with NaN or
    non-numeric values are dropped and counted (`rejected["csv_rows"]`, with a
    warning); with a `flags` column (irtrack-track --detections-out), blobs flagged
    as clipped at the border or merged are dropped and counted too. A file
    without a usable row raises CalibrationError.
    """
    path = Path(path)
    try:
        handle = open(path, newline="")
    except OSError as exc:
        raise CalibrationError(f"cannot read sightings CSV {path}: {exc.strerror}") from exc
    with handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise CalibrationError(f"sightings CSV {path} is empty; expected a header row"
                                   " 'frame,camera,u_px,v_px[,point]'")
        header = [h.strip().lower() for h in header]
        missing = [k for k in ("frame", "camera", "u_px", "v_px") if k not in header]
        if missing:
            raise CalibrationError(
                f"sightings CSV {path}: missing column(s) {', '.join(missing)}; expected a"
                f" header 'frame,camera,u_px,v_px[,point]', found {','.join(header)}"
            )
        col = {k: header.index(k) for k in ("frame", "camera", "u_px", "v_px", "point",
                                            "flags") if k in header}
        rows, bad, first_bad, flagged = [], 0, None, 0
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                frame = float(row[col["frame"]])
                u, v = float(row[col["u_px"]]), float(row[col["v_px"]])
                point = float(row[col["point"]]) if "point" in col else 0.0
                camera = row[col["camera"]].strip()
                ok = (all(math.isfinite(x) for x in (frame, u, v, point)) and camera
                      and frame == int(frame) and point == int(point) and point >= 0)
            except (ValueError, IndexError):
                ok = False
            if not ok:
                bad += 1
                first_bad = first_bad or line_no
                continue
            if frame < 0:
                raise CalibrationError(f"sightings CSV {path} line {line_no}: frame"
                                       f" {int(frame)} is negative; frame numbers count from"
                                       " 0: renumber the frames")
            if "flags" in col and _suspect_flags(row[col["flags"]]):
                flagged += 1  # clipped at the border or merged: a biased centroid
                continue
            rows.append((int(frame), camera, u, v, int(point)))
    if not rows:
        raise CalibrationError(
            f"sightings CSV {path} has no usable row ({bad} rejected with NaN or non-numeric"
            " values); expected rows 'frame,camera,u_px,v_px[,point]'"
        )
    if bad:
        log.warning("%s: rejected %d row(s) with NaN or non-numeric values (first at line %d)",
                    path, bad, first_bad)
    names = tuple(sorted({r[1] for r in rows}, key=_natural_key))
    if len(names) < 2:
        raise CalibrationError(
            f"sightings CSV {path} names only camera(s) {', '.join(names)}; need >= 2 cameras"
        )
    frames = np.array(sorted({r[0] for r in rows}))
    frame_index = {f: i for i, f in enumerate(frames)}
    cam_index = {n: i for i, n in enumerate(names)}
    rejected = {"csv_rows": bad, "csv_rows_edge_or_merged": flagged}
    if point_ids is not None and "point" not in col:
        raise CalibrationError(f"sightings CSV {path} has no point column; a target needs"
                               " 'frame,camera,u_px,v_px,point' with point = target point id")
    if "point" in col:
        n_points = max(r[4] for r in rows) + 1
        if point_ids is not None:
            index = {int(i): k for k, i in enumerate(point_ids)}
            unknown = sorted({r[4] for r in rows} - set(index))
            if unknown:
                raise CalibrationError(
                    f"sightings CSV {path}: point id(s) {', '.join(map(str, unknown[:5]))}"
                    f"{' ...' if len(unknown) > 5 else ''} are not in the target; check that"
                    " the detections and the target file number the points alike")
            rows = [(f, c, u, v, index[p]) for f, c, u, v, p in rows]
            n_points = len(index)
        if wand_offsets_mm is not None:
            off = check_wand(wand_offsets_mm)
            if n_points != len(off):
                raise CalibrationError(
                    f"sightings CSV {path}: point labels 0..{n_points - 1} but the wand has"
                    f" {len(off)} LEDs; check --wand or the point column"
                )
        uv = np.full((len(names), len(frames), n_points, 2), np.nan)
        duplicates = 0
        for frame, camera, u, v, point in rows:
            slot = uv[cam_index[camera], frame_index[frame], point]
            if np.isfinite(slot[0]):
                duplicates += 1
            slot[:] = (u, v)
        rejected["csv_duplicate_rows"] = duplicates
        if duplicates:
            log.warning("%s: %d sighting(s) given twice (the same frame, camera and point; the"
                        " last kept); check that the file holds each sighting once", path,
                        duplicates)
        return Sightings(names, uv, frames, None if wand_offsets_mm is None
                         else np.asarray(wand_offsets_mm, float), rejected)
    twice = len(rows) - len(set(rows))
    if twice:
        log.warning("%s: %d blob row(s) given twice (the same frame, camera and position);"
                    " check that the file holds each sighting once", path, twice)
    blobs: list[dict[str, list]] = [dict() for _ in frames]
    for frame, camera, u, v, _ in rows:
        blobs[frame_index[frame]].setdefault(camera, []).append((u, v))
    blobs_np = [{k: np.asarray(v) for k, v in b.items()} for b in blobs]
    if wand_offsets_mm is None:
        s = single_led_sightings(blobs_np, names, frames)
    else:
        s = wand_sightings(blobs_np, names, wand_offsets_mm, frames)
    return Sightings(s.camera_names, s.uv_px, s.frame_ids, s.wand_offsets_mm,
                     {**rejected, **s.rejected})


def _suspect_flags(text: str) -> bool:
    """True for irtrack.records.detections flags with the EDGE or MERGED bit (detections CSV)."""
    try:
        return bool(int(float(text)) & (FLAG_EDGE | FLAG_MERGED))
    except ValueError:
        return False


def write_sightings_csv(path: str | Path, sightings: Sightings) -> None:
    """Write labelled rows `frame, camera, u_px, v_px, point` (seen points only)."""
    with open(path, "w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow(["frame", "camera", "u_px", "v_px", "point"])
        c, f, p = np.nonzero(sightings.seen)
        for ci, fi, pi in zip(c, f, p, strict=True):
            u, v = sightings.uv_px[ci, fi, pi]
            w.writerow([int(sightings.frame_ids[fi]), sightings.camera_names[ci],
                        repr(float(u)), repr(float(v)), int(pi)])
