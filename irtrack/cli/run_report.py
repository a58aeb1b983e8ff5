"""What irtrack-run prints and writes: the summary tables and the JSON documents.

- ``single_run`` -> the dict of one run (CaseFigures, vision figures, FF on the same case,
  identification, timing); ``over_seeds_doc`` -> means with 95 % intervals over the runs of
  ``--seeds N``; ``table_doc`` -> the grid's cells (over_seeds.aggregate) and runs;
  ``identification_doc`` -> the open-loop identification's error windows.
- ``print_*``: the matching summaries on stdout, one value per line or one row per cell.
Keys starting with "_" (the steady-window trace for plots) never reach the JSON.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict

import numpy as np

from controller import improvement_percent
from irtrack.closedloop.experiments.factories import CONTROLLER_LABELS
from irtrack.closedloop.results.over_seeds import METRICS, MIN_RUNS_FOR_CI, aggregate
from irtrack.closedloop.results.tables import PAPER_TABLE_I, PAPER_TABLE_II, format_tables

IDENTIFICATION_WINDOWS_S = ((1.5, 3.0), (3.0, 5.0), (5.0, 10.0), (10.0, 15.0), (15.0, 20.0))


def public(row: dict) -> dict:
    """The row without its private keys (those starting with '_')."""
    return {k: v for k, v in row.items() if not k.startswith("_")}


def single_run(scenario, fig, result, vision, ff, wall_s: float, ident) -> dict:
    """One run's document; "_trace" and "_ff_row" are kept for plots and pairing."""
    from irtrack.closedloop.experiments.cases import steady_trace

    out = fig.as_dict()
    out.update(sensor=scenario.sensor, duration_s=scenario.total_s,
               disturbance_s=[scenario.disturbance_on_s,
                              min(scenario.disturbance_off_s, scenario.total_s)]
               if scenario.disturbed else None,
               wall_s=wall_s, identification=ident.as_dict(), faults=list(scenario.faults),
               dark_camera={"camera": scenario.dark_camera, "from_s": scenario.dark_at_s}
               if scenario.dark_camera else None)
    if vision is not None:
        out.update(asdict(vision))
    if ff is not None:
        out["ff_rms_mm"] = ff.rms_mm
        out["rms_improvement_pct"] = improvement_percent(ff.rms_mm, fig.rms_mm)
        out["_ff_row"] = ff.as_dict()
    out["timing"] = result.timing
    out["_trace"] = steady_trace(scenario, result)
    return out


def over_seeds_doc(base, runs: list[dict]) -> dict:
    """Means, standard deviations and 95 % intervals of the runs' metrics (one cell)."""
    rows = [public(r) for r in runs] + [r["_ff_row"] for r in runs if "_ff_row" in r]
    cell = next(c for c in aggregate(rows) if c["controller"] == base.controller)
    doc = dict(cell)
    doc.update(sensor=base.sensor, runs=[public(r) for r in runs],
               identification=runs[0]["identification"])
    return doc


def plot_rows(runs: list[dict]) -> list[dict]:
    """Rows for plots.plot_loops: each run (with its trace) and its FF comparison."""
    return [r for r in runs] + [r["_ff_row"] for r in runs if "_ff_row" in r]


def print_single(scenario, doc: dict) -> None:
    print(CONTROLLER_LABELS[scenario.controller])
    window = (f"disturbed {doc['disturbance_s'][0]:.1f}-{doc['disturbance_s'][1]:.1f} s"
              if doc["disturbance_s"] else "undisturbed")
    print(f"omega {scenario.omega_rad_s:g} rad/s, A {scenario.amplitude_mm:g} mm, {window}, "
          f"sensor {scenario.sensor}, seed {scenario.seed}, {scenario.total_s:.1f} s simulated "
          f"in {doc['wall_s']:.1f} s")
    print(f"W_b {doc['W_b_mm']:.3f} mm   L_b {doc['L_b_mm']:.3f} mm (ideal "
          f"{2 * math.sqrt(2) * scenario.amplitude_mm:.3f})   RMS {doc['rms_mm']:.3f} mm")
    if "ff_rms_mm" in doc:
        print(f"FF on the same case: RMS {doc['ff_rms_mm']:.3f} mm -> improvement "
              f"{doc['rms_improvement_pct']:.1f} %")
    print(f"measurement age at control time: mean {1e3 * doc['mean_age_s']:.2f} ms, max "
          f"{1e3 * doc['max_age_s']:.2f} ms; processing {1e3 * doc['mean_processing_s']:.2f} ms")
    ident = doc["identification"]
    gain = np.diag(np.asarray(ident["static_gain_mm_per_deg"]))
    print(f"identified through the {ident['sensor']} sensor: static gain "
          f"{gain[0]:.4f} / {gain[1]:.4f} mm/deg, backlash "
          f"{ident['backlash_deg'][0]:.2f} / {ident['backlash_deg'][1]:.2f} deg")
    faults = list(doc.get("faults") or ())
    if doc.get("dark_camera"):
        dark = doc["dark_camera"]
        faults.append(f"{dark['camera']} dark from {dark['from_s']:g} s (--dark-camera)")
    if faults:
        print(f"faults: {', '.join(faults)}; {doc['held_samples']} samples held")
    if "latency_ms_p50" in doc:
        _print_vision(doc)
    for event in doc.get("camera_events", ()):
        if event["action"] == "re-estimated":
            print(f"camera {event['camera']} re-estimated at {event['reported_s']:.3f} s:"
                  f" turned {event['rotation_deg']:.3f} deg, residual"
                  f" {event['rms_before_px']:.2f} -> {event['rms_after_px']:.3f} px")
            continue
        print(f"camera {event['camera']} moved since its calibration: reported at "
              f"{event['reported_s']:.3f} s (median residual {event['residual_px']:.2f} px),"
              f" {event['action']}")


