"""Benchmark of rigid-body identification and tracking: medians per frame set, one thread.

Prints, and writes as JSON (--json):
- identification from scratch (irtrack.bodies.identify, no prior) of the 4 bodies of the
  bodies scenario (two near-identical pairs) among 40 unlabeled points (their 20 markers,
  noise 0.03 mm per axis, and 20 strays in the bodies' volume), goal <= 2 ms; and with one
  marker of each body missing;
- the tracker (irtrack.bodies.track.BodyTracker.process) per frame set over the scenario's
  first 300 frames (the same 40 points a set), in the same run; and the share of sets it
  needed identification in (a body lost or not yet found).

Inputs are the scenario's true marker positions plus noise, not reconstructed points: the
figures are the bodies stages alone (irtrack-track's points come from detection and
correspondence before them; their cost is in bench_detect / bench_track).

Run: .venv/bin/python benchmarks/bench_bodies.py [--repeats N] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from irtrack.bodies.identify import SetIndex, identify
from irtrack.bodies.track import BodyTracker
from synthetic_data.bodies import make_body_scene

FPS = 250.0
N_FRAMES = 300
SEED = 11  # not a test's seed


def point_sets(drop: int, rng) -> tuple[list[np.ndarray], object]:
    scene = make_body_scene(4, N_FRAMES, FPS, SEED)
    body_of = scene.body_of
    lo, hi = np.array([-300.0, -250.0, -120.0]), np.array([300.0, 250.0, 90.0])
    sets = []
    for f in range(N_FRAMES):
        p = scene.positions_mm([f / FPS])[0]
        keep = np.ones(len(p), bool)
        if drop:
            for b in range(4):
                keep[np.flatnonzero(body_of == b)[rng.integers(5)]] = False
        p = p[keep] + rng.normal(0, 0.03, (keep.sum(), 3))
        P = np.concatenate([p, rng.uniform(lo, hi, (40 - len(p), 3))])
        sets.append(P[rng.permutation(len(P))])
    return sets, scene


def median_ms(fn, items, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        for x in items:
            t0 = time.perf_counter()
            fn(x)
            times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="passes over the 300 sets")
    parser.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = parser.parse_args()
    rng = np.random.default_rng(SEED)
    full, scene = point_sets(0, rng)
    partial, _ = point_sets(1, rng)
    index = SetIndex(list(scene.sets))
    identify(full[0], index)  # compile
    found = [len(identify(P, index)) for P in full]
    ident = median_ms(lambda P: identify(P, index), full, args.repeats)
    ident_partial = median_ms(lambda P: identify(P, index), partial, args.repeats)
    track_ms, searched = [], 0
    for _ in range(args.repeats):
        tracker = BodyTracker(list(scene.sets))
        for f, P in enumerate(full):
            r = tracker.process(P, f / FPS)
            track_ms.append(r.timing_s * 1e3)
            searched += any(b.status != "tracked" for b in r.bodies)
    doc = {
        "identify_4_bodies_40_points_ms_p50": ident,
        "identify_one_marker_missing_ms_p50": ident_partial,
        "identify_bodies_found_mean": float(np.mean(found)),
        "tracker_per_set_ms_p50": float(np.median(track_ms)),
        "tracker_per_set_ms_p99": float(np.percentile(track_ms, 99)),
        "tracker_sets_with_identification": searched / (args.repeats * N_FRAMES),
        "goal_identify_ms": 2.0,
        "points_per_set": 40,
        "bodies": 4,
        "sets": N_FRAMES,
        "repeats": args.repeats,
        "host": platform.node(),
        "python": platform.python_version(),
    }
    print(f"identification, 4 bodies among 40 points: median {ident:.3f} ms per set"
          f" (goal <= 2 ms; {doc['identify_bodies_found_mean']:.2f} bodies found on average)")
    print(f"identification, one marker of each missing: median {ident_partial:.3f} ms")
    print(f"tracker per frame set: median {doc['tracker_per_set_ms_p50']:.3f} ms, p99"
          f" {doc['tracker_per_set_ms_p99']:.3f} ms (identification needed in"
          f" {100 * doc['tracker_sets_with_identification']:.1f} % of sets)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(doc, f, indent=2)


if __name__ == "__main__":
    main()
