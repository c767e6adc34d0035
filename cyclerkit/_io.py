"""Safe file output.

* :func:`atomic_path` — one file: write to a temporary name in the target
  folder, then rename, so an interrupted run never leaves a half-written file.
* :func:`output_folder` — a command's whole output: everything is written
  into a temporary folder and moved into place only when the command has
  succeeded, so a failing or killed command leaves the output folder as it
  was.  Each output folder holds a ``manifest.json`` listing what the last
  run wrote; a rerun replaces exactly those files (stale outputs of the
  earlier run are removed, files the user put there are not touched).

Temporaries carry the writer's process id (``.NAME.<pid>.XXXX.tmp``): the
next write of the same output removes those whose process is gone (a run
killed with SIGKILL cannot clean up after itself).  Written files follow the
user's umask.
"""
from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Iterator

from .errors import CyclerkitError, OutputError

#: Name of the file listing what a run wrote into its output folder.
MANIFEST = "manifest.json"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def remove_stale_temporaries(folder: Path, name: str) -> int:
    """Remove ``.NAME.<pid>.*.tmp`` files or folders in *folder* left by dead processes.

    Returns the number removed.  Temporaries of live processes (a concurrent
    writer) are kept.
    """
    removed = 0
    try:
        entries = list(folder.glob(f".{name}.*.tmp"))
    except OSError:
        return 0
    for p in entries:
        parts = p.name[len(name) + 2:].split(".")
        if not parts or not parts[0].isdigit() or _pid_alive(int(parts[0])):
            continue
        with contextlib.suppress(OSError):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            removed += 1
    return removed


def write_error(target: Path, exc: OSError) -> OutputError:
    """The :class:`OutputError` for an ``OSError`` writing *target*: names it, says why and the fix."""
    what = exc.strerror or str(exc)
    hint = {errno.ENOSPC: "free some disk space or choose another --out",
            errno.EFBIG: "the file exceeds a size limit (ulimit -f or the file system's); choose another --out",
            errno.EDQUOT: "the disk quota is exceeded; free space or choose another --out",
            errno.EACCES: "no permission to write there; choose another --out",
            errno.EROFS: "the file system is read-only; choose another --out",
            errno.EEXIST: "a file of that name is in the way; remove it or choose another --out",
            errno.ENOTDIR: "a part of the path is a file, not a folder; choose another --out"}.get(exc.errno,
                                                                                           "check the path")
    return OutputError(f"{target}: cannot write: {what} ({hint})")


def ensure_folder(folder: Path) -> None:
    """Create *folder* (and its parents); a file in the way or a refused write is an :class:`OutputError`."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"{folder}: exists and is a file, not a folder; remove it or choose another --out") \
            from None
    except OSError as exc:
        raise write_error(folder, exc) from None


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to *target*; on success rename it onto
    *target*, on any exception delete it.

    An ``OSError`` while writing (full disk, file size limit, permissions)
    becomes an :class:`~cyclerkit.errors.OutputError` naming *target*.

    Examples
    --------
    >>> with atomic_path("out.json") as tmp:          # doctest: +SKIP
    ...     tmp.write_text("{}")
    """
    target = Path(target)
    ensure_folder(target.parent)
    if target.is_dir():
        raise OutputError(f"{target}: is a folder; an output file of that name cannot be written")
    remove_stale_temporaries(target.parent, target.name)
    try:
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise write_error(target, exc) from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        # mkstemp creates 0600; a result file follows the user's umask like any other file
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and not isinstance(exc, CyclerkitError):
            raise write_error(target, exc) from None
        raise