def _print_vision(v: dict) -> None:
    """The vision part of the summary table."""
    d = v["delay_ms"]
    rows = [
        ("real-time factor (sim s / wall s)", f"{v['rtf']:.2f}"),
        ("host latency images -> z, P50 / P99", f"{v['latency_ms_p50']:.2f} / "
                                                 f"{v['latency_ms_p99']:.2f} ms"),
        ("  its scheduling", v.get("latency_priority", "normal")),
        ("vision z error vs truth (RMS, all / controlled)",
         f"{v['measurement_rms_error_mm']:.4f} / "
         f"{v['measurement_rms_error_controlled_mm']:.4f} mm"),
        ("markers labeled per frame set", f"{100 * v['labeled_fraction']:.2f} %"),
        ("mean reprojection error", f"{v['mean_reprojection_px']:.3f} px"),
        ("delay: exposure midpoint -> end", f"{d['exposure_midpoint']:.2f} ms"),
        ("delay: camera transfer", f"{d['transfer']:.2f} ms"),
        ("delay: host processing (P50)", f"{d['processing_p50']:.2f} ms"),
        ("link period (ZOH)", f"{d['link_period']:.2f} ms"),
    ]
    width = max(len(k) for k, _ in rows)
    for k, val in rows:
        print(f"  {k:<{width}}  {val}")


def print_over_seeds(base, doc: dict) -> None:
    print(CONTROLLER_LABELS[base.controller])
    print(f"omega {base.omega_rad_s:g} rad/s, A {base.amplitude_mm:g} mm, sensor {base.sensor},"
          f" {seeds_text(doc['seeds'])}")
    print(f"  {'seed':>6} {'W_b mm':>8} {'L_b mm':>8} {'RMS mm':>8}")
    for r in doc["runs"]:
        print(f"  {r['seed']:>6} {r['W_b_mm']:8.3f} {r['L_b_mm']:8.3f} {r['rms_mm']:8.3f}")
    names = list(METRICS) + (["rms_improvement_pct"] if "rms_improvement_pct" in doc else [])
    for name in names:
        lo, hi = doc[f"{name}_ci95"]
        interval = (f"95 % interval [{lo:.3f}, {hi:.3f}]" if math.isfinite(lo) else
                    f"no 95 % interval from {doc[f'{name}_n']} runs (needs"
                    f" {MIN_RUNS_FOR_CI})")
        print(f"  {name:<20} mean {doc[name]:8.3f}   {interval}")


def seeds_text(seeds) -> str:
    """The seeds as the JSON names them: 'seeds 0-9 (n_seeds 10)', 'seed 3 (n_seeds 1)'."""
    seeds = list(seeds)
    span = f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else f"{seeds[0]}"
    return f"seed{'s' if len(seeds) > 1 else ''} {span} (n_seeds {len(seeds)})"


def table_doc(cells, rows, controllers, params, base, seeds, idents) -> dict:
    gains = np.array([i.static_gain_mm_per_deg for i in idents])
    backlash = np.array([i.backlash_deg for i in idents])
    return {
        "grid": cells,
        "runs": [public(r) for r in rows],
        "controllers": {c: CONTROLLER_LABELS[c] for c in controllers},
        "paper": {
            "table_I": PAPER_TABLE_I,
            "table_II": [{"omega": w, "disturbed": d, "ff": v[0], "imndi": v[1],
                          "improvement": v[2]} for (w, d), v in PAPER_TABLE_II.items()],
        },
        "L_b_form": "reach: sqrt(2) (min(max y, A) - max(min y, -A)), SPEC.md section 4",
        "identification": {"sensor": base.sensor,
                           "static_gain_mm_per_deg": gains.mean(axis=0).tolist(),
                           "backlash_deg": backlash.mean(axis=0).tolist(),
                           "per_setup": [i.as_dict() for i in idents]},
        "plant": params.__dict__,
        "sensor": base.sensor,
        "seeds": list(seeds),
        "n_seeds": len(seeds),
    }


def print_table(cells, controllers, n_runs: int, wall_s: float, base, seeds) -> None:
    print(format_tables(cells, controllers))
    print(f"\n{n_runs} runs in {wall_s:.0f} s (sensor {base.sensor}, {seeds_text(seeds)})")


def identification_doc(res, sensor: str) -> dict:
    return {"sensor": sensor, "identify_on_s": res.identify_on_s,
            "windows": [{"t0_s": a, "t1_s": b, "rms_eps_mm": res.rms_error_mm(a, b)}
                        for a, b in IDENTIFICATION_WINDOWS_S if b <= res.t_s[-1] + 1e-9]}


def print_identification(doc: dict) -> None:
    print(f"open-loop identification through the {doc['sensor']} sensor: 20 deg, omega swept"
          " 0.2 pi -> 4 pi rad/s, RLS (N=50, gamma=0.99995, Cov0=1e3 I) on at"
          f" {doc['identify_on_s']:g} s")
    for w in doc["windows"]:
        print(f"  RMS one-step prediction error {w['t0_s']:4.1f}-{w['t1_s']:4.1f} s: "
              f"{w['rms_eps_mm']:.4f} mm")


def print_literal(rows: list[dict]) -> None:
    for row in rows:
        print(json.dumps({k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                          for k, v in row.items()}))
