"""Accuracy against the renderer's truth: detection and reconstruction, over seeds.

For each seed, irtrack-synth renders a morphing-wing dataset (5 cameras, 2048 x 2048 px,
default noise); irtrack-track detects and reconstructs it, once with the dataset's true rig as
the calibration (the idealisation) and, with --own-calibration CAL.toml, once more with a
calibration irtrack made from wand frames (e.g. ~/.cache/irtrack/calibration/*.toml of
irtrack-run). Printed and written as JSON (--json): mean and 95 % interval over seeds of
- the isolated-blob centroid error (px RMS; blobs >= 15 px from any other and off the
  border), recall and false detections per image;
- the 3-D marker error and the z1..z12 error (mm RMS), labeled and correctly labeled shares
  (irtrack-track's JSON `truth`, irtrack.io.truth.truth_error).

    python benchmarks/accuracy.py --seeds 3 --json runs/figures/accuracy.json
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from irtrack.cli.track import main as track_main
from irtrack.closedloop.results.over_seeds import mean_ci95
from irtrack.io.files import write_json
from synthetic_data.cli import main as synth_main

ISOLATED_PX = 15.0  # a blob this far from every other blob is isolated
BORDER_PX = 3.0
MATCH_PX = 1.0  # a detection within this of a truth blob found it
FALSE_PX = 3.0  # a detection farther than this from every truth blob is false


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def detection_figures(dataset: Path, detections: Path, size_px: int = 2048) -> dict:
    """Centroid RMS of isolated visible blobs (px), recall, false detections per image."""
    truth, found = {}, {}
    for r in _rows(dataset / "truth_blobs.csv"):
        key = (int(r["frame"]), r["camera"])
        truth.setdefault(key, []).append((float(r["u_px"]), float(r["v_px"]),
                                          r["visible"] in ("1", "True", "true")))
    for r in _rows(detections):
        found.setdefault((int(float(r["frame"])), r["camera"]), []).append(
            (float(r["u_px"]), float(r["v_px"])))
    errors, missed, n_iso, false = [], 0, 0, 0
    for key, blobs in truth.items():
        t_all = np.array([b[:2] for b in blobs])
        vis = np.array([b[2] for b in blobs])
        t = t_all[vis]
        g = np.array(found.get(key, []), dtype=float).reshape(-1, 2)
        if len(t):
            d = np.linalg.norm(t[:, None] - t_all[None], axis=2)
            d[d == 0] = np.inf
            iso = t[(d.min(axis=1) > ISOLATED_PX)
                    & np.all((t > BORDER_PX) & (t < size_px - 1 - BORDER_PX), axis=1)]
            n_iso += len(iso)
            near = (np.linalg.norm(iso[:, None] - g[None], axis=2).min(axis=1) if len(g)
                    else np.full(len(iso), np.inf))
            errors += list(near[near < MATCH_PX])
            missed += int(np.sum(near >= MATCH_PX))
        if len(g):
            false += int(np.sum(np.linalg.norm(g[:, None] - t_all[None], axis=2).min(axis=1)
                                > FALSE_PX))
    return {"centroid_rms_px": float(np.sqrt(np.mean(np.square(errors)))),
            "recall": 1.0 - missed / max(n_iso, 1),
            "false_per_image": false / max(len(truth), 1), "isolated_blobs": n_iso}


def one_seed(seed: int, frames: int, folder: Path, own: Path | None) -> dict:
    data = folder / f"d{seed}"
    synth_main(["--out", str(data), "--scenario", "morph", "--frames", str(frames),
                "--seed", str(seed), "--quiet"])
    out = {}
    cals = {"true_rig": data / "calibration.toml"}
    if own is not None:
        cals["own_calibration"] = own
    for name, cal in cals.items():
        summary, det = folder / f"s{seed}{name}.json", folder / f"det{seed}{name}.csv"
        code = track_main(["--frames", str(data), "--calibration", str(cal), "--scene",
                           str(data / "scene.toml"), "--json", str(summary),
                           "--detections-out", str(det), "--quiet"])
        if code:
            raise SystemExit(f"irtrack-track failed on seed {seed} ({name})")
        out[name] = json.loads(summary.read_text())["truth"]  # irtrack.io.truth.truth_error
        out["detection"] = detection_figures(data, det)
    return out


def summarise(per_seed: list[dict]) -> dict:
    """{group: {figure: {mean, ci95}}} over seeds (the numeric figures)."""
    out = {}
    for group in per_seed[0]:
        out[group] = {}
        for name, value in per_seed[0][group].items():
            if not isinstance(value, int | float):
                continue
            mean, _, ci = mean_ci95([s[group][name] for s in per_seed])
            out[group][name] = {"mean": mean, "ci95": ci}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3, help="datasets, seeds 100.. (default 3)")
    p.add_argument("--frames", type=int, default=10, help="frame sets per dataset")
    p.add_argument("--own-calibration", type=Path, help="also track with this calibration")
    p.add_argument("--json", type=Path, help="write the figures as JSON")
    args = p.parse_args(argv)
    seeds = list(range(100, 100 + args.seeds))
    with tempfile.TemporaryDirectory() as tmp:
        per_seed = [one_seed(s, args.frames, Path(tmp), args.own_calibration) for s in seeds]
    doc = {"seeds": seeds, "frames_per_dataset": args.frames, "per_seed": per_seed,
           "summary": summarise(per_seed)}
    for group, figures in doc["summary"].items():
        for name, v in figures.items():
            print(f"{group:<16} {name:<20} {v['mean']:.5f}  95 % [{v['ci95'][0]:.5f},"
                  f" {v['ci95'][1]:.5f}]")
    if args.json:
        write_json(args.json, doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
