"""The catalogue on disk: an append-only journal of Parquet parts, and the
published tables (Parquet and DuckDB) rebuilt from it.

Layout of a catalogue folder::

    catalogue.duckdb        tables files, cycles, paths, cells (rebuilt from the Parquet below)
    files.parquet           one row per distinct content (hash), all paths listed
    cycles.parquet          one row per cycle of every file read
    paths.parquet           one row per path seen: path, hash, size, mtime
    cells.parquet           one row per characterised cell (with --characterise)
    records/<root>/<tree>/<name>.bdf.parquet   the records, folder tree mirrored
    cells/<cell id>/parameters.json ...        characterisation outputs
    journal/NNNNNNNN-chunk.parquet             work in progress (and history until compacted)
    catalogue.json          what was published, from which journal part

Why a journal: every chunk of results is one Parquet part written to a
temporary name and renamed, so a run killed at any instant (SIGKILL
included) leaves whole parts only; a rerun reads them back, skips what they
hold and carries on.  Rows are keyed by content hash and later parts win, so
nothing is ever counted twice.  A compaction writes the whole state as one
``NNNNNNNN-snapshot.parquet`` and then deletes the older parts; parts older
than the newest snapshot are ignored, so a kill during the deletion is
harmless too.  The published tables are rewritten (each atomically) only
when the journal moved on.
"""
from __future__ import annotations

import json
import logging
import os
import re
from pathlib import Path
from typing import Any, Iterable

import pyarrow as pa
import pyarrow.compute  # noqa: F401  (pa.compute)
import pyarrow.parquet as pq

from .._io import atomic_path, write_text_atomic
from ..characterisation.cycles import CYCLE_COLUMNS
from ..errors import OutputError

_log = logging.getLogger("cyclerkit")

_PART = re.compile(r"^(\d{8})-(chunk|snapshot|cycles)\.parquet$")
SCHEMA_VERSION = 1

_CYCLE_TYPES = {c: (pa.int64() if c in ("cycle", "n_rows") else pa.float64()) for c in CYCLE_COLUMNS}
PATH_STRUCT = pa.struct([("path", pa.string()), ("size_bytes", pa.int64()), ("mtime_ns", pa.int64()),
                         ("output", pa.string())])

#: Catalogue ``files`` columns (published), in order, with their Arrow types.
FILE_FIELDS: list[tuple[str, pa.DataType]] = [
    ("path", pa.string()), ("hash", pa.string()), ("paths", pa.list_(pa.string())), ("n_paths", pa.int32()),
    ("size_bytes", pa.int64()), ("status", pa.string()), ("error", pa.string()), ("format", pa.string()),
    ("cycler", pa.string()), ("software_version", pa.string()), ("channel", pa.string()),
    ("cell_id", pa.string()), ("start_time_utc", pa.string()), ("duration_s", pa.float64()),
    ("n_rows", pa.int64()), ("sampling_median_s", pa.float64()), ("temperature_min_C", pa.float64()),
    ("temperature_max_C", pa.float64()), ("n_cycles", pa.int32()), ("cycle_source", pa.string()),
    ("warnings", pa.list_(pa.string())), ("n_warnings", pa.int32()), ("output", pa.string()),
]
_JOURNAL_SCHEMA = pa.schema([("key", pa.string()), ("deleted", pa.bool_())]
                            + [f for f in FILE_FIELDS if f[0] not in ("paths", "n_paths", "n_warnings")]
                            + [("path_stats", pa.list_(PATH_STRUCT))])
#: A journal cycles part: the per-cycle rows of the files of one chunk, by key.
CYCLES_SCHEMA = pa.schema([("key", pa.string())] + list(_CYCLE_TYPES.items()))


# ------------------------------------------------------------------------------ journal

def _parts(folder: Path) -> list[tuple[int, str, Path]]:
    out = []
    jdir = folder / "journal"
    if jdir.is_dir():
        for p in jdir.iterdir():
            m = _PART.match(p.name)
            if m:
                out.append((int(m.group(1)), m.group(2), p))
    return sorted(out)


