"""irtrack-run --sensor cameras: the loop closed on live cameras, commands out on a servo link,
in real time.

    irtrack-run --sensor cameras --rig cameras.toml --calibration CAL.toml --scene SCENE.toml \\
                --servo-link udp://192.168.1.20:1512
    irtrack-cameras rig --plant --out plant.toml      (the hardware-in-the-loop plant's
    irtrack-run --sensor cameras --rig plant.toml \\    simulated cameras: the servo link
                --calibration plant.calibration.toml \\ 'sim' drives the plant they see)
                --scene plant.scene.toml --servo-link sim

Frames from the rig's cameras -> sync -> tracker -> body frame -> controller -> servo link
(irtrack.closedloop.realtime.camera_sensor, loop.run_realtime). The summary and the JSON
are those of --sensor natnet, with the cameras' figures in place of the stream's: per
camera frames, drops and queue drops, exposure-to-shape latency, age at control; with the
plant's cameras also the vision error against the plant's true z.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from irtrack.cli import run_natnet
from irtrack.records.errors import ConfigError

NEUTRAL = np.zeros(12)


def add_arguments(parser) -> None:
    g = parser.add_argument_group("--sensor cameras: measurements from live cameras, in real"
                                  " time (also --calibration, --servo-link, --host-priority)")
    g.add_argument("--rig", type=Path, default=None, metavar="RIG.toml",
                   help="the cameras: a rig file (cameras.toml; irtrack-cameras rig --plant"
                   " writes one of the simulated plant's cameras)")
    g.add_argument("--scene", type=Path, default=None, metavar="SCENE.toml",
                   help="marker names, F_B markers and stations of the wing the cameras see"
                   " (default the SmartX wing)")


def loop(args, params, scenario) -> int:
    """One real-time run on the rig's cameras (run_natnet.run wraps it for Ctrl-C)."""
    from contextlib import ExitStack

    from irtrack.closedloop.experiments.factories import CONTROLLER_LABELS
    from irtrack.closedloop.realtime.camera_sensor import CameraSensor
    from irtrack.closedloop.realtime.plant_cameras import feed_of
    from irtrack.io.files import write_json
    from irtrack.links.servo_link import open_servo_link, parse_link
    from irtrack.records.file_safety import check_output
    from irtrack.records.markers import MarkerLayout
    from irtrack.records.rig import Rig

    run_natnet.refuse_offline_flags(args, "--sensor cameras (one real-time run on live"
                                          " cameras)")
    missing = [f for f, v in (("--rig", args.rig), ("--calibration", args.calibration),
                              ("--servo-link", args.servo_link)) if v is None]
    if missing:
        raise ConfigError(f"--sensor cameras needs {', '.join(missing)}: the rig file, its"
                          " calibration and where the servo commands go (udp://HOST:PORT,"
                          " serial://DEVICE?baud=B, or sim for the plant's cameras)")
    from irtrack.cameras.rig_file import RigFile

    rig = RigFile.load(args.rig)
    calibration = Rig.load(args.calibration)
    if args.scene:
        layout = MarkerLayout.load(args.scene)
    else:
        from synthetic_data.wing import default_layout

        layout = default_layout()
    inputs = [p for p in (args.plant, args.scenario, args.rig, args.calibration, args.scene)
              if p]
    if args.json:
        check_output(args.json, "--json", inputs)
    kind, _ = parse_link(args.servo_link)
    if kind == "sim" and not any(c.backend == "plant" and c.device == "sim"
                                 for c in rig.cameras):
        raise ConfigError(f"--servo-link sim drives the simulated plant's cameras, and"
                          f" {args.rig} has none on path 'sim'; write such a rig with"
                          " irtrack-cameras rig --plant, or give udp://HOST:PORT")
    ident, ctrl, extra, disturbance = run_natnet.controller_for(scenario, params)
    priority = "realtime" if args.host_priority == "realtime" else "normal"
    with ExitStack() as stack:
        sensor = stack.enter_context(CameraSensor(rig, calibration, layout, priority))
        sensor.start()
        feed = feed_of(sensor.live.cameras.values())
        if kind == "sim":
            link = feed.link()
        else:
            link = stack.enter_context(open_servo_link(args.servo_link))
        stack.callback(link.send, NEUTRAL)  # also on Ctrl-C or an error
        if sensor.live.priority_note:
            print(f"irtrack-run: {sensor.live.priority_note}", file=sys.stderr)
        print(f"{CONTROLLER_LABELS[scenario.controller]}")
        print(f"sensor cameras: {len(sensor.live.names)} cameras of {args.rig}"
              f" ({rig.frame_rate_hz:g} Hz, sync by {rig.sync}), servo link {args.servo_link};"
              f" real time on this host's clock: {scenario.total_s:.1f} s, not repeatable run"
              " to run", flush=True)
        n_before = len(sensor.samples)
        fig, result, wall = run_natnet.close_loop(sensor, link, ctrl, scenario, extra,
                                                  disturbance)
        doc = _summary(fig, result, sensor, link, args, wall, feed, n_before)
        doc["identification"] = dict(ident.as_dict(), note="through the measurement model,"
                                     " not through the cameras")
    _print(scenario, fig, doc)
    if args.json:
        write_json(args.json, doc, "--json", inputs)
    return 0


