"""The README's figures, made by one command (`make figures`), so that none is copied by hand.

Runs each step (a command that writes JSON or its printed output into runs/figures/), then
rewrites the sections of the README's block between the FIGURES markers (and the speed
section of docs/benchmarks.md) with Markdown read from those files, naming the command, the
seeds and the commit that made them. Each section is marked `<!-- figures: NAME -->`; a
section whose step has no output in runs/figures/ keeps its text (and the commit it names),
so that one step can be made again alone.

    python scripts/figures.py                 run every step, then write every section
    python scripts/figures.py --only loop     run some steps again; rewrite their sections
    python scripts/figures.py --reuse         only rewrite the sections from existing outputs
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from irtrack.closedloop.results.over_seeds import mean_ci95

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "runs" / "figures"
README = ROOT / "README.md"
BENCHMARKS_DOC = ROOT / "docs" / "benchmarks.md"
BEGIN = "<!-- FIGURES BEGIN: written by `make figures` (scripts/figures.py); do not edit -->"
END = "<!-- FIGURES END -->"
SECTION = "<!-- figures: {} -->"
BIN = Path(sys.executable).parent
TABLE_SEEDS, VISION_SEEDS, ACCURACY_SEEDS, WING_SEEDS = 10, 3, 3, 5


def _steps() -> dict[str, list[str]]:
    run, py = str(BIN / "irtrack-run"), sys.executable
    loop = _load("loop")
    own = (loop or {}).get("calibration", {}).get("path") if loop else None
    return {
        "loop": [run, *MAIN_JOB_ARGS, str(OUT / "loop.json")],
        "table_model": [run, "--table", "--sensor", "model", "--seeds", str(TABLE_SEEDS),
                        "--json", str(OUT / "table_model.json")],
        "table_vision": [run, "--table", "--sensor", "vision", "--controller", "imndi",
                         "--seeds", str(VISION_SEEDS), "--json",
                         str(OUT / "table_vision.json")],
        "whole_wing": [run, "--whole-wing", "--table", "--sensor", "model", "--seeds",
                       str(WING_SEEDS), "--json", str(OUT / "whole_wing.json")],
        "accuracy": [py, str(ROOT / "benchmarks" / "accuracy.py"), "--seeds",
                     str(ACCURACY_SEEDS), "--json", str(OUT / "accuracy.json")]
        + (["--own-calibration", own] if own else []),
        **{f"bench_{name}": [py, str(ROOT / "benchmarks" / f"bench_{name}.py")]
           + (["--json", str(OUT / f"bench_{name}.json")] if name in JSON_BENCHMARKS else [])
           for name in BENCHMARKS},
    }


# benchmarks whose printed figures (medians, ratios against a baseline in the same run) the
# README shows as printed
BENCHMARKS = ("track", "render", "detect", "controller", "loop", "calibrate", "sweep", "bodies",
              "live", "whole_wing")
# `make run` (irtrack-run without arguments: the built-in scenario, recorded under
# <cache>/runs/) with its JSON: the bare --rrd keeps the recording the plain command makes
MAIN_JOB_ARGS = ("--rrd", "--json")
JSON_BENCHMARKS = ("track",)  # also write their figures as JSON, read by the tables here


def latency_md(bench: dict | None) -> list[str]:
    """The host-latency goals (tracking and acquisition against aniposelib's triangulation of
    the same 2-D points in the same run) from bench_track's JSON."""
    if not bench or "aniposelib_triangulate_p50_ms" not in bench:
        return ["(host latency: not measured yet)"]
    a = bench["aniposelib_triangulate_p50_ms"]
    rows = [("tracking, object frames -> wing shape, P50", bench["tracking_object_p50_ms"],
             "<= 1.35 x"),
            ("tracking, object frames -> wing shape, P99", bench["tracking_object_p99_ms"],
             "<= 2.7 x"),
            ("acquisition (full correspondence search), 8 cameras x 54 markers",
             bench["acquisition_8cams_54markers_ms"], "<= 4 x")]
    lines = ["Host latency (`python benchmarks/bench_track.py --json`: 5 cameras x 27 LEDs x"
             " 2048^2, object-mode frames; ratios against aniposelib's `triangulate` of the same"
             f" points in the same run, {a:.3f} ms P50):", "",
             "| what | ms | x aniposelib | goal |", "|---|---|---|---|"]
    lines += [f"| {what} | {ms:.3f} | {ms / a:.2f} | {goal} |" for what, ms, goal in rows]
    cells = bench.get("scaling", [])
    markers = sorted({c["markers"] for c in cells})
    if cells:
        lines += ["", "Acquisition against cameras and markers (correspondence search ms /"
                  " x aniposelib's triangulation of the same points):", "",
                  "| cameras | " + " | ".join(f"{m} markers" for m in markers) + " |",
                  "|---|" + "---|" * len(markers)]
        by = {(c["cameras"], c["markers"]): c for c in cells}
        for n in sorted({c["cameras"] for c in cells}):
            lines.append(f"| {n} | " + " | ".join(
                f"{by[(n, m)]['correspond_ms']:.2f} / {by[(n, m)].get('ratio', float('nan')):.2f} x"
                if (n, m) in by else "" for m in markers) + " |")
    return lines


