"""irtrack-serve: irtrack's tracking as a NatNet server (the protocol of OptiTrack Motive).

    irtrack-serve --frames DIR --calibration CAL.toml --scene SCENE.toml [--repeat]
    irtrack-serve --frames DIR --bodies SETS/ [--calibration CAL.toml]   rigid bodies
    irtrack-serve --rig cameras.toml --calibration CAL.toml --scene SCENE.toml   (live cameras)
    irtrack-serve --rig cameras.toml --calibration CAL.toml --bodies SETS/   (live, rigid bodies)
    irtrack-serve --plant [--servo-port 1512]      the simulated wing as hardware in the loop

Streams NatNet 3.1 on 127.0.0.1 by default (--address, --command-port 1510, --data-port
1511; --multicast for a multicast group): a marker set named after the scene (its markers
in scene order, metres, NaN where unknown), labeled markers with ids, the unlabeled points
and the wing box as a rigid body (F_B); with --bodies, one rigid body per marker set
(irtrack.links.natnet.bodies) instead. Frame numbers are the dataset's own. Runs until
Ctrl-C or SIGTERM (or --duration-s), then prints its summary and exits 0; stopped before it
serves, it prints one line and exits 130 / 143. Bad input (a usage error, a bad value, an
address or port it cannot bind) prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import ipaddress
import logging
import math
import sys
import threading
import time
from functools import partial
from pathlib import Path

from irtrack.cli.plumbing import OneLineParser, fail, run_command
from irtrack.records.errors import ConfigError, FrameError, IrtrackError

PROG = "irtrack-serve"
MAX_WATCHDOG_S = 60.0  # the servos held longer than this on a lost link are not safe
# the options of each source (argparse dests) and their defaults: the other source refuses them
DATASET_OPTIONS = {"frames": None, "rig": None, "calibration": None, "scene": None, "repeat": False,
                   "fps": None, "body_frame_fit": "rigid"}
PLANT_OPTIONS = {"plant_params": None, "servo_port": 1512, "watchdog_s": 0.25, "seed": 0}


def build_parser() -> argparse.ArgumentParser:
    from irtrack.links.natnet.server import DEFAULT_MULTICAST_GROUP

    p = OneLineParser(
        prog=PROG, description="Stream irtrack's tracking over NatNet (Motive's protocol):"
        " a recorded dataset tracked at its frame rate, or the simulated wing as hardware in"
        " the loop, driven by servo commands over UDP.")
    src = p.add_argument_group("source: a recorded dataset")
    src.add_argument("--frames", type=Path, help="dataset folder <dir>/<camera>/<frame>.png")
    src.add_argument("--rig", type=Path, help="live cameras instead of --frames: rig file"
                     " cameras.toml (irtrack-cameras)")
    src.add_argument("--calibration", type=Path, help="rig calibration TOML (anipose layout)")
    src.add_argument("--scene", type=Path, help="marker layout scene.toml (names the F_B"
                     " markers; the marker set is named after it)")
    src.add_argument("--bodies", type=Path, metavar="DIR", help="folder of marker sets"
                     " (NAME.toml): stream those rigid bodies instead of a scene (--calibration"
                     " then defaults to the --frames folder's calibration.toml)")
    src.add_argument("--repeat", action="store_true", help="loop the dataset until stopped")
    src.add_argument("--fps", type=float, default=None,
                     help="frame rate [Hz] (default: the dataset's dataset.toml, else 250)")
    src.add_argument("--body-frame-fit", choices=("rigid", "triad"), default=None,
                     help="markers the wing box (F_B) is fitted to, as irtrack-track's"
                     " (default rigid)")
    hil = p.add_argument_group("source: the simulated wing, hardware in the loop")
    hil.add_argument("--plant", action="store_true",
                     help="simulate the wing, its servos and cameras in real time, track them"
                     " and apply the servo commands received on --servo-port")
    hil.add_argument("--servo-port", type=int, default=None,
                     help="UDP port of the servo commands (docs/servo_link.md; default 1512)")
    hil.add_argument("--watchdog-s", type=float, default=None,
                     help="no valid command for this long: the servos go to neutral (default"
                     " 0.25 s; the last command is held until then)")
    hil.add_argument("--plant-params", type=Path, metavar="TOML",
                     help="plant parameters (plant.toml layout; default the built-in plant)")
    hil.add_argument("--seed", type=int, default=None, help="camera noise seed (default 0)")
    net = p.add_argument_group("network")
    net.add_argument("--address", default="127.0.0.1",
                     help="local address to serve on (default 127.0.0.1: this machine only;"
                     " 0.0.0.0 or the rig network's address for other machines)")
    net.add_argument("--command-port", type=int, default=1510, help="NatNet command port")
    net.add_argument("--data-port", type=int, default=1511, help="NatNet data port")
    net.add_argument("--multicast", nargs="?", const=DEFAULT_MULTICAST_GROUP, default=None,
                     metavar="GROUP", help="stream data to a multicast group (the bare flag:"
                     f" {DEFAULT_MULTICAST_GROUP}) instead of unicast to each client")
    p.add_argument("--duration-s", type=float, default=None,
                   help="stop after this many seconds (default: run until Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="no start and summary lines")
    return p


_fail = partial(fail, PROG)


def _check(args) -> None:
    from irtrack.io.framesource import MAX_FPS

    for name in ("command_port", "data_port", "servo_port"):
        port = getattr(args, name)
        if port is not None and not 0 <= port <= 65535:
            raise ConfigError(f"--{name.replace('_', '-')} {port}: expected a port 0..65535")
    if args.duration_s is not None and not (math.isfinite(args.duration_s)
                                            and args.duration_s > 0):
        raise ConfigError(f"--duration-s {args.duration_s}: expected a finite number > 0 s (or"
                          " drop it to serve until Ctrl-C)")
    if args.fps is not None and not (math.isfinite(args.fps) and 0 < args.fps <= MAX_FPS):
        raise ConfigError(f"--fps {args.fps}: expected a frame rate > 0 and <= {MAX_FPS:g} Hz,"
                          " e.g. --fps 250")
    if args.watchdog_s is not None and not (math.isfinite(args.watchdog_s)
                                            and 0 < args.watchdog_s <= MAX_WATCHDOG_S):
        raise ConfigError(f"--watchdog-s {args.watchdog_s}: expected > 0 s and <="
                          f" {MAX_WATCHDOG_S:g} s")
    if args.seed is not None and not 0 <= args.seed < 2**63:
        raise ConfigError(f"--seed {args.seed}: expected an integer >= 0")
    if args.multicast is not None:
        check_multicast_group(args.multicast, "--multicast")


def check_multicast_group(group: str, option: str) -> None:
    """ConfigError unless `group` is an IPv4 multicast address (224.0.0.0 - 239.255.255.255)."""
    try:
        ok = ipaddress.ip_address(group).version == 4 and ipaddress.ip_address(group).is_multicast
    except ValueError:
        ok = False
    if not ok:
        raise ConfigError(f"{option} {group!r}: expected an IPv4 multicast group (224.0.0.0 to"
                          " 239.255.255.255), e.g. 239.255.42.99")


def _until(deadline: float | None):
    """A predicate: has --duration-s passed?"""
    return lambda: deadline is not None and time.monotonic() >= deadline


def serve_dataset(args) -> int:
    from irtrack.cameras.live import LiveSource
    from irtrack.cli.track import check_cameras
    from irtrack.io.framesource import FrameSource, dataset_fps
    from irtrack.links.natnet.model import StreamModel
    from irtrack.links.natnet.replay import DatasetReplay
    from irtrack.links.natnet.server import NatNetServer
    from irtrack.pipeline.tracker import TrackerConfig
    from irtrack.records.markers import MarkerLayout
    from irtrack.records.rig import Rig

    if args.rig is not None and args.repeat:
        raise ConfigError("--repeat replays a recorded dataset; live cameras (--rig) stream"
                          " until stopped")
    source = FrameSource(args.frames) if args.rig is None else LiveSource(args.rig)
    rig = Rig.load(args.calibration)
    layout = None if args.bodies else MarkerLayout.load(args.scene)
    names = check_cameras(rig, source)
    if len(names) < 2:
        raise FrameError(f"only {len(names)} camera ({names}) of the calibration has frames;"
                         " triangulation needs >= 2")
    fps = args.fps or (source.rig.frame_rate_hz if args.rig else dataset_fps(args.frames)) or 250.0
    what = (f"live cameras of {args.rig}" if args.rig else f"{len(source)} frames of"
            f" {args.frames}")
    if args.bodies:
        from irtrack.cli.track_bodies import load_checked_sets
        from irtrack.links.natnet.bodies import bodies_model

        sets = load_checked_sets(args.bodies)
        model = bodies_model(sets)
    else:
        sets, model = None, StreamModel.from_layout(layout, args.body_frame_fit)
    replay = DatasetReplay(source, rig.subset(names), layout, fps,
                           TrackerConfig(body_frame_fit=args.body_frame_fit), repeat=args.repeat,
                           bodies=sets)
    stopped = _until(None if args.duration_s is None else time.monotonic() + args.duration_s)
    with contextlib.ExitStack() as opened, NatNetServer(
            model, args.address, args.command_port, args.data_port, args.multicast) as server:
        if args.rig:  # the cameras opened (and closed however the block ends)
            opened.enter_context(source)
        if not args.quiet:
            print(f"{PROG}: NatNet 3.1 on {args.address} (command {server.command_port}, data"
                  f" {server.data_port}, {_mode(args)}): {what}"
                  f" at {fps:g} Hz{', repeated' if args.repeat else ''}; Ctrl-C stops",
                  flush=True)
        try:
            for frame in replay:
                server.send(frame)
                if stopped():
                    break
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the normal end of a server
            pass
        st = replay.stats
        if not args.quiet:
            print(f"{PROG}: streamed {st.frames} frames ({st.tracked} tracked, {st.passes}"
                  f" whole passes, {st.late_frames} later than {fps:g} Hz) to"
                  f" {len(server.clients)} client(s)", flush=True)
    return 0


def _mode(args) -> str:
    return f"multicast {args.multicast}" if args.multicast else "unicast"


def serve_plant(args) -> int:
    from irtrack.closedloop.realtime.hil import HilPlant
    from irtrack.links.natnet.server import NatNetServer
    from irtrack.links.servo_link import UdpServoListener
    from synthetic_data.plant import PlantParams

    params = PlantParams.from_toml(args.plant_params) if args.plant_params else None
    hil = HilPlant(params, watchdog_s=args.watchdog_s, seed=args.seed)
    stop = threading.Event()
    with NatNetServer(hil.model, args.address, args.command_port, args.data_port,
                      args.multicast) as server:
        listener = UdpServoListener(hil.receiver, args.address, args.servo_port)
        thread = threading.Thread(target=listener.serve, args=(hil.deliver, stop),
                                  name="servo-link", daemon=True)
        thread.start()
        if not args.quiet:
            print(f"{PROG}: hardware in the loop, in real time: the simulated wing at"
                  f" {hil.fps:g} FPS as NatNet 3.1 on {args.address} (command"
                  f" {server.command_port}, data {server.data_port}, {_mode(args)}); servo"
                  f" commands on udp://{args.address}:{listener.port} (docs/servo_link.md),"
                  f" watchdog {args.watchdog_s:g} s; Ctrl-C stops", flush=True)
        try:
            hil.run(server, stop, args.duration_s)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the normal end of a server
            pass
        finally:
            stop.set()
            thread.join(timeout=1.0)
            listener.close()
        if not args.quiet:
            st, rx = hil.stats, hil.receiver.stats
            print(f"{PROG}: streamed {st.frames} frames ({st.skipped_frames} skipped behind"
                  f" {hil.fps:g} FPS, longest wait after exposure {1e3 * st.max_lag_s:.1f} ms),"
                  f" vision z error vs the plant {st.vision_rms_mm:.4f} mm RMS; servo lines:"
                  f" {rx.received} received, {rx.accepted} applied, {rx.rejected} rejected"
                  f" ({rx.stale} stale, {rx.corrupt} corrupt), {rx.lost} lost,"
                  f" watchdog {rx.watchdog_trips}x", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"{PROG}: %(message)s"))
    log = logging.getLogger("irtrack")
    level = log.level
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:  # a Ctrl-C before serving (once serving, the summary is printed)
        return run_command(PROG, lambda: _main(argv), " before serving")
    finally:
        log.removeHandler(handler)
        log.setLevel(level)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or the one-line usage error of OneLineParser
        return int(exc.code or 0)
    dataset = [k for k in ("frames", "rig", "calibration", "scene", "bodies") if getattr(args, k)]
    try:
        _check(args)
        other = _given(args, DATASET_OPTIONS if args.plant else PLANT_OPTIONS)
        if args.plant and other:
            return _fail(f"--plant simulates its own cameras; drop {', '.join(other)}")
        if other:
            return _fail(f"{', '.join(other)} appl{'ies' if len(other) == 1 else 'y'} to --plant"
                         " (the simulated wing), not to a recorded dataset; drop"
                         f" {'it' if len(other) == 1 else 'them'} or serve --plant")
        for options in (DATASET_OPTIONS, PLANT_OPTIONS):
            for dest, default in options.items():
                if getattr(args, dest) is None:
                    setattr(args, dest, default)
        if args.plant:
            return serve_plant(args)
        if not dataset:
            return _fail("nothing to serve: give --frames DIR --calibration CAL --scene SCENE,"
                         f" or --plant (see {PROG} --help)")
        if args.bodies:
            if args.scene:
                return _fail("--scene and --bodies: serve the wing or the bodies (give one)")
            if args.body_frame_fit != "rigid":
                return _fail("--body-frame-fit applies to the wing (--scene), not to --bodies")
            if args.frames and not args.calibration:
                args.calibration = args.frames / "calibration.toml"
        if args.frames and args.rig:
            return _fail("give --frames DIR or --rig cameras.toml, not both")
        need = ("calibration",) if args.bodies else ("calibration", "scene")
        missing = [f"--{k}" for k in need if not getattr(args, k)]
        if not (args.frames or args.rig):
            missing.insert(0, "--frames")
        if missing:
            return _fail(f"a dataset needs {' and '.join(missing)} too")
        return serve_dataset(args)
    except IrtrackError as exc:
        return _fail(str(exc))
    except OSError as exc:  # an address or port that cannot be bound, an unreadable input
        return _fail(_os_error(exc, args))


def _given(args, options: dict) -> list[str]:
    """The flags of `options` the user typed (their parsed value is not None / False)."""
    return [f"--{dest.replace('_', '-')}" for dest in options
            if getattr(args, dest) not in (None, False)]


def _os_error(exc: OSError, args) -> str:
    """One line for an OSError: which address or file, and what to do."""
    if exc.filename:
        return (f"cannot read {exc.filename}: {exc.strerror or exc}; check the path and its"
                " permissions")
    ports = f"ports {args.command_port}, {args.data_port}" + (
        f", {args.servo_port}" if args.plant else "")
    return (f"cannot serve on {args.address} ({ports}"
            + (f", multicast {args.multicast}" if args.multicast else "")
            + f"): {exc.strerror or exc}; give an address of this machine and free ports"
            " (0 = any free port)")


if __name__ == "__main__":
    sys.exit(main())
