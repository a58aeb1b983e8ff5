"""The irtrack-synth dataset writer: frames and truth of a motion scenario in one folder.

`write_dataset(DatasetConfig)` renders a synthetic_data.motions scenario with the
Renderer (whole frames) and writes (layout below); returns a `DatasetSummary`.

Folder layout:

    <out>/dataset.toml          how it was made: scenario, seed, fps, sensor model, figures
    <out>/calibration.toml      the true rig (anipose layout, irtrack.records.rig)
    <out>/bumped.toml           with `bump`: the rig from the bump's frame on (one camera turned)
    <out>/scene.toml            the marker layout (wing; the ground square for `wand`, whose
                            last `ground_frames` frames show the square alone)
    <out>/<camera>/<frame:06d>.png
    <out>/truth_markers.csv     frame, time_s, marker, x_mm, y_mm, z_mm (F_C, mid-exposure)
    <out>/truth_blobs.csv       frame, camera, marker, u_px, v_px, visible, peak_dn
    <out>/truth_wing.csv        frame, time_s, z1_mm..z12_mm, theta_deg, phi_deg, psi_deg,
                                r_x_mm, r_y_mm, r_z_mm (the wing scenarios; the columns and
                                units of irtrack-track's wing CSV, plus F_B's origin)
    <out>/truth_bodies.csv      `bodies` only (no scene.toml): frame, body, x_mm, y_mm,
                                z_mm, qw, qx, qy, qz (pivot position and orientation in F_C,
                                mid-exposure), markers_visible (markers >= 2 cameras see)
    <out>/bodies/<body>.toml    `bodies` only: the marker sets (irtrack.records.marker_set)

The `bodies` scenario's frames are object-mode frames (Renderer.render_object, as a mocap
camera in object mode sends them, with the guard ring of neighbour tiles so that no blob
is cut): the tiles around the blobs, every other pixel at the background level; the
other scenarios' are whole frames.

With `optics` other than clean (synthetic_data.artefacts) truth_blobs.csv gains the
columns kind (led | reflection | glint | lamp), hidden_fraction (of an LED's blob under
a strut) and saturated (1 = an LED driven brighter, blooming), and rows for every
reflection, glint and lamp in view (marker: the LED reflected, or the LED a near glint
circles); truth_hot_pixels.csv lists camera, u_px, v_px, dark_dn of the hot pixels and
dataset.toml an [optics] table (profile and switches). Clean datasets are unchanged.

Time: frame k is exposed over time_s +- exposure_s / 2 with time_s = k / fps, so the
truth is at mid-exposure. Moving LEDs are rendered at `n_substeps` instants evenly
spread over the exposure (motion blur), chosen per frame from how far the fastest blob
moves during it (<= 0.2 px between sub-steps).

truth_blobs u_px, v_px is the centroid of the LED's noise-free blob (the mean of its
sub-step projections; the projection of truth_markers up to the curvature of the
motion over one exposure, < 1e-4 px here); visible = 1 when the LED makes a blob on the
sensor with a noise-free peak >= visible_min_peak_dn above background.

The folder is built beside `out` (each file in it written by
irtrack.records.file_safety.atomic_write) and renamed into place when complete, so an
interrupted run leaves nothing half-written, and an existing dataset is replaced only with
`force` (a folder holding anything else is never replaced).
"""

from __future__ import annotations

import csv
import logging
import math
import os
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import tomli_w

from irtrack.records.errors import ConfigError, OutputError
from irtrack.records.file_safety import atomic_write
from irtrack.records.rig import Rig
from synthetic_data.artefact_frames import ArtefactRenderer
from synthetic_data.artefacts import ArtefactProfile
from synthetic_data.bodies import TRUTH_COLUMNS
from synthetic_data.motions import (
    MORPH_DESCRIPTION,
    MOTION_SCENARIOS,
    MotionScenario,
    make_motion_scenario,
)
from synthetic_data.renderer import Renderer
from synthetic_data.sensor_model import SensorModel
from synthetic_data.smartx_rig import BUMP_AXIS, bumped_camera, check_bump, default_rig
from synthetic_data.wand import WAND_OFFSETS_MM