def _journal_row(row: dict[str, Any]) -> dict[str, Any]:
    out = {name: row.get(name) for name in _JOURNAL_SCHEMA.names}
    out["deleted"] = bool(row.get("deleted", False))
    out["path_stats"] = [{"path": p, "size_bytes": s.get("size_bytes"), "mtime_ns": s.get("mtime_ns"),
                          "output": s.get("output")} for p, s in sorted(row.get("path_stats", {}).items())]
    return out


def _from_journal(rec: dict[str, Any]) -> dict[str, Any]:
    rec = dict(rec)
    rec["path_stats"] = {s["path"]: {"size_bytes": s["size_bytes"], "mtime_ns": s["mtime_ns"],
                                     "output": s.get("output")} for s in rec.get("path_stats") or []}
    rec["warnings"] = rec.get("warnings") or []
    return rec


def cycles_table(items: Iterable[tuple[str, dict[str, list]]]) -> pa.Table:
    """Journal cycles rows from ``(key, {column: values})`` pairs (the workers' columnar cycles)."""
    keys: list[str] = []
    cols: dict[str, list] = {c: [] for c in CYCLE_COLUMNS}
    for key, cyc in items:
        n = len(cyc.get("cycle", []))
        keys.extend([key] * n)
        for c in CYCLE_COLUMNS:
            cols[c].extend(cyc.get(c, [None] * n))
    return pa.table({"key": keys, **cols}, schema=CYCLES_SCHEMA)


class Journal:
    """The append-only part files of one catalogue folder.

    A chunk is two parts of one sequence number: ``NNNNNNNN-cycles.parquet``
    (per-cycle rows, written first) and ``NNNNNNNN-chunk.parquet`` (file rows:
    the commit).  A cycles part without its chunk is ignored.  The per-cycle
    rows stay on disk: the state held in memory is one small row per file.
    """

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder)
        parts = _parts(self.folder)
        self.seq = parts[-1][0] if parts else 0

    def _live(self) -> list[tuple[int, str, Path]]:
        parts = _parts(self.folder)
        snaps = [seq for seq, kind, _ in parts if kind == "snapshot"]
        first = max(snaps) if snaps else 0
        committed = {seq for seq, kind, _ in parts if kind in ("chunk", "snapshot")}
        return [(seq, kind, p) for seq, kind, p in parts if seq >= first and seq in committed]

    def load(self) -> dict[str, dict[str, Any]]:
        """State: key -> row (later parts win; tombstones remove; parts older
        than the newest snapshot ignored; an unreadable part is skipped with a
        warning, its files are then processed again)."""
        state: dict[str, dict[str, Any]] = {}
        for seq, kind, path in self._live():
            if kind == "cycles":
                continue
            try:
                rows = pq.read_table(path).to_pylist()
            except Exception as exc:  # noqa: BLE001 - a damaged part only costs re-processing
                _log.warning(f"warning: {path}: unreadable journal part ignored ({exc}); its files are redone")
                continue
            for rec in rows:
                if rec.get("deleted"):
                    state.pop(rec["key"], None)
                else:
                    state[rec["key"]] = _from_journal(rec)
        return state

    def cycles(self, keys: Iterable[str]) -> pa.Table:
        """The per-cycle rows of *keys* (each key's from the newest part that has it)."""
        wanted = set(keys)
        taken: set[str] = set()
        tables = []
        for seq, kind, path in reversed(self._live()):
            if kind != "cycles":
                continue
            try:
                t = pq.read_table(path)
            except Exception as exc:  # noqa: BLE001
                _log.warning(f"warning: {path}: unreadable journal part ignored ({exc})")
                continue
            here = [k for k in pa.compute.unique(t["key"]).to_pylist() if k in wanted and k not in taken]
            if not here:
                continue
            taken.update(here)
            tables.append(t.filter(pa.compute.is_in(t["key"], value_set=pa.array(here, pa.string()))))
        if not tables:
            return CYCLES_SCHEMA.empty_table()
        return pa.concat_tables(tables[::-1])

    def _write(self, table: pa.Table, kind: str, seq: int) -> Path:
        target = self.folder / "journal" / f"{seq:08d}-{kind}.parquet"
        try:
            with atomic_path(target) as tmp:
                pq.write_table(table, tmp, compression="zstd")
        except OSError as exc:
            raise OutputError(f"{target}: cannot write the catalogue journal: {exc.strerror or exc}") from exc
        return target

    def _commit(self, rows: Iterable[dict[str, Any]], cycles: pa.Table | None, kind: str) -> Path:
        self.seq += 1
        if cycles is not None and cycles.num_rows:
            self._write(cycles, "cycles", self.seq)
        table = pa.Table.from_pylist([_journal_row(r) for r in rows], schema=_JOURNAL_SCHEMA)
        return self._write(table, kind, self.seq)

    def append(self, rows: Iterable[dict[str, Any]], cycles: pa.Table | None = None) -> Path:
        """Write one chunk: changed rows (tombstones: ``{"key": k, "deleted": True}``)
        and the per-cycle rows of the new keys (:func:`cycles_table`)."""
        return self._commit(rows, cycles, "chunk")

    def compact(self, state: dict[str, dict[str, Any]]) -> None:
        """Write *state* (and its cycles) as a snapshot, then delete the parts it supersedes."""
        parts = _parts(self.folder)
        if len(parts) <= 2 and all(kind in ("snapshot", "cycles") for _, kind, _ in parts) and \
                len({seq for seq, _, _ in parts}) <= 1:
            return
        self._commit(state.values(), self.cycles(state), "snapshot")
        for seq, _, path in parts:
            if seq < self.seq:
                try:
                    path.unlink()
                except OSError:
                    pass


