"""irtrack-track: frames of n calibrated cameras -> labeled 3-D markers and wing shape.

    irtrack-track --frames DIR --calibration CAL.toml --scene SCENE.toml --out markers.csv
                  [--wing wing.csv] [--c3d markers.c3d] [--json summary.json] [--rrd out.rrd]
    irtrack-track --frames DIR --detections-out detections.csv     (detection only)
    irtrack-track --frames DIR --calibration CAL.toml --bodies SETS/ --poses poses.csv
                  (rigid bodies: irtrack.cli.track_bodies)
    irtrack-track --rig cameras.toml --calibration CAL.toml --scene SCENE.toml --out m.csv
                  [--frames-max N]                               (live cameras)

DIR holds <camera>/<frame>.png (irtrack-synth writes it). Bad input prints one
line and exits with status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import warnings
from functools import partial
from pathlib import Path

from irtrack.cli.plumbing import OneLineParser, fail, loading, run_command
from irtrack.io.files import Outputs, json_writer
from irtrack.records.errors import (
    CalibrationError,
    ConfigError,
    FrameError,
    IrtrackError,
    OutputError,
)
from irtrack.records.file_safety import check_output

with loading("irtrack-track"):  # numpy's import: Ctrl-C meanwhile is one line too
    import numpy as np

    from irtrack.io.framesource import MAX_FPS, dataset_fps

PROG = "irtrack-track"


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=PROG, description="Track IR LED markers in calibrated multi-camera frames:"
        " labeled 3-D trajectories, the wing shape z1..z12 and F_B's Euler angles.")
    p.add_argument("--frames", type=Path, help="dataset folder <dir>/<camera>/<frame>.png")
    p.add_argument("--rig", type=Path, help="live cameras: rig file cameras.toml (instead of"
                   " --frames; see irtrack-cameras)")
    p.add_argument("--nodes", type=int, default=None, metavar="PORT",
                   help="camera nodes: 2-D detections on this UDP port (irtrack-cameras node"
                        " --to HOST:PORT), instead of --frames")
    p.add_argument("--nodes-wait-s", type=float, default=None, metavar="S",
                   help="with --nodes: how long a frame set waits for a node's view before it"
                        " goes on without it [s] (default 1)")
    p.add_argument("--frames-max", type=int, default=None, metavar="N",
                   help="stop after N frame sets (default: all of the folder; live: until"
                        " Ctrl-C, which then writes nothing)")
    p.add_argument("--calibration", type=Path, help="rig calibration TOML (anipose layout)")
    p.add_argument("--scene", type=Path, help="marker layout scene.toml (names the F_B markers)")
    p.add_argument("--out", type=Path, help="labeled markers CSV: frame, time_s, marker, x_mm,"
                   " y_mm, z_mm, reproj_px, n_views, flags, x/y/z_std_mm")
    p.add_argument("--wing", type=Path, help="wing CSV: frame, time_s, z1_mm..z12_mm,"
                   " theta_deg, phi_deg, psi_deg (the columns of a dataset's truth_wing.csv)")
    p.add_argument("--bodies", type=Path, metavar="DIR", help="folder of marker sets"
                   " (NAME.toml, docs/marker_sets.md): track those rigid bodies instead of a"
                   " scene")
    p.add_argument("--poses", type=Path, help="with --bodies: poses CSV (frame, body, x_mm,"
                   " y_mm, z_mm, qw, qx, qy, qz, residual_mm, markers_used, ...)")
    p.add_argument("--c3d", type=Path, help="labeled trajectories as C3D")
    p.add_argument("--json", type=Path, help="summary JSON (frames, labeled_fraction,"
                   " mean_reprojection_px, latency_ms_p50, latency_ms_p99, ...; 'truth': the"
                   " error against the dataset's truth_markers.csv / truth_wing.csv when the"
                   " frames folder has them)")
    p.add_argument("--rrd", type=Path, help="Rerun recording of the run")
    p.add_argument("--detections-out", type=Path,
                   help="2-D detections CSV (frame, camera, u_px, v_px, ...); alone = detection"
                        " only, no calibration needed")
    p.add_argument("--fps", type=float, default=None,
                   help="frame rate [Hz] for time_s = frame / fps (default: the dataset's"
                        " dataset.toml, the rig file's frame_rate_hz, else 250)")
    p.add_argument("--baseline-frames", type=str, default=None, metavar="A:B",
                   help="frames A..B-1 are unmorphed: capture the z baseline from them"
                        " (default: the nominal shape in scene.toml)")
    p.add_argument("--body-frame-fit", choices=("rigid", "triad"), default="rigid",
                   help="markers F_B is fitted to: 'rigid' = wing-box triad + the fixed LEDs"
                        " (default), 'triad' = the three wing-box LEDs only")
    p.add_argument("--mask-from", type=Path, default=None, metavar="DIR",
                   help="frames of the rig without the wing: mask the static bright spots they"
                        " show (saved beside --calibration as <name>.masks.npz)")
    p.add_argument("--mask", type=Path, default=None, metavar="FILE",
                   help="reuse static masks (a .masks.npz written by --mask-from)")
    p.add_argument("--recalibrate", type=Path, default=None, metavar="OUT.toml",
                   help="continuous calibration: re-estimate a camera that moved from the tracked"
                        " markers and write the updated calibration here (--json logs why)")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    return p


_fail = partial(fail, PROG)


def _fps(args) -> float:
    """--fps, else the dataset's dataset.toml, else 250 Hz; ConfigError out of range."""
    if args.fps is None:
        if args.nodes is not None:
            return 250.0
        if args.rig is not None:
            from irtrack.cameras.rig_file import RigFile

            return RigFile.load(args.rig).frame_rate_hz
        return dataset_fps(args.frames) or 250.0
    if not (np.isfinite(args.fps) and 0 < args.fps <= MAX_FPS):
        raise ConfigError(f"--fps {args.fps:g}: expected a frame rate > 0 and <= {MAX_FPS:g} Hz,"
                          " e.g. --fps 250")
    return float(args.fps)


