"""``batch()``: an archive of cycler exports into a catalogue folder.

Steps: find the files (:mod:`.discover`), skip those whose path, size and
modification time are already catalogued, send the rest to the executor
(:mod:`.executors`; at most two tasks per worker in flight, so memory stays
at one record per worker), merge each returned row into the state by content
hash, append the changed rows to the journal every chunk (:mod:`.store`),
optionally characterise cells (:mod:`.cells`), then publish the tables.
"""
from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import shutil
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

from .._progress import ProgressCallback, report
from ..errors import ConfigError, DataError, OutputError, UsageError
from . import store
from .discover import sniff, walk
from .executors import make_executor
from .work import output_name, process_file

_log = logging.getLogger("cyclerkit")


@dataclass
class Task:
    path: str       # absolute path as walked (links not resolved)
    output: str     # record path relative to the catalogue folder
    attempts: int = 0


@dataclass
class Catalogue:
    """A catalogue folder and what the last :func:`batch` run did.

    Attributes
    ----------
    folder : Path
    done, skipped, failed, ignored : int
        Files read this run / already catalogued / that failed this run /
        not taken for cycler exports.
    cells_done, cells_failed : int
        Cells characterised this run (with ``characterise=``).
    seconds : float
        Wall time of the run.
    worker_peak_rss_MB : dict
        Peak resident memory of each worker process that read a file (MB), by pid.
    """

    folder: Path
    done: int = 0
    skipped: int = 0
    failed: int = 0
    ignored: int = 0
    cells_done: int = 0
    cells_failed: int = 0
    seconds: float = 0.0
    bytes_read: int = 0
    worker_peak_rss_MB: dict[int, float] = field(default_factory=dict)

    def table(self, name: str):
        """A published table (``files``, ``cycles``, ``paths``, ``cells``) as a DataFrame."""
        import pandas as pd
        p = self.folder / f"{name}.parquet"
        if name not in store.TABLES:
            raise UsageError(f"no catalogue table {name!r}; tables: {', '.join(store.TABLES)}")
        if not p.exists():
            return pd.DataFrame()
        return pd.read_parquet(p)

    @property
    def files(self):
        return self.table("files")

    @property
    def cycles(self):
        return self.table("cycles")

    @property
    def cells(self):
        return self.table("cells")

    def connect(self):
        """Read-only DuckDB connection to ``catalogue.duckdb``."""
        return connect(self.folder)

    def query(self, sql: str):
        """Run *sql* on the catalogue; returns a pandas DataFrame."""
        return query(self.folder, sql)

    def summary_line(self) -> str:
        line = f"{self.done} done, {self.skipped} skipped, {self.failed} failed"
        if self.cells_done or self.cells_failed:
            line += f"; cells: {self.cells_done} characterised, {self.cells_failed} failed"
        if self.ignored:
            line += f" ({self.ignored} other files ignored)"
        return line


def connect(folder: str | os.PathLike):
    """Read-only DuckDB connection to a catalogue folder's ``catalogue.duckdb``."""
    import duckdb
    db = Path(folder) / "catalogue.duckdb"
    if not db.exists():
        raise UsageError(f"{folder}: not a catalogue folder (no catalogue.duckdb); make one with 'cyclerkit batch'")
    try:
        return duckdb.connect(str(db), read_only=True)
    except duckdb.Error as exc:
        raise DataError(f"{db}: cannot open the catalogue database ({exc}); 'cyclerkit batch' with the same "
                        "folders rebuilds it") from None


def query(folder: str | os.PathLike, sql: str):
    """Run *sql* on the catalogue in *folder*; returns a pandas DataFrame."""
    import duckdb
    if not sql.strip():
        raise UsageError("query: the SQL is empty (e.g. \"select * from files limit 5\")")
    con = connect(folder)
    try:
        res = con.execute(sql)
        if res is None or res.description is None:
            raise UsageError(f"query: {sql!r} returns no table (a SELECT is expected)")
        return res.df()
    except duckdb.Error as exc:
        raise UsageError(f"SQL error: {exc}") from None
    finally:
        con.close()


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """One batch per catalogue folder at a time (the lock dies with the process).

    A run that fails before writing anything into a catalogue folder it created
    removes the folder again (a mistyped -o leaves no empty catalogue behind)."""
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # Windows: no advisory locks here
        yield
        return
    fh = open(folder / ".lock", "w")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise OutputError(f"{folder}: another cyclerkit batch is writing this catalogue") from None
        yield
    except BaseException:
        if created and {p.name for p in folder.iterdir()} <= {".lock"}:
            shutil.rmtree(folder, ignore_errors=True)
        raise
    finally:
        fh.close()