# ------------------------------------------------------------------------------ published tables

def _files_table(state: dict[str, dict[str, Any]]) -> pa.Table:
    rows = []
    for r in state.values():
        paths = sorted(r["path_stats"]) or [r["path"]]
        out = {name: r.get(name) for name, _ in FILE_FIELDS}
        out.update(path=paths[0], paths=paths, n_paths=len(paths), n_warnings=len(r.get("warnings") or []))
        rows.append(out)
    rows.sort(key=lambda x: x["path"])
    t = pa.Table.from_pylist(rows, schema=pa.schema(FILE_FIELDS))
    i = t.schema.get_field_index("start_time_utc")
    return t.set_column(i, pa.field("start_time_utc", pa.timestamp("us", tz="UTC")),
                        pa.compute.cast(t["start_time_utc"], pa.timestamp("us", tz="UTC")))


def _cycles_published(state: dict[str, dict[str, Any]], cyc: pa.Table) -> pa.Table:
    """The published ``cycles`` table: journal cycles with path, hash and cell id, by path."""
    keys = sorted(state, key=lambda k: min(state[k]["path_stats"] or [state[k]["path"]]))
    idx = pa.compute.index_in(cyc["key"], value_set=pa.array(keys, pa.string()))
    paths = pa.array([min(state[k]["path_stats"] or [state[k]["path"]]) for k in keys], pa.string())
    hashes = pa.array([state[k].get("hash") for k in keys], pa.string())
    cells = pa.array([state[k].get("cell_id") for k in keys], pa.string())
    # keys are in path order: sorting by (key index, row number) orders by path, cycles kept in file order
    order = pa.compute.sort_indices(pa.table({"i": idx, "r": pa.array(range(cyc.num_rows), pa.int64())}),
                                    sort_keys=[("i", "ascending"), ("r", "ascending")])
    idx = idx.take(order)
    cyc = cyc.take(order)
    cols = {"path": paths.take(idx), "hash": hashes.take(idx), "cell_id": cells.take(idx)}
    cols.update({c: cyc[c] for c in CYCLE_COLUMNS})
    schema = pa.schema([("path", pa.string()), ("hash", pa.string()), ("cell_id", pa.string())]
                       + list(_CYCLE_TYPES.items()))
    return pa.table(cols, schema=schema)


def _paths_table(state: dict[str, dict[str, Any]]) -> pa.Table:
    rows = [{"path": p, "hash": r.get("hash"), "size_bytes": s.get("size_bytes"), "mtime_ns": s.get("mtime_ns")}
            for r in state.values() for p, s in r["path_stats"].items()]
    rows.sort(key=lambda x: x["path"])
    return pa.Table.from_pylist(rows, schema=pa.schema([("path", pa.string()), ("hash", pa.string()),
                                                        ("size_bytes", pa.int64()), ("mtime_ns", pa.int64())]))


