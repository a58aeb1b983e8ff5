"""irtrack-run --sensor natnet: the loop closed on a NatNet stream, commands out on a servo
link, in real time.

    irtrack-run --sensor natnet --natnet-server 127.0.0.1:1510 --servo-link udp://127.0.0.1:1512
    irtrack-run --sensor natnet --servo-link sim          (the hardware-in-the-loop plant in
                                                           this process, for tests)

`add_arguments` adds the options to irtrack-run's parser; `run` is what irtrack-run does
with them. The run is real time (the wall clock), so two runs differ by the timing of the
host and the network; the summary and the JSON say so.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from irtrack.records.errors import ConfigError

NEUTRAL = np.zeros(12)


def add_arguments(parser) -> None:
    g = parser.add_argument_group("--sensor natnet: measurements from a NatNet stream, in"
                                  " real time")
    g.add_argument("--natnet-server", default="127.0.0.1:1510", metavar="HOST:PORT",
                   help="the NatNet server's command port (Motive or irtrack-serve; default"
                   " 127.0.0.1:1510)")
    g.add_argument("--natnet-data-port", type=int, default=None,
                   help="its data port (default the command port + 1)")
    g.add_argument("--natnet-local-address", default=None, metavar="ADDRESS",
                   help="this host's address on the rig network (default 127.0.0.1 for a"
                   " local server, else any)")
    g.add_argument("--natnet-multicast", nargs="?", const="239.255.42.99", default=None,
                   metavar="GROUP", help="read the data from a multicast group (the bare flag:"
                   " 239.255.42.99) instead of unicast")
    g.add_argument("--natnet-scene", type=Path, default=None, metavar="SCENE.toml",
                   help="marker names, F_B markers and stations (default the SmartX wing)")
    g.add_argument("--natnet-body-frame", choices=("markers", "rigid-body"), default="markers",
                   help="F_B fitted to the scene's F_B markers (default), or the streamed"
                   " rigid body 'wing_box' (irtrack-serve streams F_B so)")
    g.add_argument("--natnet-baseline-s", type=float, default=0.0, metavar="S",
                   help="before the run, hold every servo at neutral for S s and make the mean"
                   " shape over its second half the reference of z (default 0: the scene's"
                   " nominal shape)")
    g.add_argument("--servo-link", default=None, metavar="URL",
                   help="where the servo commands go (docs/servo_link.md):"
                   " udp://HOST:PORT, serial://DEVICE?baud=B, or sim (the hardware-in-the-loop"
                   " plant in this process, serving NatNet on --natnet-server)")


def run(args, params, scenario, body=None) -> int:
    """One real-time run (`body`: this module's, or run_cameras'); returns the exit status
    (2 on bad input, 130 on Ctrl-C, 143 on SIGTERM: the servos are sent neutral and nothing
    is written)."""
    from irtrack.cli.plumbing import interrupt_status, interrupt_word

    try:
        return (body or _run)(args, params, scenario)
    except KeyboardInterrupt as exc:
        print(f"irtrack-run: {interrupt_word(exc)}; the servos were sent neutral, no output"
              " was written", file=sys.stderr)
        return interrupt_status(exc)


def refuse_offline_flags(args, what: str) -> None:
    """ConfigError naming the first option of an offline run (plots, FF comparison, seeds,
    rendered frames) given to a real-time run; what: the run, for the message."""
    refused = [flag for flag, on in (
        ("--plots", args.plots is not None), ("--compare-ff", args.compare_ff),
        ("--seeds", (args.seeds or 1) > 1), ("--frames", args.frames not in (None, "auto")),
    ) if on]
    if refused:
        raise ConfigError(f"{refused[0]} does not apply to {what}; drop it")


def _run(args, params, scenario) -> int:
    from contextlib import ExitStack

    from irtrack.closedloop.experiments.factories import CONTROLLER_LABELS
    from irtrack.closedloop.realtime.loop import capture_baseline
    from irtrack.closedloop.realtime.natnet_sensor import NatNetSensor, parse_server
    from irtrack.io.files import write_json
    from irtrack.links.servo_link import open_servo_link, parse_link
    from irtrack.records.file_safety import check_output
    from irtrack.records.markers import MarkerLayout

    refuse_offline_flags(args, "--sensor natnet (one real-time run on a stream)")
    if not (np.isfinite(args.natnet_baseline_s) and 0 <= args.natnet_baseline_s <= 600):
        raise ConfigError(f"--natnet-baseline-s {args.natnet_baseline_s}: expected 0 to 600 s")
    port = args.natnet_data_port
    if port is not None and not 0 <= port <= 65535:
        raise ConfigError(f"--natnet-data-port {port}: expected a port 0..65535 (or drop it:"
                          " the command port + 1)")
    if args.natnet_multicast is not None:
        from irtrack.cli.serve import check_multicast_group

        check_multicast_group(args.natnet_multicast, "--natnet-multicast")
    if args.servo_link is None:
        raise ConfigError("--sensor natnet sends its commands on a servo link: give"
                          " --servo-link udp://HOST:PORT, serial://DEVICE?baud=B or sim")
    inputs = [p for p in (args.plant, args.scenario, args.natnet_scene) if p]
    if args.json:
        check_output(args.json, "--json", inputs)
    kind, _ = parse_link(args.servo_link)
    host, port = parse_server(args.natnet_server)
    layout = MarkerLayout.load(args.natnet_scene) if args.natnet_scene else None
    ident, ctrl, extra, disturbance = controller_for(scenario, params)
    with ExitStack() as stack:
        if kind == "sim":
            from irtrack.closedloop.realtime.hil import InProcessHil

            hil = stack.enter_context(InProcessHil(params, host, port, args.natnet_data_port,
                                                   scenario.seed))
            link = hil.link()
        else:
            link = stack.enter_context(open_servo_link(args.servo_link))
        stack.callback(link.send, NEUTRAL)  # also on Ctrl-C or an error
        sensor = stack.enter_context(NatNetSensor(
            args.natnet_server, layout, args.natnet_body_frame,
            data_port=args.natnet_data_port, local_address=args.natnet_local_address,
            multicast_group=args.natnet_multicast))
        sensor.start()
        print(f"{CONTROLLER_LABELS[scenario.controller]}")
        print(f"sensor natnet: {args.natnet_server} ({sensor.marker_set!r},"
              f" {sensor.frame_rate_hz:.0f} frames/s), servo link {args.servo_link}; real time"
              f" on this host's clock: {scenario.total_s:.1f} s, not repeatable run to run",
              flush=True)
        baseline = {"source": "scene", "frames": 0, "seconds": 0.0}
        if args.natnet_baseline_s > 0:
            n = capture_baseline(sensor, link, args.natnet_baseline_s)
            baseline = {"source": "captured at neutral", "frames": n,
                        "seconds": args.natnet_baseline_s}
            print(f"baseline: servos at neutral for {args.natnet_baseline_s:g} s, the mean shape"
                  f" of {n} frames is z's reference", flush=True)
        fig, result, wall = close_loop(sensor, link, ctrl, scenario, extra, disturbance)
        doc = _summary(fig, result, sensor, link, args, wall)
        doc["baseline"] = baseline
        doc["identification"] = dict(ident.as_dict(), note="through the measurement model,"
                                     " not over NatNet")
    _print(scenario, fig, doc)
    if args.json:
        write_json(args.json, doc, "--json", inputs)
    return 0


def controller_for(scenario, params):
    """(identification, controller, extra stations, disturbance or None) of a real-time run.
    Identified through the measurement model: a real-time identification sweep through the
    stream or the cameras is not built yet (a real rig would identify through them)."""
    from dataclasses import replace

    from irtrack.closedloop.experiments.cases import identification_for
    from irtrack.closedloop.experiments.factories import CONTROLLERS
    from irtrack.closedloop.sim.loop import NEIGHBOURS, Disturbance

    ident = identification_for(replace(scenario, sensor="model"), params)
    ctrl = CONTROLLERS[scenario.controller](params, ident, scenario.seed)
    extra = NEIGHBOURS if getattr(ctrl, "n_extra", 0) else ()
    disturbance = (Disturbance(t_on_s=scenario.disturbance_on_s,
                               t_off_s=scenario.disturbance_off_s)
                   if scenario.disturbed else None)
    return ident, ctrl, extra, disturbance


def close_loop(sensor, link, ctrl, scenario, extra, disturbance):
    """run_realtime for the scenario's length: (figures, LoopResult, wall time [s])."""
    from irtrack.closedloop.experiments.cases import figures, reference_fn
    from irtrack.closedloop.realtime.loop import RealtimeConfig, run_realtime

    t0 = time.perf_counter()
    result = run_realtime(sensor, link, ctrl, reference_fn(scenario),
                          RealtimeConfig(scenario.total_s, extra_stations=extra), disturbance)
    wall = time.perf_counter() - t0
    return figures(scenario, result, getattr(ctrl, "n_held", 0)), result, wall


