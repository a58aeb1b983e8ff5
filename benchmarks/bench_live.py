"""The live camera path: cost per frame set against the same frames offline, latency from
exposure to wing shape, the frame-set rate sustained with 0 drops, cores used.

    .venv/bin/python benchmarks/bench_live.py [--dataset DIR] [--seconds 4]
                                              [--acquisition all|threads|reader|processes]
                                              [--alternate N] [--json FILE]

Five fake cameras (irtrack.cameras.fake: realtime, PTP clocks, hardware-trigger timing at
250 Hz, 1 ms link latency, frames decoded before the run) play a 2048 x 2048 dataset
(rendered by irtrack-synth into --dataset when it is missing; 20 frames, played forth and
back) through LiveRig (frame sets by trigger count) into the tracker (Tracker.process on
whole grey frames). Each acquisition of the rig file is measured: "threads" (one grab
thread for the five cameras, which share a trigger, and a bounded drop-oldest queue per
camera, in this process), "reader" (the reader grabs them itself between frame sets, no
grab thread) and "processes" (a grab process per camera, frames handed over in shared
memory, irtrack.cameras.shm). Figures:
- cost: CPU time per frame set [ms], live (grabbing, queues, grouping, tracking; with
  processes the grab processes' CPU time included) against two offline baselines over the
  same frames held in memory, no cameras: back to back (Tracker.process called again at
  once) and paced (called at the live run's rate, sleeping until each set's time, in this
  one thread; half of it measured before the live run and half after); the goal (live <=
  1.2 x offline) is judged on the paced baseline: a tracker woken at 250 Hz pays the host's
  wake-up from idle on every set whatever feeds it, so only the paced ratio is what the
  live path adds; CPU time, so that waiting for the next frame is not counted;
- latency: exposure (the set's trigger time on the host clock) -> wing shape returned
  [ms], P50 / P99 (goal P99 <= 2 x P50), and split into the sets whose tracker ran a
  full-frame search (a camera's refresh, or a lost marker) and the others;
- sustained: sets per second tracked over --seconds at 250 Hz, the views missing from
  sets (drops) and the frames the queues dropped; then at 200, 166.7, 125, 62.5, 31.25 Hz
  until a rate gives 0 drops; per run the CPU per set split into Tracker.process (this
  thread) and the rest (the per-set budget is the frame period), and the wake-ups per set
  (voluntary context switches of this thread, i.e. of the reader; of the whole process);
- cores: CPUs this process may use, and its CPU time / wall time during the live run;
- with --alternate N: N rounds of every acquisition live at 250 Hz, each run followed at
  once by its paced baseline, and the median of their ratios (a load that drifts between
  runs then weighs on both sides of each ratio).
Normal priority, no root. Timings are of this machine under its load at the time.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from irtrack.cameras.live import LiveRig
from irtrack.cameras.rig_file import ACQUISITIONS, RigFile
from irtrack.io.files import write_json
from irtrack.io.framesource import FrameSource
from irtrack.pipeline.tracker import Tracker
from irtrack.records.file_safety import check_output
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig

RATES_HZ = (250.0, 200.0, 1000.0 / 6, 125.0, 62.5, 31.25)


def dataset(path: Path) -> Path:
    if not (path / "dataset.toml").is_file():
        subprocess.run([sys.executable, "-m", "synthetic_data.cli", "--out", str(path),
                        "--frames", "20", "--seed", "5", "--quiet"], check=True)
    return path


def rig_file(data: Path, rate_hz: float, path: Path, acquisition: str) -> RigFile:
    text = (f"[rig]\nframe_rate_hz = {rate_hz}\nqueue = 4\nmax_wait_s = 0.02\n"
            f'acquisition = "{acquisition}"\n')
    for cam in FrameSource(data).cameras:
        text += (f'[cameras.{cam}]\nbackend = "fake"\npath = "{data / cam}"\n'
                 f'trigger = "line1"\nptp = true\n[cameras.{cam}.extra]\nrealtime = true\n'
                 f"preload = true\nseed = {len(text)}\n")
    path.write_text(text)
    return RigFile.load(path)


def offline(data: Path, tracker: Tracker, n: int,
            rate_hz: float | None = None) -> tuple[float, dict]:
    """CPU time [s] per Tracker.process over n sets of the frames played forth and back,
    and the median host time of each of its stages [ms] (the per-set profile). rate_hz:
    paced, set k given at k / rate_hz after the start (slept for; at once when late), as
    the cameras give it; None: back to back."""
    source = FrameSource(data)
    images = [source.read_set(f) for f in source.frames]
    order = list(range(len(images))) + list(range(len(images) - 2, 0, -1))
    stages = []
    cpu, t0 = time.process_time(), time.perf_counter()
    for k in range(n):
        if rate_hz is not None:
            time.sleep(max(0.0, t0 + k / rate_hz - time.perf_counter()))
        stages.append(tracker.process(images[order[k % len(order)]],
                                      k / (rate_hz or 250.0)).timing_s)
    cpu = (time.process_time() - cpu) / n
    return cpu, {s: 1e3 * float(np.median([t[s] for t in stages])) for s in stages[0]}


def children_cpu_s(live_rig: LiveRig) -> float:
    """CPU time [s] of the rig's grab processes so far (0 with grab threads)."""
    if live_rig.procs is None:
        return 0.0
    ticks = os.sysconf("SC_CLK_TCK")
    total = 0
    for cam in live_rig.procs.cameras.values():
        fields = Path(f"/proc/{cam.process.pid}/stat").read_text().rsplit(")", 1)[1].split()
        total += int(fields[11]) + int(fields[12])  # utime, stime
    return total / ticks