def _baseline_range(text: str | None, frames: list[int]) -> list[int] | None:
    if text is None:
        return None
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise ConfigError(f"--baseline-frames {text!r}: expected A:B (frame indices, B"
                          " exclusive), e.g. 0:50") from None
    chosen = [f for f in frames if a <= f < b]
    if not chosen:
        raise ConfigError(f"--baseline-frames {text}: no frames in that range; the dataset has"
                          f" frames {frames[0]}..{frames[-1]}")
    return chosen


def detect_only(source, out: Path, quiet: bool) -> int:
    from irtrack.io.framesource import DetectionRun, detect_folder, write_detections_csv

    run = DetectionRun()
    n = write_detections_csv(out, detect_folder(source, run=run))
    if not quiet:
        print(f"{PROG}: {run.n_images} images of {run.n_frames} frames, {n} blobs -> {out}"
              + (f"; {len(run.skipped)} images skipped" if run.skipped else ""))
        print(run.brightness_text())  # per camera: saturated / merged counts and advice
    return 0


def check_cameras(rig, source) -> list[str]:
    """Camera names of the frame folders that the calibration has; raise FrameError
    naming both lists when a folder has no calibration or none match."""
    folders, calibrated = list(source.cameras), rig.names
    unknown = [c for c in folders if c not in calibrated]
    if unknown or not set(folders) & set(calibrated):
        raise FrameError(
            f"camera folders {folders} of {source.path} do not match the calibration's cameras"
            f" {calibrated}" + (f" (no calibration for {unknown})" if unknown else "")
            + "; pass the calibration of this rig, or rename the folders")
    missing = [c for c in calibrated if c not in folders]
    if missing:
        warnings.warn(f"no frames for calibrated camera(s) {missing}: tracking with"
                      f" {len(folders)} cameras", stacklevel=2)
    return [c for c in calibrated if c in folders]


OUTPUT_OPTIONS = ("out", "wing", "c3d", "detections_out", "json", "rrd", "recalibrate", "poses")


