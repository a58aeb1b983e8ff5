"""The rows of a campaign with a fault axis: what its task measures and how rows are assembled.

A run's task (task.run_task) is fault_campaign.run_fault on the run's scenario and fault: its
row holds the run's identity, ``fault`` (the spec, "none" for the nominal run), the plant's
parameters and the run's figures (``METRICS``: fault_campaign.RUN_FIELDS, as in
``irtrack-run --faults``' JSON; detected and detect_delay_s are null for a fault that need not
be detected, error null for a run that did not crash). What is measured against the nominal run
(``RELATIVE``: nominal_rms_mm, degradation_pct) is no part of a task, which would then depend on
another: ``with_degradation(rows)`` adds it when the rows are assembled (store.ResultStore.table),
pairing each run with the nominal run of its cell and controller (same plant, sensor, omega,
disturbance and seeds); NaN while that nominal run is missing.
"""

from __future__ import annotations

import math

from irtrack.closedloop.experiments.fault_campaign import RUN_FIELDS, degradation_pct
from irtrack.closedloop.sweep.campaign import NO_FAULT

IDENTITY = [("fault", "str")]
_KINDS = {"name": "str", "transient": "bool", "crashed": "bool", "detected": "bool?",
          "detect_delay_s": "float?", "held_samples": "int", "error": "str?"}
# (name, kind): kind in str | int | float | bool, "?" = may be null
METRICS = [(n, _KINDS.get(n, "float")) for n in RUN_FIELDS]
RELATIVE = [("nominal_rms_mm", "float"), ("degradation_pct", "float")]


def _pair(row: dict) -> tuple[str, str]:
    return row["cell"], row["controller"]


def with_degradation(rows: list[dict]) -> list[dict]:
    """The rows, each with nominal_rms_mm and degradation_pct against the nominal run of its
    cell and controller (the nominal run's own: its RMS and 0)."""
    nominal = {_pair(r): r["rms_mm"] for r in rows if r["fault"] == NO_FAULT}
    out = []
    for r in rows:
        base = nominal.get(_pair(r), math.nan)
        out.append({**r, "nominal_rms_mm": base, "degradation_pct": degradation_pct(
            r["rms_mm"], base)})
    return out