def live(data: Path, rig: RigFile, tracker: Tracker | None, seconds: float) -> dict:
    """Frame sets of the fakes through LiveRig into the tracker (None: the acquisition
    alone, the sets drained) for `seconds`, from the first set on (the start of the
    cameras, START_DELAY_S with grab processes, is not counted)."""
    with LiveRig(rig) as lr:
        latency = []
        sets = lr.frame_sets()
        next(sets)
        cpu0, wall0 = time.process_time() + children_cpu_s(lr), time.perf_counter()
        t_end = wall0 + seconds
        tracking = 0.0  # this thread's CPU time in Tracker.process [s]
        ru0 = [resource.getrusage(w) for w in (resource.RUSAGE_THREAD, resource.RUSAGE_SELF)]
        searched = []  # the set ran a full-frame search
        for fs in sets:
            if tracker is not None:
                t = time.thread_time()
                before = n_searches(tracker)
                tracker.process(fs.images, fs.key / rig.frame_rate_hz)
                tracking += time.thread_time() - t
                searched.append(n_searches(tracker) > before)
            done = time.time()
            exposure = min(g.camera_time_ns for g in fs.grabs.values()) * 1e-9
            latency.append(done - exposure)
            if time.perf_counter() > t_end:
                break
        wall = time.perf_counter() - wall0
        cpu = time.process_time() + children_cpu_s(lr) - cpu0
        switches = [resource.getrusage(w).ru_nvcsw - r.ru_nvcsw for w, r in
                    zip((resource.RUSAGE_THREAD, resource.RUSAGE_SELF), ru0, strict=True)]
        rep = lr.report()
    return {"acquisition": rig.acquisition_mode, "rate_hz": rig.frame_rate_hz, "sets": len(latency),
            "sets_per_s": len(latency) / wall,
            "drops": sum(r["drops"] for r in rep.values()),
            "queue_drops": sum(r["queue_drops"] for r in rep.values()),
            "cpu_ms_per_set": 1e3 * cpu / max(len(latency), 1),
            "tracker_cpu_ms_per_set": 1e3 * tracking / max(len(latency), 1),
            "reader_wakeups_per_set": switches[0] / max(len(latency), 1),
            "process_wakeups_per_set": switches[1] / max(len(latency), 1),
            "latency": np.array(latency), "searched": np.array(searched, bool),
            "cpu_per_wall": cpu / wall}