logger = logging.getLogger(__name__)

DEFAULT_OUT = Path("out/synth")
MAX_SUBSTEPS = 64
SUBSTEP_PX = 0.2

# ---------------------------------------------------------------- configuration


@dataclass(frozen=True)
class DatasetConfig:
    """Everything `write_dataset` needs; validated on construction (ConfigError)."""

    out_dir: Path = DEFAULT_OUT
    n_frames: int = 10
    fps: float = 250.0
    seed: int = 0
    scenario: str = "morph"
    n_cameras: int = 5
    resolution: tuple[int, int] = (2048, 2048)
    noise_scale: float = 1.0  # applied to `sensor` (SensorModel.with_noise)
    sensor: SensorModel = field(default_factory=SensorModel)
    wand_offsets_mm: tuple[float, ...] = WAND_OFFSETS_MM
    ground_frames: int = 0  # wand only: frames of the ground square after the wanding
    n_bodies: int = 4  # bodies only
    force: bool = False
    optics_name: str = "clean"  # the --optics profile `optics` came from
    optics: ArtefactProfile = field(default_factory=ArtefactProfile)
    blank: bool = False  # frames without the markers (the rig's static scene alone)
    bump: tuple[str, float, int] | None = None  # (camera, deg, frame): turned from that frame

    def __post_init__(self):
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if int(self.n_frames) != self.n_frames or self.n_frames < 1:
            raise ConfigError(f"--frames {self.n_frames}: the frame count must be an integer"
                              " >= 1, e.g. --frames 10")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ConfigError(f"--fps {self.fps}: the frame rate must be > 0, e.g. --fps 250")
        if self.sensor.exposure_s > 1.0 / self.fps:
            raise ConfigError(
                f"exposure {self.sensor.exposure_s * 1e3:g} ms is longer than the frame"
                f" interval {1e3 / self.fps:g} ms at {self.fps:g} FPS; shorten the exposure"
                " or lower --fps")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ConfigError(f"--seed {self.seed}: use an integer >= 0")
        if self.scenario not in MOTION_SCENARIOS:
            raise ConfigError(f"--scenario {self.scenario!r} is unknown; choose one of"
                              f" {', '.join(MOTION_SCENARIOS)}")
        if int(self.ground_frames) != self.ground_frames or self.ground_frames < 0:
            raise ConfigError(f"--ground-frames {self.ground_frames}: use an integer >= 0")
        if self.scenario == "bodies" and (not self.optics.clean or self.blank):
            raise ConfigError("--scenario bodies renders object-mode frames without the optics"
                              " artefacts; drop --optics / --blank")
        if self.ground_frames and self.scenario != "wand":
            raise ConfigError(f"--ground-frames {self.ground_frames}: the ground square is"
                              " recorded with --scenario wand only")
        if int(self.n_cameras) != self.n_cameras or self.n_cameras < 2:
            raise ConfigError(f"--cameras {self.n_cameras}: a rig needs >= 2 cameras to"
                              " triangulate; use --cameras 2 or more (default 5)")
        if not (math.isfinite(self.noise_scale) and self.noise_scale >= 0):
            raise ConfigError(f"--noise {self.noise_scale}: use a scale >= 0 (0 = noise-free,"
                              " 1 = default) or none/low/default/high")
        if self.bump is not None:
            check_bump(self.bump, self.n_frames + self.ground_frames)
        w, h = self.resolution
        if int(w) != w or int(h) != h or w < 64 or h < 64:
            raise ConfigError(f"--resolution {w}x{h}: use at least 64x64, e.g. 2048x2048")


# ---------------------------------------------------------------- output folder