def check_outputs(args, inputs) -> None:
    """Refuse, before any work, an output that is unsafe to write, one of the inputs, inside
    the frames folder, or given twice (OutputError naming the option)."""
    given = [(name, getattr(args, name, None)) for name in OUTPUT_OPTIONS]
    given = [(name, Path(path)) for name, path in given if path]
    frames = Path(args.frames).resolve() if args.frames else None
    for i, (name, path) in enumerate(given):
        option = "--" + name.replace("_", "-")
        check_output(path, option, inputs)
        if frames is not None and frames in path.resolve().parents:
            raise OutputError(f"{option} {path} lies inside the frames folder {args.frames};"
                              " write outputs elsewhere so that no frame is overwritten")
        for other, other_path in given[:i]:
            if path.resolve() == other_path.resolve():
                raise OutputError(f"{option} and --{other.replace('_', '-')} are the same file"
                                  f" {path}; give each output its own path")


def check_fit(results, calibration, scene) -> None:
    """Refuse (CalibrationError, nothing written) when no marker of the scene was reconstructed
    in any frame set: the calibration or the scene does not describe these frames. Warn when
    fewer than half the markers were."""
    measured = [float(np.mean(r.measured)) for r in results]
    share = float(np.mean(measured)) if measured else 0.0
    if share == 0.0:
        raise CalibrationError(
            f"no marker of scene {scene} was reconstructed in any of the {len(results)} frame"
            f" sets with calibration {calibration}: they do not describe these frames (another"
            " rig, cameras that moved, or another wing); recalibrate with irtrack-calibrate")
    if share < 0.5:
        warnings.warn(f"only {100 * share:.0f} % of the markers were reconstructed: check that"
                      f" {calibration} and {scene} describe these frames", stacklevel=2)


def track(args) -> int:
    from irtrack.body.bodyframe import Baseline
    from irtrack.io.export import (
        blob_flag_counts,
        summary,
        write_c3d,
        write_markers_csv,
        write_wing_csv,
    )
    from irtrack.io.framesource import write_detections_csv
    from irtrack.io.truth import truth_error
    from irtrack.pipeline.masks import masks_for_run
    from irtrack.pipeline.monitor import monitor_detections
    from irtrack.pipeline.tracker import Tracker, TrackerConfig
    from irtrack.records.markers import MarkerLayout
    from irtrack.records.rig import Rig
    from irtrack.track.recalibration import Recalibration

    inputs = [args.calibration, args.scene, args.mask, args.rig]
    check_outputs(args, inputs)
    fps = _fps(args)
    if args.frames is None and args.baseline_frames is not None:
        raise ConfigError("--baseline-frames needs a second pass over the frames: record them"
                          " first (irtrack-cameras record) and track the folder")
    source = _source(args)
    rig = Rig.load(args.calibration)
    layout = MarkerLayout.load(args.scene)
    names = check_cameras(rig, source)
    if len(names) < 2:
        raise FrameError(f"only {len(names)} camera ({names}) of the calibration has frames;"
                         " triangulation needs >= 2")
    rig = rig.subset(names)
    config = TrackerConfig(body_frame_fit=args.body_frame_fit)
    masks = masks_for_run(args.mask_from, args.mask, args.calibration,
                          {c.name: c.size_px for c in rig}, inputs)
    frames: list[int] = []

    def run(baseline=None):
        tracker = Tracker(rig, layout, config, baseline, masks)
        recal = Recalibration(rig) if args.recalibrate else None
        results = []
        frames.clear()
        for frame, images in source:
            images = {k: v for k, v in images.items() if k in names}
            results.append(tracker.process(images, frame / fps))
            frames.append(frame)
            if recal is not None:
                dets = monitor_detections(results[-1].detections,
                                          [images.get(n) for n in rig.names],
                                          tracker.config.detector)
                for change in recal.update(results[-1], dets):
                    warnings.warn(change.message, stacklevel=2)
                    tracker.recalibrated(recal.rig)
                tracker.exclude_cameras(recal.moved)
            if args.frames_max is not None and len(frames) >= args.frames_max:
                break
        return tracker, results, recal

    with _opened(source) as source:
        source.check_sizes({c.name: c.size_px for c in rig}, f"calibration {args.calibration}")
        baseline_frames = (None if args.frames is None else
                           _baseline_range(args.baseline_frames, source.frames))
        tracker, results, recal = run()
        live = source.report() if args.frames is None else None
        datagrams = source.datagrams() if args.nodes is not None else None
    if baseline_frames is not None:
        # second pass against the captured unmorphed shape
        chosen = set(baseline_frames)
        body = np.array([r.shape.points_body_mm for r in results if r.frame in chosen])
        baseline = Baseline.capture(layout, body, fit=args.body_frame_fit)
        tracker, results, recal = run(baseline)
    # frame numbers of the dataset, not the tracker's running index
    results = [_renumber(r, f) for r, f in zip(results, frames, strict=True)]
    check_fit(results, args.calibration, args.scene)
    extra = {"cameras": names, "fps": fps, "body_frame_fit": args.body_frame_fit,
             "unreadable_frames": [str(p) for p in source.unreadable],
             "blob_flag_counts": blob_flag_counts(results),
             "masked_fraction": masks and masks.fraction(),
             "calibration_changes": recal and [c.as_dict() for c in recal.changes]}
    if live is not None:  # per camera: frames, drops, rate, clock
        extra.update(rig_file=str(args.rig) if args.rig else None, live_cameras=live,
                     drops={c: r["drops"] for c, r in live.items()})
    if datagrams is not None:  # per node: datagrams lost, reordered
        extra["node_datagrams"] = datagrams
    doc = summary(results, layout, extra)
    doc["truth"] = truth_error(args.frames, results, layout) if args.frames else None
    with Outputs(inputs) as out:  # all or nothing
        if args.out:
            write_markers_csv(args.out, results, layout, out)
        if args.wing:
            write_wing_csv(args.wing, results, layout, out)
        if args.c3d:
            write_c3d(args.c3d, results, layout, fps, out)
        if args.detections_out:
            write_detections_csv(args.detections_out,
                                 [(r.frame, d) for r in results for d in r.detections], out)
        if args.json:
            out.write(args.json, json_writer(doc), "--json")
        if recal is not None:  # the input calibration when no camera moved
            out.write(args.recalibrate, recal.rig.writer(), "--recalibrate")
        if args.rrd:
            _record(args.rrd, rig, layout, results)
    if not args.quiet:
        print(f"{PROG}: {doc['frames']} frame sets, {len(names)} cameras, labeled"
              f" {doc['labeled_fraction']:.4f}, mean reprojection"
              f" {doc['mean_reprojection_px'] or float('nan'):.3f} px, latency p50"
              f" {doc['latency_ms_p50']:.2f} ms p99 {doc['latency_ms_p99']:.2f} ms")
        if doc["truth"]:
            print(f"{PROG}: against the dataset's truth: {_truth_text(doc['truth'])}")
    return 0


