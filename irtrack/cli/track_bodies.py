"""irtrack-track --bodies DIR: rigid bodies found and tracked among the unlabeled points.

    irtrack-track --frames DIR --calibration CAL.toml --bodies SETS/ --poses poses.csv
                  [--c3d markers.c3d] [--json summary.json] [--rrd out.rrd]
    irtrack-track --rig cameras.toml | --nodes PORT --calibration CAL.toml --bodies SETS/ ...

Every frame set's unlabeled 3-D points (irtrack.bodies.points), the bodies of SETS/*.toml
among them (irtrack.bodies.track), written by irtrack.bodies.outputs. The frame sets come
from a dataset folder, live cameras or camera nodes, as irtrack-track's (its `source` and
`opened`); live runs add the per-camera frames and drops to the JSON.
"""

from __future__ import annotations

import sys
import warnings

from irtrack.io.files import Outputs, json_writer
from irtrack.records.errors import CalibrationError, ConfigError, FrameError, SceneError

PROG = "irtrack-track"
SCENE_OUTPUTS = ("out", "wing", "detections_out")


def check_options(args) -> None:
    """Refuse the options that the wing's tracking alone takes (ConfigError)."""
    if args.scene is not None:
        raise ConfigError("--scene and --bodies: track the wing and the bodies in two runs"
                          " (give one of them)")
    given = [f"--{k.replace('_', '-')}" for k in SCENE_OUTPUTS if getattr(args, k) is not None]
    if given or args.baseline_frames is not None:
        raise ConfigError(f"{' '.join(given) or '--baseline-frames'} with --bodies: the body"
                          " tracker writes --poses, --c3d, --json and --rrd")
    if args.body_frame_fit != "rigid":
        raise ConfigError("--body-frame-fit applies to the wing (--scene), not to --bodies")
    if not any((args.poses, args.c3d, args.json, args.rrd)):
        raise ConfigError("no output: give --poses poses.csv (and/or --c3d, --json, --rrd)")


def load_checked_sets(folder):
    """The sets of `folder`; SceneError for a symmetric one, a warning per similar pair."""
    from irtrack.bodies.uniqueness import check_sets
    from irtrack.records.marker_set import load_sets

    sets = load_sets(folder)
    for report in check_sets(sets):
        if report.refused:
            raise SceneError(f"{folder}: {report.lines()[0]}")
        for line in report.similar:
            warnings.warn(f"{report.name} {line}", stacklevel=2)
    return sets


def track_bodies(args, fps: float, check_outputs, check_cameras, source_of, opened) -> int:
    """The bodies run of irtrack-track; fps [Hz], irtrack-track's output and camera checks,
    its frame source (source_of(args)) and opened(source) (a context) given by it."""
    from tqdm import tqdm

    from irtrack.bodies.outputs import (
        bodies_summary,
        log_bodies,
        write_bodies_c3d,
        write_poses_csv,
    )
    from irtrack.bodies.points import PointFinder
    from irtrack.bodies.track import BodyTracker
    from irtrack.records.rig import Rig

    check_options(args)
    inputs = [args.calibration, *sorted(args.bodies.glob("*.toml"))] if args.bodies.is_dir() \
        else [args.calibration]
    inputs += [args.rig] if args.rig else []
    check_outputs(args, inputs)
    source = source_of(args)
    rig = Rig.load(args.calibration)
    sets = load_checked_sets(args.bodies)
    names = check_cameras(rig, source)
    if len(names) < 2:
        raise FrameError(f"only {len(names)} camera ({names}) of the calibration has frames;"
                         " triangulation needs >= 2")
    rig = rig.subset(names)
    finder, tracker = PointFinder(rig), BodyTracker(sets)
    results = []
    with opened(source) as source:
        source.check_sizes({c.name: c.size_px for c in rig}, f"calibration {args.calibration}")
        total = args.frames_max if args.frames is None else len(source.frames)
        bar = tqdm(source, desc=PROG, unit="set", leave=False, total=total,
                   disable=args.quiet or not sys.stderr.isatty())
        for frame, images in bar:
            images = {k: v for k, v in images.items() if k in names}
            result = tracker.process(finder.find(images).points_world_mm, frame / fps)
            results.append(_renumber(result, frame))
            if args.frames_max is not None and len(results) >= args.frames_max:
                break
        bar.close()
        live = source.report() if args.frames is None else None
    tracked = sum(b.valid for r in results for b in r.bodies)
    if not tracked:
        raise CalibrationError(
            f"no body of {args.bodies} was found in any of the {len(results)} frame sets with"
            f" calibration {args.calibration}: the sets or the calibration do not describe"
            " these frames (check the marker sets' coordinates [mm], or recalibrate)")
    extra = {"cameras": names, "fps": fps,
             "unreadable_frames": [str(p) for p in source.unreadable]}
    if live is not None:  # per camera: frames, drops, rate
        extra.update(rig_file=str(args.rig) if args.rig else None, live_cameras=live,
                     drops={c: r["drops"] for c, r in live.items()})
    doc = bodies_summary(results, extra)
    with Outputs(inputs) as out:  # all or nothing
        if args.poses:
            write_poses_csv(args.poses, results, out)
        if args.c3d:
            write_bodies_c3d(args.c3d, results, tracker.sets, fps, out)
        if args.json:
            out.write(args.json, json_writer(doc), "--json")
        if args.rrd:
            _record(args.rrd, rig, results, log_bodies)
    if not args.quiet:
        per = ", ".join(f"{n} {v['tracked']}/{len(results)}" for n, v in doc["bodies"].items())
        print(f"{PROG}: {len(results)} frame sets, {len(names)} cameras, bodies tracked {per};"
              f" tracker p50 {doc['tracker_ms_p50']:.2f} ms p99 {doc['tracker_ms_p99']:.2f} ms")
    return 0


def _renumber(result, frame: int):
    from dataclasses import replace

    return replace(result, frame=int(frame))


def _record(path, rig, results, log_bodies) -> None:
    from irtrack.io.recording import Recorder

    recorder = Recorder(path)
    try:
        recorder.log_rig(rig)
        trails: dict = {}
        for r in results:
            recorder.set_frame(r.frame, r.time_s)
            log_bodies(recorder, r, trails)
        recorder.close()
    except BaseException:
        recorder.abort()
        raise