def speed_md() -> list[str]:
    lines = ["Each benchmark's own output (medians; ratios against a baseline measured in the"
             " same run):", ""]
    for name in BENCHMARKS:
        path = OUT / f"bench_{name}.txt"
        if path.is_file():
            lines += [f"`python benchmarks/bench_{name}.py`:", "", "```",
                      *path.read_text().rstrip().splitlines(), "```", ""]
    return lines


def _load(name: str) -> dict | None:
    path = OUT / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _ci(v: dict | None, digits: int = 3) -> str:
    if not v:
        return "n/a"
    lo, hi = v.get("ci95") or [None, None]
    if lo is None or hi is None:
        return f"{v['mean']:.{digits}f}"
    return f"{v['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _cell_text(cell: dict | None, name: str, digits: int = 2) -> str:
    if not cell or cell.get(name) is None:
        return "n/a"
    lo, hi = cell.get(f"{name}_ci95") or [None, None]
    text = f"{cell[name]:.{digits}f}"
    return text + (f" [{lo:.{digits}f}, {hi:.{digits}f}]" if lo is not None else "")


def accuracy_md(doc: dict | None) -> list[str]:
    if not doc:
        return ["(accuracy: not measured yet)"]
    s, seeds = doc["summary"], doc["seeds"]
    lines = [f"Accuracy against the renderer's truth (`python benchmarks/accuracy.py --seeds"
             f" {len(seeds)}`: morphing-wing datasets, seeds {seeds[0]}-{seeds[-1]}, 5 cameras,"
             " 2048 x 2048 px, default noise; mean [95 % interval] over seeds):", "",
             "| what | true rig as calibration | irtrack's own calibration (wand frames) |",
             "|---|---|---|"]
    d = s["detection"]
    lines.append(f"| isolated-blob centroid RMS [px] | {_ci(d['centroid_rms_px'], 4)} | same"
                 " detections |")
    lines.append(f"| recall of isolated blobs / false detections per image |"
                 f" {_ci(d['recall'], 4)} / {_ci(d['false_per_image'], 3)} | |")
    own = s.get("own_calibration", {})
    for key, label, digits in (("marker_rms_mm", "3-D marker RMS [mm]", 4),
                               ("z_rms_mm", "z1..z12 RMS [mm]", 4),
                               ("labeled_correctly", "markers labeled correctly", 4)):
        lines.append(f"| {label} | {_ci(s['true_rig'][key], digits)} |"
                     f" {_ci(own.get(key), digits) if own else 'n/a'} |")
    return lines


