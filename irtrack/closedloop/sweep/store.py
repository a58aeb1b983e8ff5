"""The results file: one Parquet row per run, written as runs complete, read back to resume.

``ResultStore(path, campaign)`` reads what an earlier call wrote to ``path`` (refusing a file of
another campaign: its fingerprint is in the file's metadata), collects new rows with ``add``
(a run already there is kept once: runs are pure, a duplicate is the same row) and ``flush``es
the whole table, sorted by run index, through irtrack.records.file_safety.atomic_write: the
file on disk is always a complete, readable Parquet file (the old one or the new one), so a
killed sweep keeps every row flushed before it died. Flushes are throttled to one per
``flush_s``. The columns are
the campaign's (``schema(campaign)``: task.columns, and for a campaign with a fault axis the
columns measured against the nominal run, which the table assembles: fault_rows) and each
row's checksum (integrity.CHECKSUM).

Resuming proves what the file holds (integrity.read_verified: every row group read, every
row's checksum, no run index twice): the rows that hold are kept, the damaged ones are dropped
and their runs done again (``damage`` says what and how many), and the damaged file is kept
beside the new one as its .bak.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pyarrow as pa

from irtrack.closedloop.sweep import fault_rows
from irtrack.closedloop.sweep.campaign import Campaign
from irtrack.closedloop.sweep.integrity import (
    CHECKSUM,
    META_CAMPAIGN,
    META_CHECKSUMMED,
    META_FINGERPRINT,
    read_verified,
    row_checksum,
    write_results,
)
from irtrack.closedloop.sweep.task import columns
from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import atomic_write, check_output

_TYPES = {"str": pa.string(), "int": pa.int64(), "float": pa.float64(), "bool": pa.bool_()}


def schema(campaign: Campaign) -> pa.Schema:
    """The results file's columns for this campaign (a "?" kind is nullable, as every Arrow
    field is), the row's checksum last."""
    cols = columns(campaign) + (fault_rows.RELATIVE if campaign.has_faults else [])
    return pa.schema([(name, _TYPES[kind.rstrip("?")]) for name, kind in cols]
                     + [(CHECKSUM, pa.string())])


def read_results(path: str | Path) -> tuple[pa.Table, dict | None]:
    """(table, campaign doc or None) of a results file whose every row holds; ConfigError
    names a missing, unreadable or damaged file and the fix."""
    path = Path(path)
    verified = read_verified(path)
    if verified.damage and verified.campaign_doc is not None:  # else: not a results file
        more = len(verified.damage) - 1
        raise ConfigError(f"{path} is damaged: {verified.damage[0]}"
                          f"{f' (and {more} more)' if more else ''}; run irtrack-sweep on it"
                          " again (the same CAMPAIGN and --out) to redo the damaged runs")
    return verified.table, verified.campaign_doc


class ResultStore:
    """Rows of one campaign in one Parquet file (see the module docstring)."""

    def __init__(self, path: str | Path, campaign: Campaign, flush_s: float = 1.0,
                 inputs=()) -> None:
        self.path = check_output(path, "--out", inputs)
        self.campaign = campaign
        self.schema = schema(campaign)
        self._task_columns = [name for name, _ in columns(campaign)]
        self.flush_s = float(flush_s)
        self.rows: dict[int, dict] = {}
        self._checks: dict[int, str] = {}  # run index -> its row's checksum
        self.n_written = 0  # rows in the file on disk
        self.damage = ""  # what resuming found damaged and did about it ("" = nothing)
        self._keep_old = False  # keep the file found (damaged) as its backup at the 1st flush
        self._dirty = False
        self._last_flush = 0.0
        if self.path.exists():
            self._load()

    def _load(self) -> None:
        verified = read_verified(self.path, self.campaign.n_runs)
        theirs = verified.fingerprint
        if theirs != self.campaign.fingerprint:
            name = (verified.campaign_doc or {}).get("name")
            what = f"campaign '{name}'" if name else "no irtrack-sweep campaign"
            raise ConfigError(
                f"--out {self.path} holds {what} ({theirs[:12] or 'no fingerprint'}), not this"
                f" campaign '{self.campaign.name}' ({self.campaign.fingerprint[:12]}); give "
                "another --out (a results file resumes only the campaign that wrote it)")
        missing = [n for n in self._task_columns if verified.rows and n not in
                   next(iter(verified.rows.values()))]
        if missing:
            raise ConfigError(f"--out {self.path} lacks the columns {missing}; give another "
                              "--out")
        for index, row in verified.rows.items():  # the tasks' rows
            self.rows[index] = {n: row[n] for n in self._task_columns}
            self._checks[index] = row_checksum(self.rows[index], self._task_columns)
        self.n_written = len(verified.rows) + verified.n_damaged
        if verified.damage or not verified.checksummed:
            self._dirty = True  # rewritten whole (checksummed) at the first flush
        if verified.damage:
            self._keep_old = True
            self.damage = (f"--out {self.path} is damaged ({'; '.join(verified.damage)[:300]}):"
                           f" {verified.n_damaged} rows dropped, their runs are done again;"
                           f" the damaged file is kept as its .bak")

    @property
    def done(self) -> set[int]:
        return set(self.rows)

    def add(self, row: dict) -> bool:
        """Keep a row (True), or ignore a run already kept (False)."""
        index = int(row["index"])
        if index in self.rows:
            return False
        self.rows[index] = row
        self._checks[index] = row_checksum(self._normalised(row), self._task_columns)
        self._dirty = True
        return True

    def _normalised(self, row: dict) -> dict:
        """The row as the file gives it back (through the schema's types)."""
        task_schema = pa.schema([self.schema.field(n) for n in self._task_columns])
        return pa.Table.from_pylist([row], schema=task_schema).to_pylist()[0]

    def flush(self, force: bool = False) -> bool:
        """Write the file if rows were added (at most once per flush_s unless force)."""
        now = time.monotonic()
        if not self._dirty or (not force and now - self._last_flush < self.flush_s):
            return False
        table = self.table()

        atomic_write(self.path, lambda tmp: write_results(table, tmp), "--out",
                     backup=self._keep_old)
        self._keep_old = False
        self.n_written = table.num_rows
        self._dirty = False
        self._last_flush = now
        return True

    def table(self) -> pa.Table:
        """All rows, sorted by run index, with the campaign in the metadata (and, with a fault
        axis, each row's degradation against its nominal run: fault_rows.with_degradation)."""
        order = sorted(self.rows)
        rows = [self.rows[i] for i in order]
        if self.campaign.has_faults:
            rows = fault_rows.with_degradation(rows)
        rows = [dict(row, **{CHECKSUM: self._checks[i]}) for i, row in zip(order, rows,
                                                                             strict=True)]
        meta = {META_CAMPAIGN: json.dumps(self.campaign.doc, sort_keys=True).encode(),
                META_FINGERPRINT: self.campaign.fingerprint.encode(),
                META_CHECKSUMMED: json.dumps(self._task_columns).encode()}
        return pa.Table.from_pylist(rows, schema=self.schema.with_metadata(meta))
