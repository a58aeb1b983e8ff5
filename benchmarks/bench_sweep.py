"""Throughput of irtrack-sweep: campaign runs per minute on 1 and 2 local Dask workers.

The smoke campaign's runs (4 controllers x 2 omegas x disturbed or not x 2 backlash widths,
model sensor) over --replicates seeds, on a LocalCluster of N single-threaded worker
processes, timed from a warm cluster (workers started, the closed loop imported) to the last
row written; the cluster's start-up is reported apart. Each worker identifies each plant once
(as in a real sweep). The ratio of the 2-worker to the 1-worker rate is the scaling on this
machine; on a cluster the rate adds up over workers the same way, as runs share nothing but
the scheduler and the client's Parquet writer.

    .venv/bin/python benchmarks/bench_sweep.py [--workers 1 2] [--replicates 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import copy
import importlib
import os
import tempfile
import time
from pathlib import Path


def _warm() -> str:
    importlib.import_module("irtrack.closedloop.sweep.task")
    return "ok"


def measure(n_workers: int, replicates: int) -> dict:
    from irtrack.closedloop.sweep.campaign import Campaign, load_doc
    from irtrack.closedloop.sweep.execute import connect, run_sweep

    doc = copy.deepcopy(load_doc("smoke")[0])
    doc["name"], doc["replicates"] = "bench", replicates
    campaign = Campaign.from_doc(doc, "bench")
    t0 = time.perf_counter()
    with connect(workers=n_workers, dashboard="127.0.0.1:0") as client:
        client.run(_warm)
        startup_s = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            summary = run_sweep(campaign, Path(tmp) / "bench.parquet", client=client,
                                progress=False, log=lambda s: None)
    assert summary.n_new == campaign.n_runs and not summary.failures
    return {"workers": n_workers, "runs": summary.n_new, "wall_s": summary.wall_s,
            "runs_per_minute": summary.runs_per_minute, "cluster_startup_s": startup_s}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--replicates", type=int, default=2, help="seeds of the smoke campaign")
    p.add_argument("--json", type=Path, help="write the figures as JSON")
    args = p.parse_args()
    rows = [measure(n, args.replicates) for n in args.workers]
    base = rows[0]["runs_per_minute"]
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print("workers  runs  wall s  runs/min  speed-up  cluster start-up s")
    for r in rows:
        r["speedup"] = r["runs_per_minute"] / base
        print(f"{r['workers']:7d}  {r['runs']:4d}  {r['wall_s']:6.1f}  {r['runs_per_minute']:8.0f}"
              f"  {r['speedup']:8.2f}  {r['cluster_startup_s']:6.1f}")
    if args.json:
        from irtrack.io.files import write_json

        write_json(args.json, {"benchmark": "sweep", "campaign": "smoke",
                               "replicates": args.replicates, "cores": os.cpu_count(),
                               "load_1min": os.getloadavg()[0], "rows": rows}, "--json")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