def write_text_atomic(target: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write *text* to *target* atomically and return the path."""
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding=encoding)
    return Path(target)


def read_config_text(path: str | os.PathLike, what: str = "file") -> str:
    """The text of a configuration file (TOML, JSON), UTF-8 with or without a BOM.

    Raises
    ------
    ConfigError
        Naming the file: missing, a folder, unreadable, or not UTF-8 text
        (with the line of the first byte that is not).
    """
    from .errors import ConfigError
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not a {what}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line}); save the {what} "
                          "as UTF-8") from None


def _load_manifest(folder: Path) -> dict:
    try:
        doc = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) and isinstance(doc.get("runs"), dict) else {}


def read_manifest(folder: str | os.PathLike, command: str | None = None) -> list[str]:
    """Relative paths the last run of *command* (of any command if None) wrote into *folder*.

    Several commands may share a folder (``simulate`` then ``procedure``); each
    owns the files it wrote last.
    """
    runs = _load_manifest(Path(folder)).get("runs", {})
    out: list[str] = []
    for name, run in runs.items():
        if command is None or name == command:
            try:
                out += [str(f["path"]) for f in run.get("files", [])]
            except (AttributeError, TypeError, KeyError):
                continue
    return out


def _relative_files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and p.name != MANIFEST)


def check_output_folder(target: str | os.PathLike) -> None:
    """Raise the :class:`OutputError` :func:`output_folder` would raise for *target*
    (a file in the way, a file among its parents) before a command spends its
    time on the work; nothing is created."""
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise OutputError(f"{target}: exists and is a file, not a folder; remove it or choose another --out")
    for parent in target.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{parent}: is a file, so {target} cannot be created; choose another --out")
            break


@contextlib.contextmanager
def output_folder(target: str | os.PathLike, *, no_clobber: bool = False, command: str = "") -> Iterator[Path]:
    """Yield a temporary folder to write a command's outputs into; on success
    move them into *target* and write its manifest.

    Parameters
    ----------
    target
        The output folder (created if missing).
    no_clobber
        Refuse, before anything is moved, if any output file already exists in
        *target* (:class:`~cyclerkit.errors.OutputError`); the target is left as it was.
    command
        Recorded in the manifest (e.g. ``"characterise"``).

    On any exception inside the block the temporary folder is removed and
    *target* is untouched.
    """
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise OutputError(f"{target}: exists and is a file, not a folder; remove it or choose another --out")
    if no_clobber and target.is_dir():
        previous = read_manifest(target, command or None)
        if previous:
            raise OutputError(f"{target}: holds the outputs of an earlier {command or 'cyclerkit'} run "
                              f"({len(previous)} files, see {MANIFEST}); --no-clobber refuses to overwrite them")
    ensure_folder(target.parent)
    remove_stale_temporaries(target.parent, target.name)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=target.parent))
    except OSError as exc:
        raise write_error(target, exc) from None
    try:
        yield tmp
        _commit(tmp, target, no_clobber=no_clobber, command=command)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, OSError) and not isinstance(exc, CyclerkitError):
            where = Path(exc.filename) if isinstance(exc.filename, str) else None
            inside = where is not None and where.is_relative_to(tmp)
            raise write_error(target / where.relative_to(tmp) if inside else target, exc) from None
        if isinstance(exc, OutputError) and str(tmp) in str(exc):
            # name the file the user asked for, not its temporary folder (which is gone)
            raise OutputError(str(exc).replace(str(tmp), str(target))) from None
        raise


def _commit(tmp: Path, target: Path, *, no_clobber: bool, command: str) -> None:
    from . import __version__
    new = _relative_files(tmp)
    if no_clobber and target.is_dir():
        clash = [f for f in new if (target / f).exists()]
        if clash:
            raise OutputError(f"{target}: {len(clash)} output file(s) exist already (first: {clash[0]}); "
                              "--no-clobber refuses to overwrite them")
    doc = _load_manifest(target) if target.is_dir() else {}
    runs = doc.get("runs", {})
    previous = read_manifest(target, command) if target.is_dir() else []
    for run in runs.values():  # a file belongs to the command that wrote it last
        if isinstance(run, dict) and isinstance(run.get("files"), list):
            run["files"] = [f for f in run["files"] if not (isinstance(f, dict) and f.get("path") in new)]
    runs[command] = {"tool": f"cyclerkit {__version__}",
                     "written_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                     "files": [{"path": f, "bytes": (tmp / f).stat().st_size} for f in new]}
    (tmp / MANIFEST).write_text(json.dumps({"runs": runs}, indent=2) + "\n", encoding="utf-8")
    os.chmod(tmp / MANIFEST, 0o666 & ~_umask())
    mode_dir = 0o777 & ~_umask()
    for p in [tmp, *(q for q in tmp.rglob("*") if q.is_dir())]:
        os.chmod(p, mode_dir)
    if not target.exists():
        os.replace(tmp, target)  # the whole folder at once
        return
    for f in new:
        dst = target / f
        dst.parent.mkdir(parents=True, exist_ok=True)
        if dst.is_dir():
            raise OutputError(f"{dst}: is a folder in the way of an output file; remove it")
        os.replace(tmp / f, dst)
    root = target.resolve()
    for f in set(previous) - set(new):  # stale outputs of this command's earlier run
        p = target / f
        with contextlib.suppress(OSError, ValueError):
            if p.is_file() and p.resolve().is_relative_to(root):
                p.unlink()
    os.replace(tmp / MANIFEST, target / MANIFEST)
    shutil.rmtree(tmp, ignore_errors=True)


def jsonable(x: Any) -> Any:
    """*x* in plain JSON types: dicts (string keys) and lists all the way down, numpy scalars and
    arrays as Python numbers and lists, NaN and infinities as null (strict JSON has no NaN), paths
    and anything else as text."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if hasattr(x, "tolist") and not isinstance(x, (str, bytes)):  # numpy scalar or array
        return jsonable(x.tolist())
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if x is None or isinstance(x, (str, int, bool)):
        return x
    return str(x)
