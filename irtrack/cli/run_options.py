"""irtrack-run's options: which apply to which mode and sensor, and their values checked.

Every option either takes effect or is refused: ``check_options(args, given)`` raises
OptionError naming the first option that does not apply to the chosen mode (``--table``,
``--identification``, ``--why-literal`` or a single run) or sensor, and why; ``given`` is the
set of options the user typed (argparse dests). Numbers are checked here too (finite, in
range), so that a bad value is one line and exit status 2, never a traceback or a hang.
"""

from __future__ import annotations

import math

from irtrack.cli.run_inputs import check_inputs
from irtrack.closedloop.experiments.scenario import LINK_NYQUIST_RAD_S, MAX_AMPLITUDE_MM, MAX_RUN_S
from irtrack.records.errors import ConfigError


class OptionError(ConfigError):
    """An option that cannot apply (or a value out of range): the message names it."""


MAX_PROCESSES = 256  # worker processes; more only exhausts the machine
MAX_SEED = 2**32 - 1  # numpy's SeedSequence takes more, but a larger seed is a typo
VISION_ONLY = ("render", "calibration", "latency_model", "dark_camera", "cache_dir")
RECORDING = ("rrd", "spawn", "serve_web")
SINGLE_VISION = (*RECORDING, "host_priority")  # vision, one run at a time in this process
NATNET_ONLY = ("natnet_server", "natnet_data_port", "natnet_local_address", "natnet_multicast",
               "natnet_scene", "natnet_body_frame", "natnet_baseline_s", "servo_link")
CAMERAS_ONLY = ("rig", "scene")
CAMERAS_HONOUR = (*CAMERAS_ONLY, "servo_link", "calibration", "host_priority")
MODES = ("table", "identification", "why_literal", "faults")

# the options each mode honours, besides the sensor's own (VISION_ONLY / NATNET_ONLY)
HONOURED = {
    "table": {"json", "plots", "omega", "controller", "amplitude_mm", "duration_s", "seed",
              "seeds", "sensor", "plant", "scenario", "processes", "frames"},
    "identification": {"json", "seed", "sensor", "plant", "duration_s", "frames"},
    "why_literal": {"json", "omega", "seed", "sensor", "plant"},
    "faults": {"json", "controller", "omega", "amplitude_mm", "disturbance", "seed", "sensor",
               "plant", "processes", "frames"},
    "single": {"json", "plots", "controller", "omega", "amplitude_mm", "disturbance",
               "duration_s", "seed", "seeds", "sensor", "frames", "compare_ff", "plant",
               "scenario", "processes", "host_rate_hz", "rls_on", "kd_form", "fault"},
}
WHY = {
    "disturbance": "the grid runs every cell with and without the disturbance",
    "compare_ff": "the grid always runs FF beside the other controllers",
    "controller": "this mode runs its own controllers",
    "omega": "this mode sweeps its own input",
    "scenario": "a scenario describes a tracking run",
    "plots": "this mode writes no figures",
    "duration_s": "this mode has its own run lengths",
    "processes": "only --table and --seeds N > 1 run in parallel",
    "rrd": "a recording is of one run", "spawn": "a recording is of one run",
    "serve_web": "a recording is of one run",
    "host_priority": "its span is timed in a single vision run (the workers' spans run at"
                     " real-time priority where the system allows it)",
    "fault": "--fault is for a single run (the campaign runs its own faults)",
    "shape": "the spanwise shapes are references of --whole-wing",
}


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def mode_of(args) -> str:
    """'table', 'identification', 'why_literal' or 'single'; two modes at once are refused."""
    chosen = [m for m in MODES if getattr(args, m) not in (None, False)]  # '' is chosen too
    if len(chosen) > 1:
        raise OptionError(f"{_flag(chosen[0])} and {_flag(chosen[1])} are separate runs;"
                          " give one of them")
    return chosen[0] if chosen else "single"


def check_options(args, given: set[str]) -> str:
    """Refuse what cannot apply and values out of range; returns the mode."""
    mode = mode_of(args)
    honoured = set(HONOURED[mode]) | set(MODES)
    if args.sensor == "vision":
        honoured |= set(VISION_ONLY) | (set(SINGLE_VISION) if mode == "single" else set())
    if args.sensor == "natnet":
        honoured |= set(NATNET_ONLY)
    if args.sensor == "cameras":
        honoured |= set(CAMERAS_HONOUR)
    for dest in sorted(given - honoured):
        if dest in CAMERAS_ONLY:
            raise OptionError(f"{_flag(dest)} applies to --sensor cameras only; drop it or use"
                              " --sensor cameras")
        if dest == "servo_link":
            raise OptionError("--servo-link applies to --sensor natnet or cameras; drop it or"
                              " use one of them")
        if dest in VISION_ONLY or (dest in SINGLE_VISION and mode == "single"):
            raise OptionError(f"{_flag(dest)} applies to --sensor vision (the cameras), not"
                              f" --sensor {args.sensor}; drop it or use --sensor vision")
        if dest in NATNET_ONLY:
            raise OptionError(f"{_flag(dest)} applies to --sensor natnet only; drop it or use"
                              " --sensor natnet")
        where = {"single": "a single run"}.get(mode, _flag(mode))
        reason = WHY.get(dest, "it has no effect there")
        raise OptionError(f"{_flag(dest)} does not apply to {where}: {reason}; drop it")
    if "processes" in given and mode == "single" and (args.seeds or 1) <= 1:
        raise OptionError("--processes applies to --table and --seeds N > 1; drop it")
    if mode == "single" and (args.seeds or 1) > 1 and given & set(RECORDING):
        raise OptionError("--rrd/--spawn/--serve-web record one run: drop them or use"
                          " --seeds 1")
    _check_literal_options(args, given)
    _check_faults(args, mode)
    _check_numbers(args)
    check_inputs(args, given)
    return mode