def _root_labels(roots: Sequence[Path]) -> dict[Path, str]:
    """Folder name under ``records/`` for each root (its name; with a short hash
    of its absolute path where two roots share a name)."""
    base = {r: (r.name if r.is_dir() else r.parent.name) or "root" for r in roots}
    counts: dict[str, int] = {}
    for b in base.values():
        counts[b] = counts.get(b, 0) + 1
    return {r: b if counts[b] == 1 else f"{b}-{hashlib.blake2b(str(r).encode(), digest_size=4).hexdigest()}"
            for r, b in base.items()}


class _Run:
    """State of one run: the catalogue rows, their path index, what changed."""

    def __init__(self, folder: Path, state: dict[str, dict[str, Any]]) -> None:
        self.folder = folder
        self.state = state
        self.by_path = {p: k for k, r in state.items() for p in r["path_stats"]}
        self.outputs = {r["output"]: k for k, r in state.items() if r.get("output")}
        self.changed: dict[str, dict[str, Any]] = {}
        self.new_cycles: dict[str, dict[str, list]] = {}  # key -> columnar cycles, until the next flush
        self.requeue: list[Task] = []

    def known(self, path: str, st: os.stat_result) -> dict[str, Any] | None:
        key = self.by_path.get(path)
        if key is None:
            return None
        s = self.state[key]["path_stats"].get(path, {})
        if s.get("size_bytes") == st.st_size and s.get("mtime_ns") == st.st_mtime_ns:
            return self.state[key]
        return None

    def output_for(self, path: str, wanted: str) -> str:
        owner = self.outputs.get(wanted)
        if owner is None or owner not in self.state or path in self.state[owner]["path_stats"] \
                or min(self.state[owner]["path_stats"], default=None) == path:
            return wanted
        tag = hashlib.blake2b(path.encode(), digest_size=4).hexdigest()
        return wanted[: -len(".bdf.parquet")] + f".{tag}.bdf.parquet"

    def _touch(self, key: str) -> None:
        self.changed[key] = self.state[key]

    def _drop(self, key: str) -> None:
        self.state.pop(key, None)
        self.changed[key] = {"key": key, "deleted": True}

    def _unlink(self, rel: str | None) -> None:
        if rel and rel not in self.outputs:
            with contextlib.suppress(OSError):
                (self.folder / rel).unlink()

    def merge(self, row: dict[str, Any], task: Task) -> None:
        """Fold one worker row into the state (dedup by hash; the record belongs
        to the smallest path, so the result does not depend on the order)."""
        key, path = row["key"], task.path
        cycles = row.pop("cycles", None) or {}
        stats = {"size_bytes": row.get("size_bytes"), "mtime_ns": row.get("mtime_ns"), "output": task.output}
        old_key = self.by_path.get(path)
        if old_key is not None and old_key != key and old_key in self.state:
            old = self.state[old_key]
            old["path_stats"].pop(path, None)
            if not old["path_stats"] or old.get("output") == task.output:
                # the content at this path changed: its old row goes; paths that
                # still hold the old content are read again (their record was here)
                for p, s in old["path_stats"].items():
                    self.by_path.pop(p, None)
                    self.requeue.append(Task(p, s.get("output") or task.output + ".dup"))
                if old.get("output") and self.outputs.get(old["output"]) == old_key:
                    self.outputs.pop(old["output"])
                self._drop(old_key)
            else:
                self._touch(old_key)
        rel_out = row.get("output")
        row["output"] = task.output if rel_out else None
        if key in self.state:
            ex = self.state[key]
            ex["path_stats"][path] = stats
            first = min(ex["path_stats"])
            if row["output"] and first == path and ex.get("output") != row["output"]:
                previous = ex.get("output")
                self.outputs.pop(previous, None)
                ex["output"] = row["output"]
                self.outputs[row["output"]] = key
                self._unlink(previous)
            elif row["output"] and row["output"] != ex.get("output"):
                self._unlink(row["output"])
            ex["path"] = first
        else:
            rec = {k: v for k, v in row.items() if k not in ("seconds", "peak_rss_MB", "pid")}
            rec["path_stats"] = {path: stats}
            self.state[key] = rec
            if cycles:
                self.new_cycles[key] = cycles
            if rec["output"]:
                self.outputs[rec["output"]] = key
        self.by_path[path] = key
        self._touch(key)


