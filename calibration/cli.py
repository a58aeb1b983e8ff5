"""`irtrack-calibrate`: wand (or single-LED) calibration of a camera rig.

    irtrack-calibrate --demo --json summary.json -o calibration.toml
    irtrack-calibrate --detections blobs.csv --initial rig.toml -o calibration.toml
    irtrack-calibrate --frames wand_dir --focal-px auto --image-size 2048x2048
    irtrack-calibrate --detections led.csv --no-wand --focal-px auto --image-size 752x480

Bad input prints one line `irtrack-calibrate: error: ...` and exits 2.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from irtrack.cli.plumbing import OneLineParser, fail, loading, run_command
from irtrack.io.files import Outputs, json_writer
from irtrack.records.errors import IrtrackError
from irtrack.records.file_safety import backup_path, check_output

with loading("irtrack-calibrate"):  # seconds of imports: Ctrl-C meanwhile is one line too
    import numpy as np

    from calibration.calibrate import CalibrationOptions, calibrate, result_with_state
    from calibration.cli_checks import check_csv_inputs, check_numbers, check_pixels
    from calibration.initialise import estimate_focal_px, guess_cameras
    from calibration.live_rig import sightings_from_blobs
    from calibration.model import check_model
    from calibration.rating import RATINGS
    from calibration.report import format_table, summarise
    from calibration.sightings import Sightings, parse_wand, read_sightings_csv
    from calibration.world import (
        WorldTransform,
        ground_square_transform,
        triad_transform,
        triangulate_markers,
    )
    from irtrack.records.detections import FLAG_EDGE, FLAG_MERGED
    from irtrack.records.rig import Rig

PROG = "irtrack-calibrate"
SCALE_TOLERANCE = 0.02  # wand scale against another scale of the rig
log = logging.getLogger(PROG)


class _Usage(IrtrackError):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description="Calibrate a camera rig from a waved"
                                " wand (or a single LED) and report its quality.")
    src = p.add_argument_group("input (one of)")
    src.add_argument("--frames", metavar="DIR", help="wand frames, one folder per camera"
                     " (<DIR>/<camera>/<frame>.png); blobs found by irtrack.detect")
    src.add_argument("--rig", metavar="RIG", help="live cameras (cameras.toml): wand until every"
                     " camera's image is covered (feedback per camera) or --max-frames sets;"
                     " the sightings are saved beside the calibration (<output>.sightings.csv)")
    src.add_argument("--detections", metavar="CSV", help="2-D sightings: frame,camera,u_px,"
                     "v_px[,point] (point = wand LED index; without it the rows are blobs)")
    src.add_argument("--target", metavar="CSV", help="calibrate against a surveyed object:"
                     " rows point,x_mm,y_mm,z_mm; --detections then holds its sightings with"
                     " point = target point id (any number of frames; cameras need share none)")
    src.add_argument("--refine-target", action="store_true", help="also refine the target"
                     " points, each held to its survey with --target-sigma-mm")
    src.add_argument("--target-sigma-mm", type=float, default=0.1,
                     help="survey sigma of the target points [mm] (default 0.1)")
    src.add_argument("--demo", action="store_true", help="synthesise a wand recording with"
                     " the default rig, calibrate it from a perturbed guess, compare with truth")
    wand = p.add_argument_group("wand")
    wand.add_argument("--wand", default="0,166,500", metavar="MM,MM,MM",
                      help="LED offsets along the wand [mm] (default 0,166,500)")
    wand.add_argument("--no-wand", action="store_true",
                      help="one LED per frame: self-calibration, the scale is arbitrary")
    wand.add_argument("--wand-sigma-mm", type=float, default=None,
                      help="expected sigma of the wand length and middle LED [mm] (default"
                      " 0.02; the demo's synthetic wand is exact: 0.002)")
    intr = p.add_argument_group("initial intrinsics (one of)")
    intr.add_argument("--initial", metavar="CAL.toml", help="initial calibration (anipose"
                      " layout): intrinsics, and poses if it has them")
    intr.add_argument("--focal-px", metavar="F|auto", help="focal length guess [px], or auto"
                      " to find it from the data (needs --image-size)")
    intr.add_argument("--image-size", metavar="WxH", help="image size [px], e.g. 752x480")
    intr.add_argument("--initial-poses", choices=("auto", "yes", "no"), default="auto",
                      help="start from --initial's poses: auto keeps them if they reproject"
                      " better than the essential-matrix start-up (default auto)")
    model = p.add_argument_group("model (default: chosen per camera from the data)")
    model.add_argument("--model", metavar="auto|LIST", default="auto",
                       help="intrinsics every camera frees, e.g. f,k1,cx,cy,k2 (pp = cx,cy;"
                       " p1,p2 tangential); auto (default) starts from f,k1 and frees the"
                       " principal point, k2 and p1,p2 per camera where the data pins them")
    model.add_argument("--fit-principal-point", action="store_true",
                       help="always free the principal point")
    model.add_argument("--fit-k2", action="store_true", help="always free radial k2")
    model.add_argument("--no-k1", action="store_true", help="keep radial k1 fixed")
    model.add_argument("--fix-focal", action="store_true", help="keep focal lengths fixed")
    model.add_argument("--noise-px", type=float, metavar="PX", help="the detector's centroid"
                       " noise, RMS of the 2-D error [px] (default: measured from"
                       " neighbouring residuals)")
    model.add_argument("--outlier-px", type=float, help="final outlier threshold [px]"
                       " (default: 4.5 robust sigmas, >= 0.25 px)")
    model.add_argument("--min-shared", type=int, default=30,
                       help="fewest shared sightings linking two cameras (default 30)")
    model.add_argument("--max-frames", type=int, help="use at most N frames (evenly spaced)")
    world = p.add_argument_group("world frame (default: the first camera's frame)")
    world.add_argument("--ground", metavar="CSV", help="sightings of the ground square,"
                       " point 0 = origin, 1 = on +x, 2 = on +y")
    world.add_argument("--ground-arms-mm", metavar="X,Y", help="arm lengths of the ground"
                       " square [mm]: also fixes the scale of a --no-wand calibration")
    world.add_argument("--scene", metavar="scene.toml", help="marker layout whose wing-box"
                       " triad defines the world (with --triad)")
    world.add_argument("--triad", metavar="CSV", help="sightings of the scene's"
                       " body_frame_markers, point = index in body_frame_markers")
    out = p.add_argument_group("output")
    out.add_argument("-o", "--output", default="calibration.toml", help="calibration TOML"
                     " (anipose layout); an existing file is kept as <name>.bak")
    out.add_argument("--json", metavar="FILE", help="summary JSON")
    out.add_argument("--demo-frames", type=int, default=2000,
                     help="--demo: wand frames simulated (default 2000)")
    out.add_argument("--demo-cameras", type=int, default=5,
                     help="--demo: cameras of the simulated rig (default 5)")
    out.add_argument("--demo-noise-px", type=float, default=0.03,
                     help="centroid noise, RMS of the 2-D error [px] (default 0.03)")
    out.add_argument("--seed", type=int, default=0,
                     help="--demo: seed of the simulated wand motion and noise (default 0)")
    out.add_argument("--no-progress", action="store_true", help="no progress bar")
    out.add_argument("-q", "--quiet", action="store_true", help="no table")
    return p


def _model(args) -> tuple[str, ...] | None:
    """--model: None for auto, else the validated names (pp = cx,cy)."""
    text = args.model.strip().lower()
    if text == "auto":
        return None
    if args.fit_principal_point or args.fit_k2 or args.no_k1 or args.fix_focal:
        raise _Usage("give either --model LIST or the --fit-principal-point / --fit-k2 /"
                     " --no-k1 / --fix-focal flags, not both")
    names = []
    for n in (v.strip() for v in text.split(",")):
        names += ["cx", "cy"] if n == "pp" else [n]
    try:
        return check_model(names, f"--model {args.model}")
    except IrtrackError as exc:
        raise _Usage(str(exc)) from None


def _wand_sigma(args) -> float:
    if args.wand_sigma_mm is None:
        if args.demo:
            from calibration.demo import WAND_SIGMA_MM

            return WAND_SIGMA_MM
        return 0.02
    if not (np.isfinite(args.wand_sigma_mm) and args.wand_sigma_mm > 0):
        raise _Usage(f"--wand-sigma-mm {args.wand_sigma_mm}: must be > 0 mm, e.g. 0.02")
    return float(args.wand_sigma_mm)


def _noise(value: float | None) -> float | None:
    if value is not None and not (np.isfinite(value) and value > 0):
        raise _Usage(f"--noise-px {value}: the centroid noise must be > 0 px, e.g. 0.03")
    return value


def _image_size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise _Usage(f"--image-size {text!r}: expected WxH in pixels, e.g. 752x480") from None
    if w <= 0 or h <= 0:
        raise _Usage(f"--image-size {text!r}: width and height must be > 0")
    return w, h


def _sightings_from_frames(folder: str, offsets) -> tuple[Sightings, tuple[int, int]]:
    from irtrack.io.framesource import FrameSource, detect_folder

    source = FrameSource(folder)
    blobs: dict[int, dict[str, np.ndarray]] = {}
    size = None
    suspect = 0
    for frame, det in detect_folder(source):
        # blobs clipped at the border or merged have biased centroids: drop them, so
        # their camera's frame no longer shows the whole wand and is rejected
        bad = (det.flags & (FLAG_EDGE | FLAG_MERGED)) != 0
        suspect += int(bad.sum())
        blobs.setdefault(frame, {})[det.camera] = det.uv_px[~bad]
    if source.frames:
        image = source.read(source.frames[0], source.cameras[0])
        size = (image.shape[1], image.shape[0])
    return sightings_from_blobs(blobs, source.cameras, offsets, suspect), size


def _sightings_from_live(args, offsets) -> tuple[Sightings, tuple[int, int]]:
    """The live rig's wand sightings (coverage feedback on stderr); its detections saved as
    <output>.sightings.csv (a --detections input)."""
    from calibration.live_rig import sightings_from_rig
    from irtrack.io.framesource import write_detections_csv

    sightings, size, kept, coverage = sightings_from_rig(
        args.rig, offsets, args.max_frames or 3000, quiet=args.quiet)
    write_detections_csv(Path(f"{args.output}.sightings.csv"), kept)
    args.rig_coverage = coverage
    return sightings, size


def _initial_cameras(args, sightings: Sightings, size):
    names = list(sightings.camera_names)
    if args.initial:
        rig = Rig.load(args.initial)
        missing = [n for n in names if n not in rig.names]
        if missing:
            raise _Usage(f"--initial {args.initial} has no camera(s) {', '.join(missing)}"
                         f" (it has {', '.join(rig.names)}); camera names must match the data")
        return [rig[n] for n in names]
    if args.focal_px is None:
        raise _Usage("no initial intrinsics: give --initial CAL.toml, or --focal-px F|auto"
                     " with --image-size WxH")
    size = _image_size(args.image_size) or size
    if size is None:
        raise _Usage("--focal-px needs --image-size WxH (e.g. --image-size 2048x2048)")
    if args.focal_px == "auto":
        if not args.quiet:
            print(f"{PROG}: finding the focal length from the data ...", file=sys.stderr)
        f = estimate_focal_px(sightings, size, min_shared=args.min_shared)
        if not args.quiet:
            print(f"{PROG}: focal length estimate {f:.1f} px", file=sys.stderr)
    else:
        try:
            f = float(args.focal_px)
        except ValueError:
            raise _Usage(f"--focal-px {args.focal_px!r}: expected a number of pixels or"
                         " 'auto'") from None
        if not np.isfinite(f) or f <= 0:
            raise _Usage(f"--focal-px {args.focal_px!r}: must be > 0")
    return guess_cameras(names, size, f)


def _world_transform(args, state, offsets) -> WorldTransform | None:
    if args.ground:
        ground = read_sightings_csv(args.ground)
        if ground.n_points != 3:
            raise _Usage(f"--ground {args.ground}: expected points 0, 1, 2 (origin, +x, +y),"
                         f" found {ground.n_points} labels")
        ground = _reorder(ground, state.names, args.ground)
        arms = None
        if args.ground_arms_mm:
            try:
                arms = tuple(float(v) for v in args.ground_arms_mm.split(","))
            except ValueError:
                arms = ()
            if len(arms) != 2 or not min(arms) > 0:
                raise _Usage(f"--ground-arms-mm {args.ground_arms_mm!r}: expected X,Y > 0"
                             " in mm, e.g. 400,300")
        return ground_square_transform(triangulate_markers(state, ground), arms,
                                       fix_scale=offsets is None and arms is not None)
    if args.scene or args.triad:
        if not (args.scene and args.triad):
            raise _Usage("the wing-box world frame needs both --scene scene.toml and"
                         " --triad CSV")
        from irtrack.records.markers import MarkerLayout

        layout = MarkerLayout.load(args.scene)
        triad = _reorder(read_sightings_csv(args.triad), state.names, args.triad)
        return triad_transform(layout, triangulate_markers(state, triad))
    return None


def _wand_scale_checks(args, initial, state, offsets) -> list[str]:
    """Advice when the wand's length disagrees with another scale of the same rig: the
    initial calibration's poses, or the ground square's arms (--ground-arms-mm)."""
    if offsets is None:
        return []
    length = float(offsets[-1] - offsets[0])
    out = []
    centers = np.stack([c.center_world_mm for c in initial])
    spread = np.linalg.norm(centers - centers.mean(0), axis=1)
    if args.initial and np.all(spread > 1e-6 * max(spread.max(), 1.0)):
        from calibration.demo import similarity

        s = similarity(centers, state.centers)[0]  # calibrated = s x initial
        if abs(s - 1.0) > SCALE_TOLERANCE:
            out.append(f"the wand's length disagrees with --initial's scale: with those poses"
                       f" the wand measures {length / s:.1f} mm, --wand says {length:.1f} mm;"
                       " check --wand (or the initial calibration's units)")
    if args.ground and args.ground_arms_mm:
        ground = _reorder(read_sightings_csv(args.ground), state.names, args.ground)
        p = triangulate_markers(state, ground)
        measured = 0.5 * (np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[0]))
        given = 0.5 * sum(float(v) for v in args.ground_arms_mm.split(","))
        if abs(measured / given - 1.0) > SCALE_TOLERANCE:
            out.append(f"the wand's length disagrees with the ground square: its arms measure"
                       f" {measured:.1f} mm on average, --ground-arms-mm says {given:.1f};"
                       f" the wand would be {length * given / measured:.1f} mm: check --wand")
    return out


def _reorder(s: Sightings, names, where: str) -> Sightings:
    """Sightings with cameras in `names` order (NaN for cameras the file lacks)."""
    unknown = [n for n in s.camera_names if n not in names]
    if unknown:
        raise _Usage(f"{where}: unknown camera(s) {', '.join(unknown)}; the rig has"
                     f" {', '.join(names)}")
    uv = np.full((len(names),) + s.uv_px.shape[1:], np.nan)
    for i, n in enumerate(s.camera_names):
        uv[list(names).index(n)] = s.uv_px[i]
    return Sightings(tuple(names), uv, s.frame_ids)


def run(args) -> dict:
    t0 = time.perf_counter()
    inputs = [bool(args.frames), bool(args.rig), bool(args.detections), bool(args.demo)]
    if sum(inputs) != 1:
        raise _Usage("give exactly one input: --frames DIR, --rig RIG, --detections CSV or"
                     " --demo")
    check_numbers(args)
    check_csv_inputs(args)
    offsets = None if args.no_wand else parse_wand(args.wand)
    sources = [args.frames, args.rig, args.detections, args.initial, args.ground, args.triad,
               args.scene, args.target]
    sources = [s for s in sources if s]
    check_output(args.output, "calibration", sources)
    if args.json:
        check_output(args.json, "summary", sources + [args.output])
    if args.rig:
        check_output(f"{args.output}.sightings.csv", "sightings CSV", sources)
    options = CalibrationOptions(
        model=_model(args), fit_focal=not args.fix_focal,
        fit_principal_point=args.fit_principal_point, fit_k1=not args.no_k1,
        fit_k2=args.fit_k2, noise_px=_noise(args.noise_px),
        wand_sigma_mm=_wand_sigma(args),
        outlier_px=args.outlier_px, min_shared=args.min_shared,
        use_initial_poses=args.initial_poses, progress=not args.no_progress)
    demo = None
    size = None
    if args.target:
        return _run_target(args, options, sources, t0)
    if args.demo:
        from calibration.demo import make_demo

        if offsets is None:
            raise _Usage("--demo records a wand; drop --no-wand")
        demo = make_demo(args.demo_cameras, args.demo_frames, args.demo_noise_px, args.seed,
                         tuple(offsets))
        sightings = demo.sightings
        initial = demo.initial_cameras
    else:
        if args.frames:
            sightings, size = _sightings_from_frames(args.frames, offsets)
        elif args.rig:
            sightings, size = _sightings_from_live(args, offsets)
        else:
            sightings = read_sightings_csv(args.detections, offsets)
            check_pixels(sightings, f"--detections {args.detections}")
        if args.max_frames and sightings.n_frames > args.max_frames:
            keep = np.linspace(0, sightings.n_frames - 1, args.max_frames).astype(int)
            sightings = sightings.subset_frames(keep)
        initial = _initial_cameras(args, sightings, size)
    result = calibrate(sightings, initial, options)
    state = result.state
    scale_checks = _wand_scale_checks(args, initial, state, offsets)
    world = None
    if demo is not None:
        world = ground_square_transform(triangulate_markers(state, demo.ground))
    else:
        world = _world_transform(args, state, offsets)
    if world is not None:
        state = world.apply(state)
        result = result_with_state(result, state, world)
    world_name = world.name if world is not None else (
        "initial calibration's world" if result.start == "initial poses"
        else f"camera '{state.names[result.gauge_camera]}'")
    summary = summarise(result, sightings)
    summary["world_frame"] = world_name
    summary["rig_coverage"] = getattr(args, "rig_coverage", None)
    if scale_checks:
        summary["advice"] = scale_checks + summary["advice"]
        summary["rating"] = RATINGS[max(RATINGS.index(summary["rating"]), 3)]
        summary["rating_basis"] += ", the wand disagrees with another scale"
    if demo is not None:
        from calibration.demo import compare_with_truth

        summary.update(compare_with_truth(state.cameras, demo.truth))
        summary["injected_noise_px"] = demo.noise_px
    return _write(args, summary, state, sources, t0)


def _write(args, summary: dict, state, sources, t0: float) -> dict:
    """Save the calibration TOML (and the JSON), print the table."""
    summary["wall_time_s"] = time.perf_counter() - t0
    rig = Rig(tuple(state.cameras), {
        "calibrated_by": PROG, "world_frame": summary["world_frame"],
        "units": summary["units"],
        "reprojection_rms_px": summary["reprojection_rms_px"],
        "reprojection_mean_px": summary["reprojection_mean_px"],
        "outliers_rejected": summary["outliers_rejected"],
        "rating": summary["rating"],
        **({"mean_3d_error_mm": summary["mean_3d_error_mm"]}
           if summary["mean_3d_error_mm"] is not None else {}),
    })
    output = Path(args.output)
    summary["output"] = str(output)
    if output.exists():  # the name commit will keep the old file under
        summary["output_backup"] = str(backup_path(output))
    with Outputs(sources) as out:  # both files, or neither
        out.write(output, rig.writer(), "calibration")
        if args.json:
            out.write(args.json, json_writer(summary), "summary")
    backup = out.backups.get(output)
    if not args.quiet:
        print(format_table(summary))
        print(f"wrote {args.output}" + (f" (previous file kept as {backup})" if backup else "")
              + (f" and {args.json}" if args.json else "")
              + f" in {summary['wall_time_s']:.1f} s")
    return summary


def _run_target(args, options: CalibrationOptions, sources, t0: float) -> dict:
    """--target: each camera resected and refined against the surveyed object."""
    from calibration.target import calibrate_target, read_target_csv

    if not args.detections:
        raise _Usage("--target needs --detections CSV with the target's sightings"
                     " (point = target point id)")
    if args.ground or args.scene or args.triad:
        raise _Usage("--target defines the world frame; drop --ground / --scene / --triad")
    if not (np.isfinite(args.target_sigma_mm) and args.target_sigma_mm > 0):
        raise _Usage(f"--target-sigma-mm {args.target_sigma_mm}: must be > 0 mm, e.g. 0.1")
    target = read_target_csv(args.target)
    sightings = read_sightings_csv(args.detections, None, target.ids)
    initial, size, focal = None, None, None
    if args.initial:
        initial = _initial_cameras(args, sightings, None)
    else:
        if args.focal_px is None:
            raise _Usage("no initial intrinsics: give --initial CAL.toml, or --focal-px F|auto"
                         " with --image-size WxH")
        size = _image_size(args.image_size)
        if size is None:
            raise _Usage("--focal-px needs --image-size WxH (e.g. --image-size 1920x1080)")
        if args.focal_px != "auto":
            focal = _initial_cameras(args, sightings, size)[0].focal_px
    result = calibrate_target(sightings, target, initial, size, focal, options,
                              args.refine_target, args.target_sigma_mm)
    summary = summarise(result, sightings)
    summary["world_frame"] = "surveyed target"
    return _write(args, summary, result.state, sources, t0)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format=f"{PROG}: %(message)s")
    # Ctrl-C or SIGTERM: outputs are written last, whole
    return run_command(PROG, lambda: _checked(args), "; nothing was written")


def _checked(args) -> int:
    """run(args) -> 0; a refused input -> its one line and 2."""
    try:
        run(args)
    except IrtrackError as exc:
        return fail(PROG, str(exc))
    except OSError as exc:  # an input that cannot be read (outputs raise OutputError)
        return fail(PROG, f"cannot read {exc.filename or 'an input'}: {exc.strerror or exc};"
                    " check the path and its permissions")
    return 0


if __name__ == "__main__":
    sys.exit(main())