def _write_parquet(table: pa.Table, target: Path) -> None:
    try:
        with atomic_path(target) as tmp:
            pq.write_table(table, tmp, compression="zstd")
    except OSError as exc:
        raise OutputError(f"{target}: cannot write: {exc.strerror or exc}") from exc


TABLES = ("files", "cycles", "paths", "cells")


def build_duckdb(folder: Path) -> Path:
    """(Re)build ``catalogue.duckdb`` from the published Parquet tables, atomically."""
    import duckdb
    target = folder / "catalogue.duckdb"
    with atomic_path(target) as tmp:
        tmp.unlink()  # DuckDB creates its own file
        con = duckdb.connect(str(tmp))
        try:
            for name in TABLES:
                src = folder / f"{name}.parquet"
                if src.exists():
                    con.execute(f"CREATE TABLE {name} AS SELECT * FROM read_parquet(?)", [str(src)])
            if (folder / "files.parquet").exists():
                con.execute("CREATE VIEW records AS SELECT path, output, cell_id, format, n_cycles FROM files "
                            "WHERE status = 'ok'")
            con.execute("CHECKPOINT")
        finally:
            con.close()
    wal = Path(str(target) + ".wal")
    if wal.exists():
        wal.unlink()
    return target


def publish(folder: Path, state: dict[str, dict[str, Any]], journal: Journal,
            cells: pa.Table | None = None) -> None:
    """Write the Parquet tables, the DuckDB database and ``catalogue.json``
    from *state* and the journal's cycles, and delete records no row refers to
    (left by a killed run)."""
    journal_seq = journal.seq
    _write_parquet(_files_table(state), folder / "files.parquet")
    _write_parquet(_cycles_published(state, journal.cycles(state)), folder / "cycles.parquet")
    _write_parquet(_paths_table(state), folder / "paths.parquet")
    if cells is not None:
        _write_parquet(cells, folder / "cells.parquet")
    build_duckdb(folder)
    collect_garbage(folder, {r["output"] for r in state.values() if r.get("output")})
    write_text_atomic(folder / "catalogue.json", json.dumps({
        "schema_version": SCHEMA_VERSION, "journal_seq": journal_seq, "files": len(state),
        "tables": [t for t in TABLES if (folder / f"{t}.parquet").exists()]}, indent=2) + "\n")


def published_seq(folder: Path) -> int | None:
    """Journal part the published tables were built from (None: never published)."""
    try:
        info = json.loads((folder / "catalogue.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not all((folder / f"{t}.parquet").exists() for t in info.get("tables", [])) or \
            not (folder / "catalogue.duckdb").exists():
        return None
    return info.get("journal_seq")


def collect_garbage(folder: Path, referenced: set[str]) -> int:
    """Delete ``records/**/*.bdf.parquet`` that no catalogue row refers to."""
    rec = folder / "records"
    n = 0
    if not rec.is_dir():
        return 0
    for p in rec.rglob("*.bdf.parquet"):
        if p.relative_to(folder).as_posix() not in referenced:
            try:
                p.unlink()
                n += 1
            except OSError:
                pass
    return n


def remove_stale_temporaries(folder: Path) -> int:
    """Delete temporaries (``.name.XXXX.tmp``) a killed run left (call under the lock)."""
    n = 0
    for sub in (folder, folder / "journal", folder / "records", folder / "cells"):
        if not sub.is_dir():
            continue
        # ".*.tmp*": DuckDB may leave a write-ahead log beside its temporary (".x.tmp.wal")
        it = sub.rglob(".*.tmp*") if sub.name in ("records", "cells") else sub.glob(".*.tmp*")
        for p in it:
            try:
                p.unlink()
                n += 1
            except OSError:
                pass
    return n


__all__ = ["Journal", "cycles_table", "publish", "published_seq", "build_duckdb", "collect_garbage", "remove_stale_temporaries",
           "FILE_FIELDS", "TABLES"]