def _source(args):
    """The frames to track: a dataset folder (FrameSource), live cameras (LiveSource) or
    camera nodes' detections (NodeSource)."""
    if args.rig is not None:
        from irtrack.cameras.live import LiveSource

        return LiveSource(args.rig, max_sets=args.frames_max)
    if args.nodes is not None:
        from irtrack.cameras.nodes import NodeSource
        from irtrack.records.rig import Rig

        return NodeSource(args.nodes, Rig.load(args.calibration).names, _fps(args),
                          args.frames_max, max_wait_s=args.nodes_wait_s)
    from irtrack.io.framesource import FrameSource

    return FrameSource(args.frames)


@contextlib.contextmanager
def _opened(source):
    """Live cameras opened (and closed again however the block ends); a folder as it is."""
    if hasattr(source, "open"):
        with source:
            yield source
    else:
        yield source


def _truth_text(t: dict) -> str:
    def mm(key):
        return "n/a" if t.get(key) is None else f"{t[key]:.4f} mm"

    text = (f"3-D marker RMS {mm('marker_rms_mm')}, labeled correctly"
            f" {t['labeled_correctly'] or 0:.4f}")
    return text + (f", z RMS {mm('z_rms_mm')}" if "z_rms_mm" in t else "")


def _renumber(result, frame: int):
    from dataclasses import replace

    return replace(result, frame=int(frame))