def n_searches(tracker: Tracker) -> int:
    """Full-frame searches the tracker's grey-frame detector ran so far."""
    return tracker.inputs.windows.n_full_frame if tracker.inputs.windows is not None else 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", type=Path, default=Path("out/bench_live_dataset"),
                   help="2048 x 2048 dataset folder (rendered when missing)")
    p.add_argument("--seconds", type=float, default=4.0, help="live run per rate [s]")
    p.add_argument("--acquisition", choices=("all", *ACQUISITIONS), default="all",
                   help="the rig file's acquisition to measure (default all)")
    p.add_argument("--alternate", type=int, default=0, metavar="N",
                   help="then N rounds of each acquisition live at 250 Hz for --seconds,"
                   " each followed by the paced tracker over as many sets: the median of"
                   " live / paced over the rounds (default 0: none)")
    p.add_argument("--json", type=Path, help="write the figures as JSON")
    args = p.parse_args()
    if args.alternate < 0 or not args.seconds > 0:
        p.error(f"--alternate {args.alternate}, --seconds {args.seconds}: expected a count >= 0"
                " and a duration > 0")
    if args.json:
        check_output(args.json, "--json")
    data = dataset(args.dataset.resolve())  # the rig file (in TMPDIR) names it absolute
    cal = Rig.load(data / "calibration.toml")
    layout = MarkerLayout.load(data / "scene.toml")
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench_live_{os.getpid()}.toml"
    warm = Tracker(cal, layout)
    offline(data, warm, 40)  # compiled kernels warmed
    off, profile = offline(data, Tracker(cal, layout), 200)
    modes = ACQUISITIONS if args.acquisition == "all" else (args.acquisition,)
    doc = {"offline_cpu_ms_per_set": off * 1e3,
           "cores_available": len(os.sched_getaffinity(0)),
           "frame_px": [2048, 2048], "cameras": len(cal.names), "acquisition": {},
           "offline_stage_ms_p50": profile}
    print(f"CPU per frame set offline, back to back: {off * 1e3:.2f} ms; median per stage: "
          + ", ".join(f"{k} {v:.2f}" for k, v in profile.items()) + " ms")
    try:
        for mode in modes:
            doc["acquisition"][mode] = measure(data, cal, layout, tmp, mode, args.seconds, off)
        for mode in modes:  # the acquisition alone at 250 Hz: what live adds to offline
            alone = live(data, rig_file(data, 250.0, tmp, mode), None, args.seconds)
            doc["acquisition"][mode]["acquisition_alone_at_250_hz"] = {
                k: v for k, v in alone.items() if k not in ("latency", "searched")}
            print(f"[{mode}] acquisition alone at 250 Hz (no tracker):"
                  f" {alone['cpu_ms_per_set']:.2f} ms CPU per set, {alone['sets_per_s']:.1f}"
                  f" sets/s, {alone['drops']} views missing; wake-ups per set: reader"
                  f" {alone['reader_wakeups_per_set']:.2f}, process"
                  f" {alone['process_wakeups_per_set']:.2f}")
        if args.alternate > 0:
            doc["alternating"] = alternate(data, cal, layout, tmp, modes, args.seconds,
                                           args.alternate)
    finally:
        tmp.unlink(missing_ok=True)
    doc["load_average"] = os.getloadavg()[0]
    print(f"cores available {doc['cores_available']}, load average {doc['load_average']:.1f}")
    if args.json:
        write_json(args.json, doc, "--json")
    return 0


def alternate(data, cal, layout, tmp, modes, seconds: float, rounds: int) -> dict:
    """live / paced at 250 Hz, each live run followed by its paced baseline (as many sets),
    the acquisitions in turn, `rounds` times: per acquisition the ratios and their median."""
    ratios: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(rounds):
        for mode in modes:
            run = live(data, rig_file(data, 250.0, tmp, mode), Tracker(cal, layout), seconds)
            paced, _ = offline(data, Tracker(cal, layout), run["sets"], 250.0)
            ratios[mode].append(run["cpu_ms_per_set"] / (paced * 1e3))
    doc = {}
    for mode, r in ratios.items():
        doc[mode] = {"live_over_offline_paced": r, "median": float(np.median(r))}
        print(f"[{mode}] live / paced at 250 Hz, {rounds} alternating rounds: median"
              f" {np.median(r):.2f} (" + ", ".join(f"{x:.2f}" for x in r) + "; goal <= 1.2)")
    return doc