def batch(roots: str | os.PathLike | Sequence[str | os.PathLike], out: str | os.PathLike, *,
          jobs: int | None = None, scheduler: str | None = None, include: Sequence[str] | None = None,
          exclude: Sequence[str] | None = None, recursive: bool = True, characterise: str | os.PathLike | None = None,
          tz: str = "UTC", compression: str = "zstd", retry_failed: bool = False, chunk_files: int = 50,
          chunk_seconds: float = 30.0, progress: ProgressCallback | None = None) -> Catalogue:
    """Catalogue every cycler export under *roots* into the folder *out*.

    Parameters
    ----------
    roots
        Folders (walked recursively) or files.
    out
        Catalogue folder (created); see :mod:`cyclerkit.archive.store` for its layout.
    jobs
        Worker processes (default: the machine's cores; 1 runs in this process).
    scheduler
        ``tcp://HOST:PORT`` of a Dask scheduler, or ``"local"`` for a Dask
        LocalCluster of *jobs* workers (needs ``dask[distributed]``).
    include, exclude
        Shell globs on the path below a root or the file name.
    characterise
        ``"auto"`` (cells by the cell id in the files' metadata) or a TOML / CSV
        table of cells (:mod:`cyclerkit.archive.cells`): run :func:`cyclerkit.characterise`
        per cell and list each cell's parameters.json in the ``cells`` table.
    tz
        Time zone of naive timestamps in the files.
    compression
        Parquet codec of the records (default zstd: ~4x smaller than none).
    retry_failed
        Read again the files that failed in an earlier run (after an upgrade).
    chunk_files, chunk_seconds
        The journal gets a part every *chunk_files* results or *chunk_seconds*,
        whichever comes first (what a kill can lose).
    progress
        ``progress(label, done, total)`` over the files read this run.

    Returns
    -------
    Catalogue
    """
    t0 = time.perf_counter()
    # absolute: Dask workers on other machines write the records by this path
    folder = Path(os.path.abspath(out))
    roots = [Path(os.path.abspath(r)) for r in ([roots] if isinstance(roots, (str, os.PathLike)) else roots)]
    if not roots:
        raise UsageError("batch: no input folders given")
    missing = [str(r) for r in roots if not r.exists()]
    if missing:
        raise UsageError(f"batch: no such file or folder: {', '.join(missing)}")
    try:
        import zoneinfo
        zoneinfo.ZoneInfo(tz)
    except (ValueError, KeyError, zoneinfo.ZoneInfoNotFoundError):
        raise UsageError(f"--tz {tz!r}: not an IANA time zone (e.g. 'Europe/Berlin', 'UTC')") from None
    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs must be at least 1 (got {jobs})")
    if chunk_files < 1:
        raise UsageError(f"chunk_files must be at least 1 (got {chunk_files})")
    if scheduler and scheduler != "local" and "://" not in scheduler:  # before any file is read
        raise UsageError(f"--scheduler {scheduler!r}: expected tcp://HOST:PORT or 'local'")
    if characterise is not None and str(characterise) != "auto" and not Path(characterise).is_file():
        raise ConfigError(f"--characterise {characterise}: no such file (give 'auto' or a TOML / CSV table "
                          "of cells)")
    res = Catalogue(folder)
    with _locked(folder):
        store.remove_stale_temporaries(folder)
        journal = store.Journal(folder)
        run = _Run(folder, journal.load())
        labels = _root_labels(roots)
        tasks: deque[Task] = deque()
        for found in walk(roots, include=include, exclude=exclude, recursive=recursive):
            path = os.path.abspath(found.path)
            try:
                st = os.stat(path)
            except OSError:
                continue
            row = run.known(path, st)
            if row is not None and not (retry_failed and row.get("status") != "ok"):
                res.skipped += 1
                continue
            why = sniff(path)
            if why is not None:
                _log.debug(f"batch: skipping {path}: {why}")
                res.ignored += 1
                continue
            wanted = f"records/{labels[found.root]}/{output_name(found.relative)}"
            tasks.append(Task(path, run.output_for(path, wanted)))
        seq0 = journal.seq
        if tasks:
            _process(run, tasks, journal, res, jobs=jobs, scheduler=scheduler, tz=tz, compression=compression,
                     chunk_files=chunk_files, chunk_seconds=chunk_seconds, progress=progress)
        cells_table = None
        if characterise is not None:
            from .cells import characterise_cells
            cells_table = characterise_cells(folder, run.state, characterise, jobs=jobs, scheduler=scheduler,
                                             result=res, progress=progress)
        if journal.seq != seq0:
            journal.compact(run.state)
        if cells_table is not None or store.published_seq(folder) != journal.seq:
            store.publish(folder, run.state, journal, cells=cells_table)
    res.seconds = time.perf_counter() - t0
    return res