def _summary(fig, result, sensor, link, args, wall_s: float) -> dict:
    lat_ms = 1e3 * result.frame_processing_s
    return realtime_doc(fig, result, link, args, wall_s, "natnet", {
        "server": args.natnet_server,
        "marker_set": sensor.marker_set,
        "body_frame": args.natnet_body_frame,
        "frames_received": sensor.stats.frames,
        "frame_rate_hz": sensor.frame_rate_hz,
        "frame_number_gaps": sensor.stats.frame_number_gaps,
        "clock_hz": sensor.clock_hz,
        "server_latency_ms_p50": float(np.percentile(lat_ms, 50)) if lat_ms.size else None,
        "server_latency_ms_p99": float(np.percentile(lat_ms, 99)) if lat_ms.size else None,
        **age_at_control(result),
        "errors": sensor.stats.errors,
    }, sensor.device_values.get("servo_link"))


def realtime_doc(fig, result, link, args, wall_s: float, sensor: str, section: dict,
                 far_end: dict | None) -> dict:
    """The summary of a real-time run (--sensor natnet or cameras): the loop's figures,
    the sensor's own section (under its name), the servo link (far_end: the receiving
    end's counters, None if unknown) and the timing."""
    doc = fig.as_dict()
    doc.update({
        "sensor": sensor,
        "real_time": True,
        "fresh_sample_share": float(np.mean(result.fresh)),
        sensor: section,
        "link": {"url": args.servo_link, "sent": link.stats.sent,
                 "send_errors": link.stats.send_errors, "bytes_sent": link.stats.bytes_sent,
                 "far_end": far_end},
        "timing": dict(result.timing, wall_s=wall_s),
    })
    return doc


