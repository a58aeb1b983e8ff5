"""The closed loop's own calibration of the rig, made as a user makes one.

    wand waved through the volume (synthetic_data.wand), then the ground square on the floor
      -> the true rig renders them (object mode, motion blur over the exposure)
      -> irtrack.detect finds the blobs (clipped or merged blobs dropped)
      -> calibration.sightings.wand_sightings (the wand LEDs by collinearity and spacing)
      -> calibration.calibrate.calibrate from the data sheet's focal length (no poses)
      -> world frame from the ground square (calibration.world.ground_square_transform)
      -> <cache>/calibration/<key>.toml (irtrack.io.user_cache), written through
         irtrack.records.file_safety.atomic_write

The renderer keeps the true rig; the tracker only sees this file. The file is a pure function
of the rig, the sensor model, the seed, the session settings and the code that makes it
(all in its name's key), so the same seed gives the same bytes: a file found under that
name is reused, and a fresh one is read back before use, so both give the same run.

`scenario_calibration(spec, true_rig, seed)` resolves a scenario's calibration: "" = this
one, "true" = the true rig (the idealisation, opt-in), else a calibration file; it returns
the Rig and a CalibrationInfo (what `irtrack-run --json` reports as `calibration`).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import time
from dataclasses import asdict, dataclass
from itertools import permutations, product
from pathlib import Path

import numpy as np
import tomli_w
from threadpoolctl import threadpool_limits

import calibration
import irtrack.detect
import synthetic_data
from calibration.calibrate import CalibrationOptions, calibrate, result_with_state
from calibration.initialise import guess_cameras
from calibration.report import summarise
from calibration.sighting_points import triangulate_sightings
from calibration.sightings import Sightings, wand_sightings
from calibration.world import ground_square_transform, triangulate_markers
from irtrack.detect.object_frame import detect_object_frame
from irtrack.io.files import made_once
from irtrack.io.user_cache import calibration_dir
from irtrack.records.detections import FLAG_EDGE, FLAG_MERGED
from irtrack.records.errors import CalibrationError
from irtrack.records.file_safety import atomic_write
from irtrack.records.rig import Rig
from synthetic_data.renderer import Renderer
from synthetic_data.sensor_model import SensorModel
from synthetic_data.smartx_rig import FIELD_OF_VIEW_DEG
from synthetic_data.wand import (
    GROUND_ARM_X_MM,
    GROUND_ARM_Y_MM,
    WAND_OFFSETS_MM,
    ground_square_markers,
    wand_frames,
)

log = logging.getLogger(__name__)

WAND_FRAME0 = 1_000_000  # renderer frame index of the first wand frame (noise apart from runs)
WAND_STREAM = 0x57_41_4E_44  # seed stream of the wand's motion
SUBSTEP_PX = 0.5  # motion blur drawn in sub-steps at most this far apart [px]
MAX_SUBSTEPS = 8
ARM_TOLERANCE_MM = 2.0  # the ground square's measured arms must match their length to this


@dataclass(frozen=True)
class WandSession:
    """How the rig is calibrated: `wand_frames` frames of the wand (250 FPS), then
    `ground_frames` of the ground square alone; intrinsics start from the data sheet's field
    of view (`field_of_view_deg`: focal length, principal point at the centre, no
    distortion), poses from the essential matrices; the lens model of each camera is chosen
    from the data (calibration's default model selection), as irtrack-calibrate does."""

    wand_frames: int = 1000
    ground_frames: int = 10
    wand_offsets_mm: tuple[float, ...] = WAND_OFFSETS_MM
    field_of_view_deg: float = FIELD_OF_VIEW_DEG

    def options(self) -> CalibrationOptions:
        return CalibrationOptions()


DEFAULT_SESSION = WandSession()


@dataclass(frozen=True)
class CalibrationInfo:
    """Which calibration the tracker uses and how good it is (the JSON's `calibration`).

    source: "wand frames" (irtrack's own), "file" (--calibration CAL.toml) or "true rig".
    path: the file, or None for the true rig.
    mean_wand_error_mm: mean |measured - true| wand length [mm] (None if unknown).
    reprojection_mean_px: mean inlier reprojection error [px] (None if unknown).
    made_s: time this run spent making it [s]; None when it was read from a file.
    """

    source: str
    path: str | None
    mean_wand_error_mm: float | None
    reprojection_mean_px: float | None
    made_s: float | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def scenario_calibration(spec: str, true_rig: Rig, seed: int,
                         sensor: SensorModel | None = None, session: WandSession | None = None,
                         folder: Path | None = None) -> tuple[Rig, CalibrationInfo]:
    """The rig the tracker believes in: spec "" = irtrack's own from wand frames (made once
    per rig, sensor, seed and session, then read from `folder`; defaults DEFAULT_SESSION and
    user_cache.calibration_dir()), "true" = the true rig, else the path of a calibration file
    (CalibrationError naming it if unusable)."""
    if spec == "true":
        return true_rig, CalibrationInfo("true rig", None, None, None)
    if spec:
        rig = Rig.load(spec)
        return rig, CalibrationInfo("file", str(spec), _meta(rig, "mean_3d_error_mm"),
                                    _meta(rig, "reprojection_mean_px"))
    return own_calibration(true_rig, seed, sensor, session, folder)


def _meta(rig: Rig, key: str) -> float | None:
    value = rig.metadata.get(key)
    return float(value) if isinstance(value, int | float) else None


def _text(rig: Rig, key: str, fmt: str) -> str:
    value = _meta(rig, key)
    return "n/a" if value is None else format(value, fmt)


def calibration_path(true_rig: Rig, seed: int, sensor: SensorModel | None = None,
                     session: WandSession | None = None, folder: Path | None = None) -> Path:
    """<folder>/wand-seed<seed>-<key>.toml; key = hash of the rig, sensor model, seed, session
    and the source of the packages that render, detect and calibrate."""
    digest = hashlib.sha256()
    digest.update(tomli_w.dumps(true_rig.to_toml_dict()).encode())
    digest.update(repr(asdict(sensor or SensorModel())).encode())
    digest.update(repr((int(seed), asdict(session or DEFAULT_SESSION))).encode())
    digest.update(_source_digest())
    name = f"wand-seed{int(seed)}-{digest.hexdigest()[:12]}.toml"
    return Path(folder or calibration_dir()) / name


@functools.cache
def _source_digest() -> bytes:
    """Hash of the code that renders, detects and calibrates (read once per process, so
    that one run keeps one key while its files are edited)."""
    digest = hashlib.sha256()
    for package in (calibration, synthetic_data, irtrack.detect):
        for source in sorted(Path(package.__file__).parent.glob("*.py")):
            digest.update(source.read_bytes())
    digest.update(Path(__file__).read_bytes())
    return digest.digest()


def own_calibration(true_rig: Rig, seed: int, sensor: SensorModel | None = None,
                    session: WandSession | None = None,
                    folder: Path | None = None) -> tuple[Rig, CalibrationInfo]:
    """irtrack's calibration of `true_rig` from rendered wand frames, read from its file
    (made and written first when there is none)."""
    session = session or DEFAULT_SESSION
    path = calibration_path(true_rig, seed, sensor, session, folder)
    with made_once(path):  # two workers of a sweep on one seed: one calibrates, one reads
        return _own_calibration(path, true_rig, seed, sensor, session)


def _own_calibration(path: Path, true_rig: Rig, seed: int, sensor: SensorModel | None,
                     session: WandSession) -> tuple[Rig, CalibrationInfo]:
    made_s = rig = None
    unreadable = False
    if path.exists():
        try:
            rig = Rig.load(path)
        except CalibrationError as exc:  # kept as <name>.bak, made again
            log.warning("%s; making it again", exc)
            unreadable = True
    if rig is None:
        log.warning("calibrating the rig from %d rendered wand frames (first run only, up to a"
                    " minute) ...", session.wand_frames)
        t0 = time.perf_counter()
        with threadpool_limits(limits=1, user_api="blas"):  # the same bytes on any machine
            made = calibrate_from_wand_frames(true_rig, seed, sensor, session)
        atomic_write(path, lambda tmp: tmp.write_bytes(tomli_w.dumps(made.to_toml_dict())
                                                       .encode()), "calibration file",
                     backup=unreadable)  # else another run may have written the same bytes
        rig = Rig.load(path)  # the run uses what a later run reads back
        made_s = time.perf_counter() - t0
        log.warning("calibration written to %s in %.0f s: mean 3-D wand error %s mm, mean"
                    " reprojection error %s px", path, made_s,
                    _text(rig, "mean_3d_error_mm", ".4f"), _text(rig, "reprojection_mean_px",
                                                                ".3f"))
    return rig, CalibrationInfo("wand frames", str(path), _meta(rig, "mean_3d_error_mm"),
                                _meta(rig, "reprojection_mean_px"), made_s)


# -- the session: render, detect, calibrate -----------------------------------------------------
def _blobs(renderer: Renderer, frame: int, points_mm: np.ndarray) -> dict[str, np.ndarray]:
    """{camera: (n, 2) blob centroids [px]} of one frame set; blobs clipped at the border or
    merged are dropped (biased centroids), as irtrack-calibrate --frames does."""
    frames, _ = renderer.render_object(frame, points_mm)
    out = {}
    for camera_frame in frames:
        det = detect_object_frame(camera_frame)
        out[camera_frame.camera] = det.uv_px[(det.flags & (FLAG_EDGE | FLAG_MERGED)) == 0]
    return out


def _substeps(renderer: Renderer, wand_mm: np.ndarray, velocity_mm_s: np.ndarray,
              px_per_mm: float) -> np.ndarray:
    """(n_sub, n_leds, 3) positions spread over the exposure around the frame's instant."""
    exposure = renderer.sensor.exposure_s
    blur_px = float(np.max(np.linalg.norm(velocity_mm_s, axis=-1))) * exposure * px_per_mm
    n_sub = int(min(MAX_SUBSTEPS, max(1, math.ceil(blur_px / SUBSTEP_PX))))
    dt = exposure * ((np.arange(n_sub) + 0.5) / n_sub - 0.5)
    return wand_mm[None] + dt[:, None, None] * velocity_mm_s[None]


def calibrate_from_wand_frames(true_rig: Rig, seed: int, sensor: SensorModel | None = None,
                               session: WandSession | None = None) -> Rig:
    """Render the wand session with `true_rig`, detect it and calibrate (module docstring);
    the calibrated Rig in the ground square's world frame, its quality in the metadata."""
    session = session or DEFAULT_SESSION
    renderer = Renderer(true_rig, sensor, seed=seed)
    fps = float(true_rig.metadata.get("frame_rate_hz", 250.0))
    names = list(true_rig.names)
    size = true_rig[0].size_px
    focal_px = 0.5 * size[0] / math.tan(math.radians(session.field_of_view_deg) / 2)
    px_per_mm = focal_px / 2000.0  # the rig stands ~2 m from the volume
    rng = np.random.default_rng([int(seed), WAND_STREAM])
    wand = wand_frames(session.wand_frames, rng, offsets_mm=session.wand_offsets_mm,
                       frame_rate_hz=fps)
    velocity = np.gradient(wand, axis=0) * fps if len(wand) > 1 else np.zeros_like(wand)
    blobs = [_blobs(renderer, WAND_FRAME0 + f,
                    _substeps(renderer, wand[f], velocity[f], px_per_mm))
             for f in range(len(wand))]
    sightings = wand_sightings(blobs, names, session.wand_offsets_mm)
    result = calibrate(sightings, guess_cameras(names, size, focal_px), session.options())
    square = ground_square_markers()
    first = WAND_FRAME0 + len(wand)
    ground = ground_sightings([_blobs(renderer, first + k, square)
                               for k in range(session.ground_frames)], result.state)
    markers = triangulate_markers(result.state, ground)
    arms = np.linalg.norm(markers[1:] - markers[0], axis=1)
    if np.any(np.abs(arms - (GROUND_ARM_X_MM, GROUND_ARM_Y_MM)) > ARM_TOLERANCE_MM):
        raise CalibrationError(
            f"the ground square's arms measure {arms.round(2).tolist()} mm, not"
            f" {[GROUND_ARM_X_MM, GROUND_ARM_Y_MM]}; the wand calibration failed: use"
            " --calibration CAL.toml or --calibration true"
        )
    result = result_with_state(result, ground_square_transform(markers).apply(result.state))
    summary = summarise(result, sightings)
    metadata = {
        "calibrated_by": "irtrack-run: rendered wand frames -> irtrack.detect -> calibration",
        "world_frame": "ground square",
        "seed": int(seed),
        "wand_frames": int(session.wand_frames),
        "reprojection_rms_px": summary["reprojection_rms_px"],
        "reprojection_mean_px": summary["reprojection_mean_px"],
        "outliers_rejected": summary["outliers_rejected"],
        "mean_3d_error_mm": summary["mean_3d_error_mm"],
        "rating": summary["rating"],
    }
    return Rig(tuple(result.state.cameras), {k: v for k, v in metadata.items() if v is not None})


def ground_sightings(blobs: list[dict[str, np.ndarray]], state) -> Sightings:
    """Labelled sightings (n_cams, n_frames, 3, 2) of the ground square (origin, +x, +y)
    from each camera's blobs of each frame, under the calibrated cameras `state`.

    In the camera where the two arms differ most in the image, the origin is the blob
    opposite the longest side and +x the end of the longer arm. The orders of the next two
    cameras' blobs are chosen together (two views alone can be fooled: a wrong pairing of
    a planar square seen from opposite sides can reproject well), those of the rest one by
    one, each time the orders whose triangulated points best reproject in every labelled
    camera. A camera without exactly three blobs in a frame does not see it.
    """
    names = list(state.names)
    uv = np.full((len(names), len(blobs), 3, 2), np.nan)
    orders = list(permutations(range(3)))
    for f, frame in enumerate(blobs):
        seen = {c: np.asarray(frame.get(n, ()), float).reshape(-1, 2)
                for c, n in enumerate(names)}
        seen = {c: p for c, p in seen.items() if len(p) == 3}
        if len(seen) < 2:
            continue
        by_clarity = sorted(seen, key=lambda c: -_by_arms(seen[c])[1])
        labelled = {by_clarity[0]: _by_arms(seen[by_clarity[0]])[0]}
        for group in (by_clarity[1:3], *([c] for c in by_clarity[3:])):
            options = [{c: seen[c][list(o)] for c, o in zip(group, choice, strict=True)}
                       for choice in product(orders, repeat=len(group))]
            labelled.update(min(options, key=lambda o: _cost(state, {**labelled, **o})))
        for c, points in labelled.items():
            uv[c, f] = points
    return Sightings(tuple(names), uv, np.arange(len(blobs)))


def _by_arms(points: np.ndarray) -> tuple[np.ndarray, float]:
    """(origin, +x, +y) of three image points of the square, and how clear-cut the arms
    are (longer / shorter arm in the image)."""
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    origin = int(np.argmax([d[1, 2], d[0, 2], d[0, 1]]))  # opposite the longest side
    a, b = (i for i in range(3) if i != origin)
    x, y = (a, b) if d[origin, a] >= d[origin, b] else (b, a)
    return points[[origin, x, y]], float(d[origin, x] / max(d[origin, y], 1e-9))


def _cost(state, labelled: dict[int, np.ndarray]) -> float:
    """Summed reprojection error [px] over the labelled cameras ({camera: (3, 2) px}) of the
    three points triangulated from them."""
    uv = np.full((len(state.names), 3, 2), np.nan)
    for c, points in labelled.items():
        uv[c] = points
    points = triangulate_sightings(state, uv)
    total = 0.0
    for c, seen in labelled.items():
        error = np.linalg.norm(state.camera(c).project(points) - seen, axis=-1)
        total += float(np.sum(np.where(np.isfinite(error), error, 1e6)))
    return total