def loop_md(doc: dict | None) -> list[str]:
    if not doc:
        return ["(closed loop: not measured yet)"]
    cal = doc.get("calibration") or {}
    p50, p99 = doc.get("latency_ms_p50", float("nan")), doc.get("latency_ms_p99", float("nan"))
    rows = [("RMS tracking error [mm]", f"{doc['rms_mm']:.3f}"),
            ("W_b / L_b [mm]", f"{doc['W_b_mm']:.3f} / {doc['L_b_mm']:.3f}"),
            ("vision z error vs truth, RMS [mm]", f"{doc.get('measurement_rms_error_mm', 0):.4f}"),
            ("calibration", f"{cal.get('source', 'n/a')}: mean wand error"
             f" {cal.get('mean_wand_error_mm', float('nan')):.4f} mm, reprojection"
             f" {cal.get('reprojection_mean_px', float('nan')):.3f} px"),
            ("host latency images -> z, P50 / P99 [ms] (measured, not fed back; goal"
             " P99 <= 2 x P50)", f"{p50:.2f} / {p99:.2f} (P99 / P50 = {p99 / p50:.2f}; "
             f"{doc.get('latency_priority', 'normal')})"),
            ("real-time factor (simulated s / wall s)", f"{doc.get('rtf', float('nan')):.2f}")]
    lines = [f"The main job: `make run`, i.e. `irtrack-run` (seed 0: IM-NDI, omega 3 rad/s, A 4"
             f" mm, {doc['duration_s']:.1f} s, the disturbance over the middle third, vision in the"
             f" loop), as it prints them; read from its JSON, `irtrack-run"
             f" {' '.join(MAIN_JOB_ARGS)} runs/figures/loop.json` (the same run):", "",
             "| figure | value |", "|---|---|"]
    return lines + [f"| {k} | {v} |" for k, v in rows]


def table_md(doc: dict | None, title: str) -> list[str]:
    if not doc:
        return [f"({title}: not measured yet)"]
    cells = {(c["controller"], c["omega"], c["disturbed"]): c for c in doc["grid"]}
    omegas = sorted({k[1] for k in cells})
    seeds = doc["seeds"]
    paper_w = doc["paper"]["table_I"]["W_b"]
    paper_l = doc["paper"]["table_I"]["L_b"]
    imp = {(r["omega"], r["disturbed"]): r["improvement"] for r in doc["paper"]["table_II"]}
    lines = [f"{title} (`irtrack-run --table --sensor {doc['sensor']} --seeds {len(seeds)}`,"
             f" seeds {seeds[0]}-{seeds[-1]}; mean [95 % interval]; L_b in the reach form;"
             f" FF and IM-NDI identified through the {doc['identification']['sensor']}"
             " sensor):", "",
             "| omega [rad/s] | " + " | ".join(f"{w:g}" for w in omegas) + " |",
             "|---|" + "---|" * len(omegas)]
    for metric, paper in (("W_b_mm", paper_w), ("L_b_mm", paper_l)):
        for c in ("ff", "imndi"):
            lines.append(f"| {metric[:3]} {c} | " + " | ".join(
                _cell_text(cells.get((c, w, False)), metric) for w in omegas) + " |")
            lines.append(f"| {metric[:3]} {c}, paper | " + " | ".join(
                f"{paper[c][[3.0, 6.0, 9.0, 12.0].index(w)]:.2f}" if w in (3, 6, 9, 12)
                else "" for w in omegas) + " |")
    for d in (False, True):
        lines.append(f"| RMS improvement IM-NDI vs FF, {'disturbed' if d else 'undisturbed'}"
                     " [%] | " + " | ".join(
                         _cell_text(cells.get(("imndi", w, d)), "rms_improvement_pct", 1)
                         for w in omegas) + " |")
        lines.append("| same, paper | " + " | ".join(
            f"{imp[(w, d)]:.1f}" if (w, d) in imp else "" for w in omegas) + " |")
    return lines


