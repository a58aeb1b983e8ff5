"""Where Tracker.process spends its time on whole grey frame sets: per-stage host times,
CPU per set, full-frame searches, optionally a cProfile table.

    .venv/bin/python benchmarks/profile_tracker.py [--dataset DIR] [--sets 400]
        [--rate HZ] [--drop-every N] [--cprofile N] [--json FILE]

The dataset's frame sets (decoded once, held in memory, played forth and back) go through
one Tracker after 40 warm-up sets (compiled kernels). Back to back by default; --rate:
paced, set k given at k / rate after the start (slept for), as cameras give them.
--drop-every N: every N-th set lacks one camera's frame (the cameras in turn), as a live
set with a dropped view. Prints CPU time per set [ms] (this process), the median and P90
host time of each stage [ms], of the sets with a full-frame search and without, and the
full-frame searches run. Timings are of this machine under its load at the time.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

from irtrack.io.files import write_json
from irtrack.io.framesource import FrameSource
from irtrack.pipeline.tracker import Tracker
from irtrack.records.file_safety import check_output
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig


def run(tracker: Tracker, sets: list, n: int, rate_hz: float | None, drop_every: int | None,
        names: list[str]) -> tuple[float, list[dict], list[bool]]:
    """CPU time [s] per set over n sets, each set's stage times, and whether it searched."""
    stages, searched = [], []
    cpu, t0 = time.process_time(), time.perf_counter()
    for k in range(n):
        if rate_hz is not None:
            time.sleep(max(0.0, t0 + k / rate_hz - time.perf_counter()))
        fs = sets[k % len(sets)]
        if drop_every and k % drop_every == drop_every - 1:
            fs = {c: img for c, img in fs.items() if c != names[(k // drop_every) % len(names)]}
        before = tracker.inputs.windows.n_full_frame if tracker.inputs.windows else 0
        stages.append(tracker.process(fs, k / (rate_hz or 250.0)).timing_s)
        searched.append(tracker.inputs.windows.n_full_frame > before)
    return (time.process_time() - cpu) / n, stages, searched


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", type=Path, default=Path("out/bench_live_dataset"),
                   help="grey-frame dataset folder (default bench_live's)")
    p.add_argument("--sets", type=int, default=400, help="frame sets measured (default 400)")
    p.add_argument("--rate", type=float, help="paced at this rate [Hz] (default back to back)")
    p.add_argument("--drop-every", type=int, help="every N-th set lacks one camera's frame")
    p.add_argument("--cprofile", type=int, default=0, metavar="N",
                   help="also print cProfile's N costliest functions (by own time)")
    p.add_argument("--json", type=Path, help="write the figures as JSON")
    args = p.parse_args()
    if args.sets < 1 or (args.rate is not None and args.rate <= 0) or (
            args.drop_every is not None and args.drop_every < 2):
        p.error("--sets must be >= 1, --rate > 0, --drop-every >= 2")
    if args.json:
        check_output(args.json, "--json")
    if not (args.dataset / "dataset.toml").is_file():
        p.error(f"--dataset {args.dataset}: no dataset.toml (render one with irtrack-synth,"
                " or run benchmarks/bench_live.py once)")
    cal = Rig.load(args.dataset / "calibration.toml")
    layout = MarkerLayout.load(args.dataset / "scene.toml")
    source = FrameSource(args.dataset)
    images = [source.read_set(f) for f in source.frames]
    sets = images + images[-2:0:-1]
    names = list(cal.names)
    run(Tracker(cal, layout), sets, 40, None, None, names)
    tracker = Tracker(cal, layout)
    prof = cProfile.Profile() if args.cprofile else None
    if prof:
        prof.enable()
    cpu, stages, searched = run(tracker, sets, args.sets, args.rate, args.drop_every, names)
    if prof:
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(args.cprofile)
    searched = np.array(searched)
    doc = {"cpu_ms_per_set": cpu * 1e3, "sets": args.sets, "rate_hz": args.rate,
           "drop_every": args.drop_every, "full_frame_searches": int(tracker.inputs.windows
                                                                     .n_full_frame),
           "load_average": os.getloadavg()[0]}
    how = f"paced at {args.rate:g} Hz" if args.rate else "back to back"
    if args.drop_every:
        how += f", a view dropped every {args.drop_every}"
    print(f"{args.sets} sets, {how}:"
          f" CPU {cpu * 1e3:.2f} ms per set, {doc['full_frame_searches']} full-frame searches"
          f" ({int(searched.sum())} sets), load average {doc['load_average']:.1f}")
    for label, sel in (("all sets", np.ones(len(stages), bool)), ("with a search", searched),
                       ("windows only", ~searched)):
        if not sel.any():
            continue
        picked = [s for s, ok in zip(stages, sel, strict=True) if ok]
        fig = {k: [1e3 * float(np.percentile([t[k] for t in picked], q)) for q in (50, 90)]
               for k in picked[0]}
        doc[label.replace(" ", "_")] = fig
        print(f"  {label} ({len(picked)}), P50 / P90 ms: "
              + ", ".join(f"{k} {a:.2f}/{b:.2f}" for k, (a, b) in fig.items() if b >= 0.01))
    if args.json:
        write_json(args.json, doc, "--json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