def age_at_control(result) -> dict:
    """Mean and max age [ms] of the measurement each fresh control step used (None: none)."""
    age_ms = 1e3 * result.age_s[result.fresh]
    return {"age_at_control_ms_mean": float(np.mean(age_ms)) if age_ms.size else None,
            "age_at_control_ms_max": float(np.max(age_ms)) if age_ms.size else None}


def _print(scenario, fig, doc) -> None:
    n = doc["natnet"]
    print_head(scenario, fig, doc)
    print(f"  NatNet frames received            {n['frames_received']} ({n['frame_rate_hz']:.1f}"
          f" /s, {n['frame_number_gaps']} gaps)")
    if n["server_latency_ms_p50"] is not None:
        print(f"  server latency P50 / P99          {n['server_latency_ms_p50']:.2f} /"
              f" {n['server_latency_ms_p99']:.2f} ms")
        print_age(n)
    print_tail(doc)


def print_head(scenario, fig, doc) -> None:
    """A real-time run's first summary lines: the loop's figures, the fresh-sample share."""
    print(f"W_b {fig.W_b_mm:.3f} mm   L_b {fig.L_b_mm:.3f} mm (ideal"
          f" {2 * np.sqrt(2) * scenario.amplitude_mm:.3f})   RMS {fig.rms_mm:.3f} mm")
    print(f"  fresh samples at the {doc['timing']['link_rate_hz']:g} Hz ticks"
          f"  {100 * doc['fresh_sample_share']:.1f} %")


def print_age(section: dict) -> None:
    print(f"  measurement age at control        mean {section['age_at_control_ms_mean']:.2f} ms,"
          f" max {section['age_at_control_ms_max']:.2f} ms")


def print_tail(doc) -> None:
    """A real-time run's last summary lines: the servo link (and its far end), late ticks."""
    link = doc["link"]
    far = link["far_end"]
    print(f"  servo lines sent                  {link['sent']} ({link['send_errors']} refused)"
          + (f"; far end: {far.get('accepted', 0):.0f} applied, {far.get('lost', 0):.0f} lost,"
             f" {far.get('stale', 0):.0f} stale, watchdog {far.get('watchdog_trips', 0):.0f}x"
             if far else ""))
    print(f"  late ticks                        {doc['timing']['late_ticks']}")