def measure(data, cal, layout, tmp, mode: str, seconds: float, off: float) -> dict:
    """The live series of one acquisition: 250 Hz, then lower rates until 0 drops; the paced
    baseline half before the series and half after it (at 250 Hz both; at a lower rate only
    after), so that a drift of the host's load weighs on both sides alike."""
    n_paced = max(100, int(RATES_HZ[0] * seconds / 4))
    before, _ = offline(data, Tracker(cal, layout), n_paced, RATES_HZ[0])
    runs = []
    for rate in RATES_HZ:
        runs.append(live(data, rig_file(data, rate, tmp, mode), Tracker(cal, layout), seconds))
        if runs[-1]["drops"] == 0:
            break
    first = runs[0]
    best = next((r for r in runs if r["drops"] == 0), runs[-1])
    after, _ = offline(data, Tracker(cal, layout), n_paced, best["rate_hz"])
    paced = (before + after) / 2 if best is first else after
    lat = best["latency"][5:] * 1e3
    search = best["searched"][5:]
    doc = {
        "live_cpu_ms_per_set": best["cpu_ms_per_set"],
        "offline_paced_cpu_ms_per_set": paced * 1e3,
        "offline_paced_cpu_ms_per_set_before_after": [before * 1e3, after * 1e3],
        "live_over_offline_paced": best["cpu_ms_per_set"] / (paced * 1e3),
        "live_over_offline": best["cpu_ms_per_set"] / (off * 1e3),
        "latency_rate_hz": best["rate_hz"],
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
        "latency_p50_ms_sets_with_a_search": float(np.median(lat[search])) if search.any()
        else None,
        "latency_p50_p99_ms_other_sets": [float(np.percentile(lat[~search], q)) for q in (50, 99)],
        "runs": [{k: v for k, v in r.items() if k not in ("latency", "searched")} for r in runs],
        "sustained_sets_per_s_0_drops": next((r["sets_per_s"] for r in runs
                                              if r["drops"] == 0), None),
        "cpu_per_wall_at_250_hz": first["cpu_per_wall"],
    }
    print(f"[{mode}] CPU per frame set live (at {best['rate_hz']:g} Hz)"
          f" {doc['live_cpu_ms_per_set']:.2f} ms: {doc['live_over_offline_paced']:.2f} x"
          f" offline paced at {best['rate_hz']:g} Hz ({paced * 1e3:.2f} ms, before / after"
          f" {before * 1e3:.2f} / {after * 1e3:.2f} ms; goal <= 1.2),"
          f" {doc['live_over_offline']:.2f} x offline back to back ({off * 1e3:.2f} ms)")
    other = doc["latency_p50_p99_ms_other_sets"]
    print(f"[{mode}] exposure -> wing shape at {best['rate_hz']:g} Hz: P50"
          f" {doc['latency_p50_ms']:.2f} ms, P99 {doc['latency_p99_ms']:.2f} ms (P99 / P50"
          f" {doc['latency_p99_ms'] / doc['latency_p50_ms']:.2f}, goal <= 2); sets with a"
          f" full-frame search ({int(search.sum())}): P50"
          f" {doc['latency_p50_ms_sets_with_a_search'] or float('nan'):.2f} ms, the others:"
          f" P50 / P99 {other[0]:.2f} / {other[1]:.2f} ms")
    for r in doc["runs"]:
        print(f"[{mode}] at {r['rate_hz']:g} Hz: {r['sets']} sets, {r['sets_per_s']:.1f}"
              f" sets/s, {r['drops']} views missing, {r['queue_drops']} frames dropped by the"
              f" queues, CPU / wall {r['cpu_per_wall']:.2f} (cores used); CPU per set"
              f" {r['cpu_ms_per_set']:.2f} ms of the {1e3 / r['rate_hz']:.2f} ms period:"
              f" Tracker.process {r['tracker_cpu_ms_per_set']:.2f} ms, the rest (grabbing,"
              f" queues, grouping) {r['cpu_ms_per_set'] - r['tracker_cpu_ms_per_set']:.2f} ms;"
              f" wake-ups per set: reader {r['reader_wakeups_per_set']:.2f}, process"
              f" {r['process_wakeups_per_set']:.2f}")
    rate = doc["sustained_sets_per_s_0_drops"]
    print(f"[{mode}] sustained with 0 drops: "
          + ("none of the rates" if rate is None else f"{rate:.1f} sets/s"))
    return doc

if __name__ == "__main__":
    sys.exit(main())
