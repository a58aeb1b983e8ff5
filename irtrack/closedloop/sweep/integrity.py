"""What a results file proves it holds: each row's checksum, and a read of every row group.

Every row of a results file carries ``row_sha256``: the SHA-256 of its checksummed columns
(named in the file's metadata, ``META_CHECKSUMMED``) as canonical JSON, and the file is
written with Parquet's page checksums. ``read_verified(path)`` reads every row group (the
pages' checksums verified) and every row's checksum, and returns the rows that hold together
with what was damaged (row groups that cannot be read, rows whose checksum does not match,
run indexes found more than once): a file whose footer is intact but whose data is not is
never taken for finished. Imports pyarrow alone, so that the resume check of irtrack-sweep
loads none of the closed loop.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from irtrack.records.errors import ConfigError, one_line

CHECKSUM = "row_sha256"
META_CAMPAIGN = b"irtrack.campaign"
META_FINGERPRINT = b"irtrack.fingerprint"
META_CHECKSUMMED = b"irtrack.checksummed"  # JSON list of the columns each row's checksum covers
ROW_GROUP_ROWS = 256  # damage to one row group costs at most this many runs
# what pyarrow raises on a damaged file (MemoryError: a garbled length asking for EiB)
READ_ERRORS = (pa.ArrowException, OSError, ValueError, MemoryError, EOFError)


def row_checksum(row: dict, names: list[str]) -> str:
    """SHA-256 (hex) of the values of `names` in `row`, as canonical JSON (floats by repr)."""
    text = json.dumps([row.get(n) for n in names], separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass
class Verified:
    """A results file as read and checked: its metadata, the rows that hold (by run index,
    those found more than once left out), the table read and what was damaged, each as a
    phrase."""

    metadata: dict
    rows: dict[int, dict] = field(default_factory=dict)
    damage: list[str] = field(default_factory=list)
    n_damaged: int = 0  # rows lost to damage (unreadable, bad checksum, duplicated)
    checksummed: bool = True  # False: a file written before rows carried checksums
    table: pa.Table | None = None  # the readable row groups, as read

    @property
    def fingerprint(self) -> str:
        return self.metadata.get(META_FINGERPRINT, b"").decode(errors="replace")

    @property
    def campaign_doc(self) -> dict | None:
        text = self.metadata.get(META_CAMPAIGN)
        try:
            return json.loads(text) if text else None
        except ValueError:
            return None


def open_results(path: str | Path) -> pq.ParquetFile:
    """The Parquet file at `path`, its footer read; ConfigError names a missing or unreadable
    file in one line."""
    path = Path(path)
    try:
        return pq.ParquetFile(path, page_checksum_verification=True)
    except FileNotFoundError:
        raise ConfigError(f"results file {path} does not exist; give the --out of an "
                          "irtrack-sweep run") from None
    except IsADirectoryError:
        raise ConfigError(f"results file {path} is a folder; give the --out file of an "
                          "irtrack-sweep run") from None
    except READ_ERRORS as exc:
        raise ConfigError(f"{path} is not a readable Parquet file ({one_line(exc)}); give the"
                          " --out of an irtrack-sweep run, or move the file away to start"
                          " again") from None


def read_verified(path: str | Path, n_runs: int | None = None) -> Verified:
    """Every row group and row of a results file checked (see the module docstring); rows
    with an index outside 0..n_runs-1 (when given) count as damaged."""
    pf = open_results(path)  # one open file: a sweep replacing it meanwhile is harmless
    meta = dict(pf.schema_arrow.metadata or {})
    out = Verified(meta)
    try:
        names = json.loads(meta.get(META_CHECKSUMMED, b"null"))
    except ValueError:
        names = None
    out.checksummed = CHECKSUM in pf.schema_arrow.names and isinstance(names, list)
    rows: list[dict] = []
    tables: list[pa.Table] = []
    bad_groups, lost = [], 0
    for g in range(pf.metadata.num_row_groups):
        try:
            tables.append(pf.read_row_group(g))
            rows += tables[-1].to_pylist()
        except READ_ERRORS as exc:
            n = pf.metadata.row_group(g).num_rows
            bad_groups.append(f"row group {g} ({n} rows): {one_line(exc)}")
            lost += n
    if bad_groups:
        out.damage.append(f"{len(bad_groups)} of {pf.metadata.num_row_groups} row groups"
                          f" unreadable ({'; '.join(bad_groups)[:200]})")
    good = []
    for row in rows:
        index = row.get("index")
        if out.checksummed and row.get(CHECKSUM) != row_checksum(row, names):
            lost += 1
            out.damage.append(f"run {index}: checksum does not match its values")
        elif not isinstance(index, int) or (n_runs is not None and not 0 <= index < n_runs):
            lost += 1
            out.damage.append(f"a row with run index {index!r} outside the campaign")
        else:
            good.append(row)
    count = Counter(row["index"] for row in good)
    twice = sorted(i for i, c in count.items() if c > 1)
    if twice:
        lost += sum(count[i] for i in twice)
        copies = "; ".join(f"run {i}, {count[i]} copies" for i in twice[:5])
        out.damage.append(f"{len(twice)} run key{'s' if len(twice) > 1 else ''} found more than"
                          f" once ({copies}{'; ...' if len(twice) > 5 else ''})")
    out.rows = {row["index"]: row for row in good if count[row["index"]] == 1}
    out.table = pa.concat_tables(tables) if tables else pf.schema_arrow.empty_table()
    out.n_damaged = lost
    return out


def write_results(table: pa.Table, tmp: Path) -> None:
    """Write a results table (its rows checksummed) with Parquet's page checksums."""
    pq.write_table(table, tmp, row_group_size=ROW_GROUP_ROWS, write_page_checksum=True)