LITERAL_ONLY = ("host_rate_hz", "rls_on", "kd_form")


def _check_faults(args, mode: str) -> None:
    """--fault SPEC: a single run; camera faults need --sensor vision, host, link and
    measurement faults take vision or model. --faults all|NAMES: the campaign, vision only."""
    from irtrack.closedloop.experiments.fault_campaign import campaign_faults
    from irtrack.closedloop.sim.faults import CAMERA, parse_faults

    if args.fault:
        faults = parse_faults(args.fault)
        if args.sensor not in ("vision", "model"):
            raise OptionError(f"--fault applies to --sensor vision or model (simulated faults),"
                              f" not --sensor {args.sensor}; drop it")
        camera = [f.spec for f in faults if f.kind.where == CAMERA]
        if camera and args.sensor != "vision":
            raise OptionError(f"--fault {camera[0]!r} happens in the cameras: it applies to"
                              " --sensor vision; drop it or use --sensor vision")
    if mode == "faults":
        if not all(n.strip() for n in args.faults.split(",")):
            raise OptionError(f"--faults {args.faults!r}: expected all or comma-separated fault"
                              " names, e.g. --faults camera-bumped,led-dead")
        if args.sensor != "vision":
            raise OptionError(f"--faults runs the campaign with vision in the loop, not"
                              f" --sensor {args.sensor}; drop --sensor")
        if args.faults != "all":
            from irtrack.closedloop.experiments.scenario import Scenario

            campaign_faults(Scenario(), [n.strip() for n in args.faults.split(",")])


def _check_literal_options(args, given: set[str]) -> None:
    """--host-rate-hz, --rls-on and --kd-form are options of the literal law on the model."""
    chosen = [d for d in LITERAL_ONLY if d in given]
    if not chosen:
        return
    if args.controller != "imndi-paper":
        raise OptionError(f"{_flag(chosen[0])} applies to --controller imndi-paper (the literal"
                          " eq. 23); drop it or use --controller imndi-paper")
    if args.sensor != "model":
        raise OptionError(f"{_flag(chosen[0])} runs with --sensor model only; drop it or use "
                          "--sensor model")
    if "rls_on" in given and "host_rate_hz" not in given:
        raise OptionError("--rls-on applies with --host-rate-hz (the host's steps between link"
                          " samples); give --host-rate-hz HZ or drop it")
    hz = args.host_rate_hz
    if hz is not None and not (math.isfinite(hz) and 60.0 <= hz <= 10000.0):
        raise OptionError(f"--host-rate-hz {hz!r}: expected 60 (the link rate) to 10000 Hz")


def _positive(name: str, value, upper: float | None = None, why: str = "") -> None:
    if value is None:
        return
    if not (math.isfinite(value) and value > 0) or (upper is not None and value > upper):
        bound = f" and <= {upper:g}{why}" if upper is not None else ""
        raise OptionError(f"{name} {value!r}: expected a finite number > 0{bound}")


def _check_numbers(args) -> None:
    _positive("--omega", args.omega, LINK_NYQUIST_RAD_S, " rad/s (the 60 Hz link's Nyquist rate)")
    _positive("--amplitude-mm", args.amplitude_mm, MAX_AMPLITUDE_MM,
              " mm (the trailing edge moves a few mm)")
    _positive("--duration-s", args.duration_s, MAX_RUN_S, " s")
    if args.seed is not None and not 0 <= args.seed <= MAX_SEED:
        raise OptionError(f"--seed {args.seed}: expected an integer 0 to {MAX_SEED}")
    if args.seeds is not None and not 1 <= args.seeds <= 1000:
        raise OptionError(f"--seeds {args.seeds}: expected 1 to 1000")
    if args.processes is not None and not 1 <= args.processes <= MAX_PROCESSES:
        raise OptionError(f"--processes {args.processes}: expected 1 to {MAX_PROCESSES}")


def parse_dark_camera(text: str) -> tuple[str, float]:
    """'NAME@T' -> (NAME, T >= 0 s)."""
    name, sep, at = text.partition("@")
    try:
        t = float(at)
    except ValueError:
        t = math.nan
    if not name or not sep or not (math.isfinite(t) and t >= 0):
        raise OptionError(f"--dark-camera {text!r}: expected NAME@SECONDS with SECONDS >= 0,"
                          " e.g. cam2@5")
    return name, t