def _ms(values, q) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def _summary(fig, result, sensor, link, args, wall_s, feed, n_before) -> dict:
    samples = sensor.samples[n_before:]
    lat_ms = 1e3 * np.array([s.latency_s for s in samples])
    per_camera = sensor.report()
    doc = run_natnet.realtime_doc(fig, result, link, args, wall_s, "cameras", {
        "rig_file": str(args.rig),
        "calibration": str(args.calibration),
        "frame_rate_hz": sensor.frame_rate_hz,
        "frame_sets": len(samples),
        "incomplete_sets": sensor.stats.incomplete_sets,
        "drops": {c: r["drops"] for c, r in per_camera.items()},
        "per_camera": per_camera,
        "latency_ms_p50": _ms(lat_ms, 50), "latency_ms_p99": _ms(lat_ms, 99),
        **run_natnet.age_at_control(result),
        "priority_note": sensor.live.priority_note,
        "errors": sensor.stats.errors,
    }, None if feed is None else _far_end(feed))
    if feed is not None:
        doc["plant"] = {"frames_rendered": len(feed.truth), "skipped_frames": feed.skipped,
                        "vision_rms_mm": vision_error_mm(samples, feed)}
    return doc


def _far_end(feed) -> dict:
    s = feed.hil.receiver.stats
    return {"received": s.received, "accepted": s.accepted, "lost": s.lost, "stale": s.stale,
            "corrupt": s.corrupt, "watchdog_trips": s.watchdog_trips}


def vision_error_mm(samples, feed) -> float | None:
    """RMS over the samples and stations of measured - the plant's true z [mm] at the same
    exposure (None without a sample the plant rendered)."""
    truth = {f: z for f, _, z in feed.truth}
    err = np.array([s.z_mm - truth[s.exposure] for s in samples if s.exposure in truth])
    ok = np.isfinite(err)
    return float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else None


def _print(scenario, fig, doc) -> None:
    c = doc["cameras"]
    run_natnet.print_head(scenario, fig, doc)
    print(f"  frame sets measured               {c['frame_sets']} ({c['incomplete_sets']}"
          " with a view missing)")
    for name, r in c["per_camera"].items():
        print(f"    {name:<10} frames {r['frames']:>6}   drops {r['drops']:>5}   queue drops"
              f" {r['queue_drops']:>5}   {r['rate_hz']:.1f} /s")
    if c["latency_ms_p50"] is not None:
        print(f"  exposure-to-shape latency P50/P99 {c['latency_ms_p50']:.2f} /"
              f" {c['latency_ms_p99']:.2f} ms")
        run_natnet.print_age(c)
    if c["errors"]:
        print(f"  the cameras stopped during the run: {c['errors'][0]}")
    if "plant" in doc:
        p = doc["plant"]
        rms = "n/a" if p["vision_rms_mm"] is None else f"{p['vision_rms_mm']:.4f} mm"
        print(f"  plant: {p['frames_rendered']} frames rendered ({p['skipped_frames']} skipped"
              f" behind the frame rate), vision z error vs the plant {rms} RMS")
    run_natnet.print_tail(doc)
