"""The results file: one Parquet row per run, written as runs complete, read back to resume.

``ResultStore(path, campaign)`` reads what an earlier call wrote to ``path`` (refusing a file of
another campaign: its fingerprint is in the file's metadata), collects new rows with ``add``
(a run already there is kept once: runs are pure, a duplicate is the same row) and ``flush``es
the whole table, sorted by run index, through irtrack.records.file_safety.atomic_write: the
file on disk is always a complete, readable Parquet file (the old one or the new one), so a
killed sweep keeps every row flushed before it died. Flushes are throttled to one per
``flush_s``. The columns are
the campaign's (``schema(campaign)``: task.columns, and for a campaign with a fault axis the
columns measured against the nominal run, which the table assembles: fault_rows).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from irtrack.closedloop.sweep import fault_rows
from irtrack.closedloop.sweep.campaign import Campaign
from irtrack.closedloop.sweep.task import columns
from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import atomic_write, check_output

_TYPES = {"str": pa.string(), "int": pa.int64(), "float": pa.float64(), "bool": pa.bool_()}
META_CAMPAIGN = b"irtrack.campaign"
META_FINGERPRINT = b"irtrack.fingerprint"


def schema(campaign: Campaign) -> pa.Schema:
    """The results file's columns for this campaign (a "?" kind is nullable, as every Arrow
    field is)."""
    cols = columns(campaign) + (fault_rows.RELATIVE if campaign.has_faults else [])
    return pa.schema([(name, _TYPES[kind.rstrip("?")]) for name, kind in cols])


def read_results(path: str | Path) -> tuple[pa.Table, dict | None]:
    """(table, campaign doc or None) of a results file; ConfigError names a bad file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:  # one open file: a sweep replacing it meanwhile is harmless
            table = pq.read_table(f)
    except FileNotFoundError:
        raise ConfigError(f"results file {path} does not exist; give the --out of an "
                          "irtrack-sweep run") from None
    except IsADirectoryError:
        raise ConfigError(f"results file {path} is a folder; give the --out file of an "
                          "irtrack-sweep run") from None
    except (pa.ArrowInvalid, OSError) as exc:
        raise ConfigError(f"{path} is not a readable Parquet file ({exc}); give the --out of an"
                          " irtrack-sweep run") from None
    meta = table.schema.metadata or {}
    doc = json.loads(meta[META_CAMPAIGN]) if META_CAMPAIGN in meta else None
    return table, doc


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
        self._dirty = False
        self._last_flush = 0.0
        if self.path.exists():
            self._load()

    def _load(self) -> None:
        table, _ = read_results(self.path)
        meta = table.schema.metadata or {}
        theirs = meta.get(META_FINGERPRINT, b"").decode()
        if theirs != self.campaign.fingerprint:
            name = json.loads(meta[META_CAMPAIGN]).get("name") if META_CAMPAIGN in meta else None
            what = f"campaign '{name}'" if name else "no irtrack-sweep campaign"
            raise ConfigError(
                f"--out {self.path} holds {what} ({theirs[:12] or 'no fingerprint'}), not this"
                f" campaign '{self.campaign.name}' ({self.campaign.fingerprint[:12]}); give "
                "another --out (a results file resumes only the campaign that wrote it)")
        missing = [n for n in self.schema.names if n not in table.column_names]
        if missing:
            raise ConfigError(f"--out {self.path} lacks the columns {missing}; give another "
                              "--out")
        for row in table.select(self._task_columns).to_pylist():  # the tasks' rows
            self.rows[int(row["index"])] = row

    @property
    def done(self) -> set[int]:
        return set(self.rows)

    def add(self, row: dict) -> bool:
        """Keep a row (True), or ignore a run already kept (False)."""
        index = int(row["index"])
        if index in self.rows:
            return False
        self.rows[index] = row
        self._dirty = True
        return True

    def flush(self, force: bool = False) -> bool:
        """Write the file if rows were added (at most once per flush_s unless force)."""
        now = time.monotonic()
        if not self._dirty or (not force and now - self._last_flush < self.flush_s):
            return False
        table = self.table()

        def write(tmp: Path) -> None:
            pq.write_table(table, tmp)

        atomic_write(self.path, write, "--out", backup=False)
        self._dirty = False
        self._last_flush = now
        return True

    def table(self) -> pa.Table:
        """All rows, sorted by run index, with the campaign in the metadata (and, with a fault
        axis, each row's degradation against its nominal run: fault_rows.with_degradation)."""
        rows = [self.rows[i] for i in sorted(self.rows)]
        if self.campaign.has_faults:
            rows = fault_rows.with_degradation(rows)
        meta = {META_CAMPAIGN: json.dumps(self.campaign.doc, sort_keys=True).encode(),
                META_FINGERPRINT: self.campaign.fingerprint.encode()}
        return pa.Table.from_pylist(rows, schema=self.schema.with_metadata(meta))
