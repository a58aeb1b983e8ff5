"""The tracker's markers of this checkout against another source tree's, on grey datasets.

    .venv/bin/python benchmarks/tracker_equivalence.py --base TREE DATASET [DATASET ...]
        [--passes 3] [--drop-every 7] [--json FILE]

TREE: another checkout of the project (e.g. `git worktree add /tmp/base <commit>`), run
with this venv by PYTHONPATH. Each dataset's frame sets (played forth and back --passes
times) go through Tracker.process in both trees, once complete and once with one view
left out of sets 3, 3 + N, ... (N = --drop-every; a seeded camera). Prints per dataset
and run: whether the same markers are finite and the same flags set, the largest
|difference| of the markers [mm] and each tree's 3-D RMS error to the truth
(truth_markers.csv) [mm], the noise level the difference is set against.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from irtrack.io.files import write_json
from irtrack.records.file_safety import check_output


def track(data: Path, out: Path, passes: int, drop_every: int) -> None:
    """The markers and flags of every set -> out (npz), with this interpreter's irtrack."""
    from irtrack.io.framesource import FrameSource
    from irtrack.pipeline.tracker import Tracker
    from irtrack.records.markers import MarkerLayout
    from irtrack.records.rig import Rig

    cal = Rig.load(data / "calibration.toml")
    source = FrameSource(data)
    order = (list(source.frames) + list(source.frames[-2:0:-1])) * passes
    tracker = Tracker(cal, MarkerLayout.load(data / "scene.toml"))
    rng = np.random.default_rng(7)
    points, flags = [], []
    for k, frame in enumerate(order):
        fs = source.read_set(frame)
        if drop_every and k % drop_every == 3:
            fs.pop(cal.names[int(rng.integers(len(cal.names)))])
        r = tracker.process(fs, k / 250.0)
        points.append(r.points_world_mm)
        flags.append(r.flags)
    np.savez(out, points=np.array(points), flags=np.array(flags),
             frames=np.array(order), names=np.array(tracker.layout.names))


def truth(data: Path, frames, names) -> np.ndarray:
    rows: dict = {}
    with open(data / "truth_markers.csv") as f:
        for row in csv.DictReader(f):
            rows[int(row["frame"]), row["marker"]] = [float(row[k]) for k in
                                                      ("x_mm", "y_mm", "z_mm")]
    return np.array([[rows[int(f), str(m)] for m in names] for f in frames])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("datasets", type=Path, nargs="+", help="grey-frame dataset folders")
    p.add_argument("--base", type=Path, required=True, help="the other source tree")
    p.add_argument("--passes", type=int, default=3, help="times forth and back (default 3)")
    p.add_argument("--drop-every", type=int, default=7,
                   help="the dropped-view run leaves one view out of sets 3, 3 + N, ..."
                        " (default 7)")
    p.add_argument("--json", type=Path, help="write the figures as JSON")
    p.add_argument("--track", nargs=4, help=argparse.SUPPRESS)  # the child's job
    args = p.parse_args()
    if args.track:
        track(Path(args.track[0]), Path(args.track[1]), int(args.track[2]), int(args.track[3]))
        return 0
    if not (args.base / "irtrack").is_dir():
        p.error(f"--base {args.base}: no irtrack package there (a checkout of the project)")
    if args.passes < 1 or args.drop_every < 4:
        p.error("--passes must be >= 1 and --drop-every >= 4")
    if args.json:
        check_output(args.json, "--json")
    trees = {"this": Path(__file__).resolve().parents[1], "base": args.base.resolve()}
    doc = {}
    with tempfile.TemporaryDirectory() as tmp:
        for data in args.datasets:
            for drop in (0, args.drop_every):
                res = {}
                for tree, root in trees.items():
                    out = Path(tmp) / f"{tree}.npz"
                    env = {**os.environ, "PYTHONPATH": str(root)}
                    subprocess.run([sys.executable, __file__, "--base", str(args.base), str(data),
                                    "--track", str(data), str(out), str(args.passes), str(drop)],
                                   check=True, env=env, cwd=root)
                    res[tree] = np.load(out)
                a, b = res["this"]["points"], res["base"]["points"]
                t = truth(data, res["this"]["frames"], res["this"]["names"])
                both = np.isfinite(a[..., 0]) & np.isfinite(b[..., 0])
                fig = {"same_finite": bool((np.isfinite(a[..., 0]) == np.isfinite(b[..., 0]))
                                           .all()),
                       "same_flags": bool((res["this"]["flags"] == res["base"]["flags"]).all()),
                       "max_diff_mm": float(np.abs(a - b)[both].max()),
                       "rms_this_mm": float(np.sqrt(np.nanmean(((a - t) ** 2).sum(-1)))),
                       "rms_base_mm": float(np.sqrt(np.nanmean(((b - t) ** 2).sum(-1)))),
                       "sets": len(a)}
                doc[f"{data.name}{' drop' if drop else ''}"] = fig
                how = f"a view dropped every {drop} sets" if drop else "complete"
                print(f"{data.name} ({how}, {len(a)} sets): same finite {fig['same_finite']},"
                      f" same flags {fig['same_flags']}, max |diff| {fig['max_diff_mm']:.2e} mm;"
                      f" RMS to the truth {fig['rms_this_mm']:.4f} (this)"
                      f" {fig['rms_base_mm']:.4f} (base) mm")
    if args.json:
        write_json(args.json, doc, "--json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