def _record(path, rig, layout, results) -> None:
    """The tracked frames as a Rerun recording (removed again if anything fails)."""
    from irtrack.io.recording import Recorder

    recorder = Recorder(path)
    try:
        _log(recorder, rig, layout, results)
        recorder.close(["wing"])
    except BaseException:
        recorder.abort()
        raise


def _log(recorder, rig, layout, results) -> None:
    recorder.log_rig(rig)
    te = layout.trailing_edge_indices
    for r in results:
        recorder.set_frame(r.frame, r.time_s)
        for d in r.detections:
            recorder.log_detections(d.camera, d.uv_px, d.flags)
        recorder.log_markers(r.points_world_mm, list(layout.names), r.unlabeled_world_mm)
        bf = r.body_frame
        recorder.log_wing(r.points_world_mm[te], bf.R_world_from_body if bf else np.full((3, 3),
                          np.nan), bf.r_BC_mm if bf else np.full(3, np.nan))
    t = np.array([r.time_s for r in results])
    recorder.log_series("wing/z_mm", t, np.array([r.z_mm for r in results]),
                        [f"z{i}" for i in range(1, len(te) + 1)])


def main(argv: list[str] | None = None) -> int:
    # Ctrl-C or SIGTERM: Outputs removed what was staged
    return run_command(PROG, lambda: _main(argv), "; nothing was written")


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or the one-line usage error of OneLineParser
        return int(exc.code or 0)
    tracking = any(v is not None for v in (args.calibration, args.scene, args.out, args.wing,
                                           args.c3d, args.json, args.rrd, args.bodies,
                                           args.poses))
    if sum(x is not None for x in (args.frames, args.rig, args.nodes)) != 1:
        return _fail("give the frames to track: --frames DIR (a dataset folder), --rig"
                     " cameras.toml (live cameras) or --nodes PORT (camera nodes), one of them (see"
                     f" {PROG} --help)")
    if args.nodes is None and args.nodes_wait_s is not None:
        return _fail("--nodes-wait-s applies to --nodes only")
    if args.nodes is not None and not 0 < args.nodes < 65536:
        return _fail(f"--nodes {args.nodes}: expected a UDP port 1..65535, e.g. --nodes 9870")
    args.nodes_wait_s = 1.0 if args.nodes_wait_s is None else args.nodes_wait_s
    if not (np.isfinite(args.nodes_wait_s) and args.nodes_wait_s > 0):
        return _fail(f"--nodes-wait-s {args.nodes_wait_s:g}: expected seconds > 0")
    if args.frames_max is not None and args.frames_max < 1:
        return _fail(f"--frames-max {args.frames_max}: expected a frame-set count >= 1")
    if not tracking and args.detections_out is None:
        return _fail("nothing to do: give --calibration, --scene and --out to track, or"
                     f" --detections-out to detect only (see {PROG} --help)")
    try:
        if args.bodies is not None:
            from irtrack.cli.track_bodies import track_bodies

            if args.calibration is None:
                return _fail("--bodies needs --calibration")
            return track_bodies(args, _fps(args), check_outputs, check_cameras, _source,
                                _opened)
        if args.poses is not None:
            return _fail("--poses needs --bodies (the marker sets to track)")
        if not tracking:
            from irtrack.io.framesource import FrameSource

            if args.frames is None:
                return _fail("--detections-out alone reads a folder: give --frames DIR, or"
                             " track the rig with --calibration and --scene")
            check_outputs(args, [])
            return detect_only(FrameSource(args.frames), args.detections_out, args.quiet)
        missing = [f"--{k}" for k in ("calibration", "scene") if getattr(args, k) is None]
        if missing:
            return _fail(f"tracking needs {' and '.join(missing)} (or use --detections-out"
                         " alone to detect only)")
        if not any((args.out, args.wing, args.c3d, args.json, args.rrd, args.detections_out,
                    args.recalibrate)):
            return _fail("no output: give --out markers.csv (and/or --wing, --c3d, --json)")
        return track(args)
    except IrtrackError as exc:
        return _fail(str(exc))
    except OSError as exc:  # an input that cannot be read (outputs raise OutputError)
        return _fail(f"cannot read {exc.filename or 'an input'}: {exc.strerror or exc}; check"
                     " the path and its permissions")


if __name__ == "__main__":
    sys.exit(main())