WING_COLUMNS = (("ff", "FF"), ("multivariable", "multivariable"),
                ("decentralised", "decentralised"), ("decentralised-tuned", "decentralised-tuned"),
                ("pid", "PID"))


def _paired_gain(runs: list[dict], shape: str, gust: bool, base: str) -> str:
    """The multivariable law's RMS gain over `base` [mm], paired by seed: mean [95 % CI]."""
    rms = {(r["controller"], r["seed"]): r["rms_mm"] for r in runs
           if r["shape"] == shape and r["disturbed"] == gust}
    seeds = sorted({seed for c, seed in rms if c == "multivariable"})
    gains = [rms[(base, s)] - rms[("multivariable", s)] for s in seeds if (base, s) in rms]
    mean, _, (lo, hi) = mean_ci95(gains)
    return "n/a" if not math.isfinite(lo) else f"{mean:.3f} [{lo:.3f}, {hi:.3f}]"


def whole_wing_md(doc: dict | None) -> list[str]:
    if not doc:
        return ["(the whole wing: not measured yet)"]
    cells = {(c["controller"], c["shape"], c["disturbed"]): c for c in doc["grid"]}
    shapes = list(dict.fromkeys(c["shape"] for c in doc["grid"]))
    names = [(k, label) for k, label in WING_COLUMNS if any(c[0] == k for c in cells)]
    seeds = doc["seeds"]
    lines = [f"The whole wing (`irtrack-run --whole-wing --table --sensor model --seeds"
             f" {len(seeds)}`, seeds {seeds[0]}-{seeds[-1]}, plant"
             f" `{Path(doc['plant']).name}`): RMS over the 12 stations [mm], mean [95 %"
             " interval]; improvement over FF [%] paired by seed; the multivariable law's"
             " RMS gain [mm] over each decentralised law, paired by seed; command total"
             " variation [deg/s] and reversals (> 0.5 deg) per second, mean over the servos;"
             " runs that diverged; share of samples at a servo limit:", "",
             "| shape | gust | " + " | ".join(f"{label} RMS" for _, label in names)
             + " | multivariable vs FF % | gain over decentralised | gain over"
             " decentralised-tuned | TV " + " / ".join(label for _, label in names)
             + " | rev/s " + " / ".join(label for _, label in names)
             + " | diverged | at limit % |",
             "|---|---|" + "---|" * (len(names) + 7)]
    for shape in shapes:
        for gust in (False, True):
            row = [cells.get((k, shape, gust)) for k, _ in names]
            if not any(row):
                continue
            mv = cells.get(("multivariable", shape, gust))
            text = [shape, "yes" if gust else "no"]
            text += [_cell_text(c, "rms_mm", 3) for c in row]
            text.append(_cell_text(mv, "rms_improvement_pct", 1))
            text += [_paired_gain(doc["runs"], shape, gust, base)
                     for base in ("decentralised", "decentralised-tuned")]
            text.append(" / ".join(f"{c['total_variation_deg_s']:.0f}" if c else "n/a"
                                   for c in row))
            text.append(" / ".join(f"{c['reversals_per_s']:.1f}" if c else "n/a"
                                   for c in row))
            text.append(str(sum(c.get("diverged_runs", 0) for c in row if c)))
            text.append(f"{max(c['at_limit_pct'] for c in row if c):.1f}")
            lines.append("| " + " | ".join(text) + " |")
    steps = doc.get("step_time_ms", {})
    if steps:
        lines += ["", "Controller step time inside these runs (loaded by the runs"
                  " themselves), P50 / P99 [ms]: " + "; ".join(
                      f"{k} {v['p50_ms']:.2f} / {v['p99_ms']:.2f}" for k, v in steps.items())
                  + " (the multivariable step alone: `benchmarks/bench_whole_wing.py`)."]
    return lines