def _process(run: _Run, tasks: deque, journal: store.Journal, res: Catalogue, *, jobs, scheduler, tz,
             compression, chunk_files, chunk_seconds, progress) -> None:
    ex = make_executor(jobs, scheduler)
    _log.info(f"batch: {len(tasks)} file(s) to read on {ex.name}")
    limit = 2 * ex.workers
    inflight: dict[Any, Task] = {}
    total = len(tasks)
    finished = 0
    last_flush = time.monotonic()

    def flush():
        nonlocal last_flush
        if run.changed:
            cyc = store.cycles_table((k, c) for k, c in run.new_cycles.items() if k in run.state)
            journal.append(list(run.changed.values()), cyc)
            run.changed.clear()
            run.new_cycles.clear()
        last_flush = time.monotonic()

    try:
        while tasks or inflight:
            while tasks and len(inflight) < limit:
                t = tasks.popleft()
                inflight[ex.submit(process_file, t.path, str(run.folder / t.output), tz=tz,
                                   compression=compression)] = t
            done, _ = ex.wait_first(list(inflight))
            for fut in done:
                t = inflight.pop(fut)
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 - a dead worker fails its file, not the batch
                    if t.attempts < 1 and hasattr(ex, "restart") and type(exc).__name__ == "BrokenProcessPool":
                        ex.restart()
                        t.attempts += 1
                        tasks.append(t)
                        for other in inflight.values():
                            tasks.append(other)
                        inflight.clear()
                        break
                    row = {"key": f"unreadable:{t.path}", "hash": None, "path": t.path, "status": "failed",
                           "error": f"{t.path}: the worker reading it failed ({type(exc).__name__}: {exc})",
                           "output": None, "cycles": {}, "warnings": []}
                _account(row, res)
                run.merge(row, t)
                finished += 1
                report(progress, Path(t.path).name, finished, total + len(run.requeue))
            if run.requeue:
                total += len(run.requeue)
                tasks.extend(run.requeue)
                run.requeue.clear()
            if len(run.changed) >= chunk_files or time.monotonic() - last_flush >= chunk_seconds:
                flush()
    finally:
        # also on Ctrl-C / SIGTERM: what is finished is kept (the part is written atomically)
        flush()
        ex.close(cancel=bool(inflight))


def _account(row: dict[str, Any], res: Catalogue) -> None:
    if row.get("status") == "ok":
        res.done += 1
    else:
        res.failed += 1
        _log.info(f"batch: failed: {row.get('error')}")
    res.bytes_read += int(row.get("size_bytes") or 0)
    if row.get("pid") is not None:
        res.worker_peak_rss_MB[row["pid"]] = max(res.worker_peak_rss_MB.get(row["pid"], 0.0),
                                                 float(row.get("peak_rss_MB") or 0.0))


__all__ = ["batch", "Catalogue", "query", "connect"]