def check_out_dir(out_dir: Path, force: bool) -> bool:
    """Raise ConfigError unless `out_dir` may be written; True if it must be replaced."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir} is a file, not a folder; choose a folder path")
    if not out_dir.exists() or not any(out_dir.iterdir()):
        return False
    if not force:
        n = sum(1 for _ in out_dir.iterdir())
        raise ConfigError(f"--out {out_dir} already holds {n} entries; pass --force to"
                          " replace that dataset, or choose another --out")
    if not (out_dir / "dataset.toml").is_file():
        raise ConfigError(f"--out {out_dir} holds files that are not an irtrack-synth dataset"
                          " (no dataset.toml): not replacing it even with --force; choose an"
                          " empty or new --out")
    return True


def _write_csv(path: Path, header: list[str], rows) -> None:
    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(header)
            writer.writerows(rows)

    atomic_write(path, write, f"truth file {path.name}", backup=False)


def _fmt(x: float, digits: int = 6) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.{digits}f}"


@dataclass(frozen=True)
class DatasetSummary:
    """What `write_dataset` wrote, with the figures the CLI prints."""

    out_dir: Path
    scenario: str
    n_frames: int
    camera_names: tuple[str, ...]
    resolution: tuple[int, int]
    n_markers: int
    n_png: int
    bytes_written: int
    seconds: float
    peak_dn: tuple[float, float, float]  # min, median, max over visible blobs
    sigma_px: tuple[float, float]  # min, max over visible blobs
    min_cameras_per_marker: int  # over markers and frames
    saturated_pixels: int
    max_substeps: int
    noise_scale: float
    ghost_ratio: float
    seed: int

    def text(self) -> str:
        """A one-paragraph summary."""
        w, h = self.resolution
        return (
            f"Wrote {self.n_frames} frames of the '{self.scenario}' scenario from"
            f" {len(self.camera_names)} cameras ({', '.join(self.camera_names)}; {w}x{h} px)"
            f" to {self.out_dir} in {self.seconds:.1f} s: {self.n_png} PNG files"
            f" ({self.bytes_written / 1e6:.1f} MB), calibration.toml (the true rig),"
            f" {'bodies/ (marker sets)' if self.scenario == 'bodies' else 'scene.toml'},"
            " dataset.toml and the truth CSVs for"
            f" {self.n_markers} markers. Blob peaks {self.peak_dn[0]:.0f} /"
            f" {self.peak_dn[1]:.0f} / {self.peak_dn[2]:.0f} DN above background"
            f" (min / median / max), sigma {self.sigma_px[0]:.2f}-{self.sigma_px[1]:.2f} px,"
            f" {self.saturated_pixels} saturated pixels; every marker seen by >="
            f" {self.min_cameras_per_marker} cameras in every frame; "
            + ("no motion blur above 0.2 px" if self.max_substeps == 1 else
               f"motion blur drawn in up to {self.max_substeps} sub-steps per exposure")
            + f"; noise x{self.noise_scale:g},"
            f" ghosts {'off' if self.ghost_ratio == 0 else f'{self.ghost_ratio:g}'},"
            f" seed {self.seed}."
        )


def substep_times(time_s: float, exposure_s: float, n: int) -> np.ndarray:
    """(n,) instants at the centres of n equal slices of the exposure around time_s."""
    return time_s + exposure_s * ((np.arange(n) + 0.5) / n - 0.5)


def _write_png(path: Path, image: np.ndarray, options: list[int]) -> int:
    """Write one PNG; its size [bytes]."""
    ok, png = cv2.imencode(".png", image, options)
    if not ok:
        raise OutputError(f"could not encode frame {path} as PNG")
    atomic_write(path, lambda tmp: tmp.write_bytes(png.tobytes()), "frame", backup=False)
    return len(png)


def _frame_positions(renderer: Renderer, scenario: MotionScenario, frame: int, time_s: float):
    """Sub-step positions (n_sub, k, 3) of the k markers lit in one frame, their
    mid-exposure positions (k, 3) and emission axes (k, 3) or None."""
    exposure = renderer.sensor.exposure_s
    lit = scenario.active(frame)
    ends = scenario.positions_mm([time_s - exposure / 2, time_s, time_s + exposure / 2])[:, lit]
    normals = scenario.normals_world(time_s, frame)
    a, b = renderer.truth(ends[0], normals).uv_px, renderer.truth(ends[2], normals).uv_px
    blur_px = float(np.nanmax(np.linalg.norm(b - a, axis=-1), initial=0.0))
    n_sub = int(min(MAX_SUBSTEPS, max(1, math.ceil(blur_px / SUBSTEP_PX))))
    if blur_px > MAX_SUBSTEPS * SUBSTEP_PX:
        logger.warning("frame %d: blobs move %.0f px during the exposure; drawn as %d"
                       " sub-steps %.1f px apart", frame, blur_px, n_sub, blur_px / n_sub)
    if n_sub == 1:
        return ends[1][None], ends[1], normals
    points = scenario.positions_mm(substep_times(time_s, exposure, n_sub))[:, lit]
    return points, ends[1], normals


def write_dataset(config: DatasetConfig, progress: bool = True,
                  rig: Rig | None = None) -> DatasetSummary:
    """Render and write a dataset folder (layout in the module docstring)."""
    t_start = time.perf_counter()
    out_dir = config.out_dir
    replace_old = check_out_dir(out_dir, config.force)
    rig = default_rig(config.n_cameras, config.resolution) if rig is None else rig
    sensor = config.sensor.with_noise(config.noise_scale)
    if config.scenario == "bodies":  # object mode with whole blobs (module docstring)
        sensor = replace(sensor, object_guard_ring=True)
    op = config.optics
    if op.hot_pixels_per_megapixel:
        sensor = replace(sensor, hot_pixels_per_megapixel=op.hot_pixels_per_megapixel)
    if op.hot_pixel_max_dn:
        sensor = replace(sensor, hot_pixel_dn=(sensor.hot_pixel_dn[0], op.hot_pixel_max_dn))
    scenario = make_motion_scenario(config.scenario, config.n_frames, config.fps, config.seed,
                                    config.wand_offsets_mm, config.ground_frames,
                                    config.n_bodies)
    renderer = Renderer(rig, sensor, config.seed)
    moved = None if config.bump is None else bumped_camera(rig, *config.bump[:2])
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    partial = out_dir.parent / f".{out_dir.name}.partial-{os.getpid()}"
    shutil.rmtree(partial, ignore_errors=True)
    try:
        partial.mkdir()
        summary = _render_into(partial, config, rig, renderer, scenario, progress, moved)
        if replace_old:
            old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"
            os.replace(out_dir, old)
            os.replace(partial, out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            if out_dir.exists():
                out_dir.rmdir()  # empty (checked above)
            os.replace(partial, out_dir)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return DatasetSummary(out_dir=out_dir, seconds=time.perf_counter() - t_start, **summary)


def _render_into(folder: Path, config: DatasetConfig, rig: Rig, renderer: Renderer,
                 scenario: MotionScenario, progress: bool, moved: Rig | None) -> dict:
    from tqdm import tqdm

    sensor = renderer.sensor
    names = rig.names
    for name in names:
        (folder / name).mkdir()
    marker_rows, blob_rows, wing_rows, body_rows = [], [], [], []
    centres = np.stack([c.center_world_mm for c in rig.cameras])
    peaks, sigmas, min_cams, saturated, max_sub, n_bytes = [], [], [], 0, 1, 0
    png_opts = [cv2.IMWRITE_PNG_COMPRESSION, 1]
    n_total = config.n_frames + config.ground_frames
    frames = range(n_total)
    art = None if config.optics.clean else ArtefactRenderer.for_scenario(
        renderer, scenario, config.optics, config.seed)
    bar = tqdm(frames, desc="irtrack-synth", unit="frame", disable=not progress,
               leave=False)
    # PNG encoding (the slow part) runs in threads beside the next frame's rendering
    pool = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)))
    pending = []
    try:
        for k in bar:
            time_s = k / config.fps
            if moved is not None and k == config.bump[2]:
                renderer.move_cameras(moved)
            lit = scenario.active(k)
            points, mid, normals = _frame_positions(renderer, scenario, k, time_s)
            if config.blank:  # the rig without the markers (static masks are made of it)
                lit, points, mid = lit[:0], points[:, :0], mid[:0]
                normals = None if normals is None else normals[:0]
            max_sub = max(max_sub, len(points))
            if scenario.bodies is not None:  # object mode: the tiles the camera sends
                frames, truth = renderer.render_object(
                    k, points, normals, scenario.bodies.hidden(time_s, centres))
                images = [f.to_image() for f in frames]
            elif art is None:
                images, truth = renderer.render_grayscale(k, points, normals)
            else:
                images, truth, blob_truth = art.render(k, points, normals, lit)
            n_bytes += sum(f.result() for f in pending)  # at most one frame set in flight
            pending = [pool.submit(_write_png, folder / name / f"{k:06d}.png", img, png_opts)
                       for name, img in zip(names, images, strict=True)]
            saturated += sum(int(np.count_nonzero(img == sensor.max_dn)) for img in images)
            for i, m in enumerate(lit):
                x, y, z = mid[i]
                marker_rows.append([k, _fmt(time_s, 9), scenario.marker_names[m], _fmt(x), _fmt(y),
                                    _fmt(z)])
            for c, name in enumerate(names):
                for i, m in enumerate(lit):
                    marker = scenario.marker_names[m]
                    u, v = truth.uv_px[c, i]
                    blob_rows.append([k, name, marker, _fmt(u), _fmt(v),
                                      int(truth.visible[c, i]), _fmt(truth.peak_dn[c, i], 2)])
                    if art is not None:
                        blob_rows[-1] += ["led", _fmt(blob_truth.hidden_fraction[c, i], 4),
                                          int(blob_truth.saturated[i])]
            if art is not None:
                for c, kind, led, u, v, peak in blob_truth.others:
                    w, h = renderer.sizes_px[c]
                    seen = -0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5 and (
                        peak >= sensor.visible_min_peak_dn)
                    blob_rows.append([k, names[c], scenario.marker_names[led] if led >= 0 else "",
                                      _fmt(u), _fmt(v), int(seen), _fmt(peak, 2), kind,
                                      _fmt(0.0, 4), 0])
            vis = truth.visible
            peaks.append(truth.peak_dn[vis])
            sigmas.append(truth.sigma_px[vis])
            min_cams.append(int(vis.sum(axis=0).min(initial=len(names))))
            if scenario.bodies is not None:
                body_rows += scenario.bodies.truth_rows(k, time_s, vis)
            if scenario.kind == "wing":
                z_mm, pose = scenario.wing_state(time_s)
                theta, phi, psi = np.rad2deg(pose.euler_rad)
                wing_rows.append([k, _fmt(time_s, 9), *(_fmt(v) for v in z_mm),
                                  _fmt(theta, 9), _fmt(phi, 9), _fmt(psi, 9),
                                  *(_fmt(v) for v in pose.r_BC_mm)])
        n_bytes += sum(f.result() for f in pending)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    bar.close()
    rig.save(folder / "calibration.toml")
    files = ["calibration.toml", "truth_markers.csv", "truth_blobs.csv"]
    if moved is not None:
        moved.save(folder / "bumped.toml")
        files.insert(1, "bumped.toml")
    if scenario.layout is not None:
        scenario.layout.save(folder / "scene.toml")
        files.insert(1, "scene.toml")
    if scenario.bodies is not None:
        for s in scenario.bodies.sets:
            s.save(folder / "bodies" / f"{s.name}.toml")
        _write_csv(folder / "truth_bodies.csv", TRUTH_COLUMNS, body_rows)
        files += ["truth_bodies.csv", "bodies/"]
    _write_csv(folder / "truth_markers.csv",
               ["frame", "time_s", "marker", "x_mm", "y_mm", "z_mm"], marker_rows)
    _write_csv(folder / "truth_blobs.csv",
               ["frame", "camera", "marker", "u_px", "v_px", "visible", "peak_dn"]
               + ([] if art is None else ["kind", "hidden_fraction", "saturated"]), blob_rows)
    if art is not None:
        _write_csv(folder / "truth_hot_pixels.csv", ["camera", "u_px", "v_px", "dark_dn"],
                   [[names[c], int(col), int(row), _fmt(dn, 2)]
                    for c, (rows, cols, dns) in enumerate(renderer.hot_pixels)
                    for row, col, dn in zip(rows, cols, dns, strict=True)])
        files.append("truth_hot_pixels.csv")
    if wing_rows:
        n_st = scenario.layout.n_stations
        _write_csv(folder / "truth_wing.csv",
                   ["frame", "time_s", *(f"z{i}_mm" for i in range(1, n_st + 1)),
                    "theta_deg", "phi_deg", "psi_deg", "r_x_mm", "r_y_mm", "r_z_mm"],
                   wing_rows)
        files.append("truth_wing.csv")
    peaks = np.concatenate(peaks) if peaks else np.zeros(0)
    sigmas = np.concatenate(sigmas) if sigmas else np.zeros(0)

    def stat(a, f):
        return float(f(a)) if len(a) else float("nan")

    figures = {
        "peak_dn": (stat(peaks, np.min), stat(peaks, np.median), stat(peaks, np.max)),
        "sigma_px": (stat(sigmas, np.min), stat(sigmas, np.max)),
        "min_cameras_per_marker": int(min(min_cams)),
        "saturated_pixels": int(saturated),
        "max_substeps": int(max_sub),
    }
    meta = {
        "dataset": {
            "created_by": "irtrack-synth",
            "scenario": config.scenario,
            "frames": int(n_total),
            "fps": float(config.fps),
            "seed": int(config.seed),
            "cameras": list(names),
            "resolution": [int(v) for v in config.resolution],
            "noise_scale": float(config.noise_scale),
            "markers": list(scenario.marker_names),
            "frame_files": "<camera>/<frame:06d>.png",
            "time": "time_s = frame / fps, the middle of the exposure",
            "motion_blur": f"<= {SUBSTEP_PX} px between exposure sub-steps, at most"
                           f" {MAX_SUBSTEPS}",
            "files": files,
        },
        "sensor": sensor.to_dict(),
        "figures": {k: list(v) if isinstance(v, tuple) else v for k, v in figures.items()},
    }
    if scenario.kind == "wand":
        meta["dataset"]["wand_offsets_mm"] = [float(v) for v in config.wand_offsets_mm]
        meta["dataset"]["wand_frames"] = [0, int(config.n_frames)]
        meta["dataset"]["ground_frames"] = [int(config.n_frames), int(n_total)]
        meta["dataset"]["scene"] = (
            "scene.toml holds the ground square that defines the world frame (its nominal"
            " coordinates are world coordinates); frames [wand_frames) show only the wand,"
            " frames [ground_frames) only the ground square (LEDs facing the cameras)")
    elif scenario.kind == "bodies":
        meta["dataset"]["bodies"] = [s.name for s in scenario.bodies.sets]
        meta["dataset"]["scene"] = ("no scene.toml: bodies/<body>.toml hold the bodies' marker"
                                    " sets (synthetic_data.bodies)")
    else:
        meta["dataset"]["scene"] = "scene.toml holds the 27-LED wing layout in F_B"
    if config.scenario == "morph":
        meta["dataset"]["morph"] = MORPH_DESCRIPTION
    if art is not None:
        meta["optics"] = {"profile": config.optics_name, **config.optics.to_dict()}
    if config.blank:
        meta["dataset"]["blank"] = "no marker is drawn: the rig's static scene alone"
    if config.bump is not None:  # calibration.toml: the rig before `frame`; bumped.toml: from it
        meta["dataset"]["bump"] = dict(zip(("camera", "degrees", "frame"), config.bump,
                                           strict=True), axis_camera_frame=list(BUMP_AXIS))
    atomic_write(folder / "dataset.toml", lambda tmp: tmp.write_bytes(
        tomli_w.dumps(meta).encode()), "dataset file", backup=False)
    return {
        "scenario": config.scenario,
        "n_frames": int(n_total),
        "camera_names": tuple(names),
        "resolution": tuple(int(v) for v in config.resolution),
        "n_markers": len(scenario.marker_names),
        "n_png": len(names) * int(n_total),
        "bytes_written": n_bytes,
        "noise_scale": float(config.noise_scale),
        "ghost_ratio": float(sensor.ghost_ratio),
        "seed": int(config.seed),
        **figures,
    }