def _now() -> str:
    """The commit, date and machine load now (written beside a step's output when it ends)."""
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip() or "unknown"
    return (f"_Made by scripts/figures.py at commit {commit} on {time.strftime('%Y-%m-%d')}"
            f" ({os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f})._")


def _stamp(step: str) -> str:
    path = OUT / f"{step}.made"
    return path.read_text().strip() if path.is_file() else _now()


def sections() -> dict[str, list[str] | None]:
    """Each section's new Markdown, or None where its step has no output yet."""
    def made(lines, step):
        return [*lines, "", _stamp(step)] if _load(step) else None

    speed = [name for name in BENCHMARKS if (OUT / f"bench_{name}.txt").is_file()]
    return {
        "accuracy": made(accuracy_md(_load("accuracy")), "accuracy"),
        "loop": made(loop_md(_load("loop")), "loop"),
        "table_model": made(table_md(_load("table_model"), "Control, measurement-model"
                                     " sensor"), "table_model"),
        "table_vision": made(table_md(_load("table_vision"), "Control through the cameras"),
                             "table_vision"),
        "whole_wing": made(whole_wing_md(_load("whole_wing")), "whole_wing"),
        "latency": made(latency_md(_load("bench_track")), "bench_track"),
        "speed": ([*speed_md(), _stamp(f"bench_{BENCHMARKS[-1]}")]
                  if len(speed) == len(BENCHMARKS) else None),
    }


def rewrite(text: str, new: dict[str, list[str] | None]) -> str:
    """`text` with each of its marked sections between BEGIN and END replaced by its new
    Markdown (kept where that is None); a section not in the text yet is added at the end."""
    if BEGIN not in text or END not in text:
        text = text.rstrip("\n") + f"\n\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    block, tail = rest.split(END, 1)
    parts = block.split("<!-- figures: ")
    old = {p.split(" -->", 1)[0]: p.split(" -->", 1)[1].strip("\n") for p in parts[1:]}
    names = [n for n in old] + [n for n in new if n not in old and new[n] is not None]
    out = [BEGIN, ""]
    for name in names:
        lines = new.get(name)
        body = "\n".join(lines) if lines is not None else old[name]
        out += [SECTION.format(name), "", body.strip("\n"), ""]
    return head + "\n".join([*out, ""]) + END + tail


def write_doc(path: Path, new: dict[str, list[str] | None]) -> None:
    """Rewrite the figures sections of `path` (atomically: a temporary file, then rename)."""
    text = rewrite(path.read_text(), new)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", nargs="+", metavar="STEP",
                   help=f"run only these steps ({', '.join(_steps())})")
    p.add_argument("--reuse", action="store_true", help="run nothing; rewrite the README")
    args = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    if not args.reuse:
        for name in list(_steps()):
            if args.only and name not in args.only:
                continue
            command = _steps()[name]  # rebuilt: a step may use an earlier step's output
            print(f"figures: {name}: {' '.join(command)}", flush=True)
            t0 = time.perf_counter()
            capture = name.startswith("bench_")
            done = subprocess.run(command, cwd=ROOT, text=True,
                                  stdout=subprocess.PIPE if capture else None)
            if capture:
                print(done.stdout, end="")
                (OUT / f"{name}.txt").write_text(done.stdout)
            if done.returncode:
                print(f"figures: step {name} failed", file=sys.stderr)
                return 1
            (OUT / f"{name}.made").write_text(_now() + "\n")
            print(f"figures: {name} took {time.perf_counter() - t0:.0f} s", flush=True)
    new = sections()
    speed = {"speed": new.pop("speed")}
    write_doc(README, new)
    write_doc(BENCHMARKS_DOC, speed)
    kept = [name for name, lines in {**new, **speed}.items() if lines is None]
    print(f"figures: rewrote the figures sections of {README} and {BENCHMARKS_DOC}"
          + (f"; kept {', '.join(kept)} as they were (no output in {OUT})" if kept else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
