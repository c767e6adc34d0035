"""Harness of the command-line fuzz suite (tests/test_fuzz_cli.py): running a
command in this process, the properties every case must have, and the
mutations of real exports.

Every case is checked for (issue 9):

* no Python traceback (no exception but ``SystemExit`` leaves ``main``, no
  ``Traceback`` on stderr) and an exit status of 0, 1 or 2;
* on failure, exactly one error line (``cyclerkit: error: ...`` or argparse's
  ``cyclerkit COMMAND: error: ...``) that names the file or option at fault;
  other stderr lines are warnings or progress lines;
* no temporary (hidden) file or folder left anywhere in the case's folder;
* on failure, the output file or folder exactly as it was before the run;
* on success, the caller's value check (values equal to the original where
  the mutation did not touch them).

Set ``CYCLERKIT_FUZZ_LOG=path`` to append one JSON line per case (command,
mutation, exit status, problems): the suite's case count and failures.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

ERROR_LINE = re.compile(r"^cyclerkit(?: [a-z]+)?: error: ")


@dataclass
class Outcome:
    argv: list[str]
    rc: int | None
    out: str
    err: str
    exc: BaseException | None = None
    py_warnings: list[str] = field(default_factory=list)


def run_cli(argv: Sequence[str]) -> Outcome:
    """``cyclerkit ARGV`` in this process; an escaping exception is kept (it would be a traceback)."""
    from cyclerkit.cli import main
    out, err = io.StringIO(), io.StringIO()
    exc, rc = None, None
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out), \
            contextlib.redirect_stderr(err):
        warnings.simplefilter("always")
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 2
        except Exception as e:  # noqa: BLE001 - what the user would see as a traceback
            exc = e
    shown = [f"{w.category.__name__}: {w.message}" for w in caught
             if not issubclass(w.category, (DeprecationWarning, PendingDeprecationWarning, ImportWarning))]
    return Outcome(list(map(str, argv)), rc, out.getvalue(), err.getvalue(), exc, shown)


def snapshot(path: Path) -> dict[str, tuple[int, str]] | None:
    """Relative path -> (size, sha1) of every file under *path* (or of the file); None if absent."""
    if not path.exists():
        return None
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p.relative_to(path)) if p != path else ".": (p.stat().st_size,
                                                             hashlib.sha1(p.read_bytes()).hexdigest())
            for p in files}


def hidden_entries(root: Path) -> set[str]:
    """Hidden files and folders under *root*: temporaries, except a batch catalogue's lock file."""
    return {str(p.relative_to(root)) for p in root.rglob(".*")
            if not (p.name == ".lock" and (p.parent / "catalogue.json").exists())}


def problems(o: Outcome, *, names: Sequence[str], work: Path, hidden_before: set[str],
             out: Path | None = None, out_before=None, allow_warnings: bool = True) -> list[str]:
    """What is wrong with the outcome of one case (empty: it passed)."""
    bad: list[str] = []
    if o.exc is not None:
        bad.append(f"traceback: {type(o.exc).__name__}: {str(o.exc)[:300]}")
    if "Traceback" in o.err:
        bad.append("'Traceback' on stderr")
    if o.rc not in (0, 1, 2) and o.exc is None:
        bad.append(f"exit status {o.rc}")
    doc = None
    if "--json" in o.argv and o.rc not in (0, None):
        try:
            doc = json.loads(o.out)
        except ValueError:
            if o.rc == 1:
                bad.append(f"--json error output is not JSON: {o.out[:200]!r}")
    if isinstance(doc, dict) and "error" in doc:     # --json: the error is on stdout
        if not any(n in str(doc.get("message")) for n in names):
            bad.append(f"--json error does not name any of {list(names)}: {str(doc.get('message'))[:300]!r}")
        if doc.get("exit_code") != o.rc:
            bad.append(f"--json exit_code {doc.get('exit_code')} but exit status {o.rc}")
    elif o.rc not in (0, None):
        lines = [ln for ln in o.err.splitlines() if ln.strip()]
        errs = [ln for ln in lines if ERROR_LINE.match(ln)]
        if len(errs) != 1:
            bad.append(f"{len(errs)} error lines on stderr: {o.err[-400:]!r}")
        elif not any(n in errs[0] for n in names):
            bad.append(f"error does not name any of {list(names)}: {errs[0][:300]!r}")
        usage = o.rc == 2 and any(ln.startswith("usage:") for ln in lines)
        other = [ln for ln in lines if not (ln.startswith("cyclerkit") or (usage and (ln.startswith("usage:")
                                                                                     or ln.startswith(" "))))]
        if other:
            bad.append(f"stray stderr lines: {other[:3]!r}")
    left = hidden_entries(work) - hidden_before
    if left:
        bad.append(f"temporaries left: {sorted(left)[:5]}")
    if out is not None and o.rc != 0 and snapshot(out) != out_before:
        bad.append(f"output {out.name} changed by a failed run")
    if not allow_warnings and o.py_warnings:
        bad.append(f"Python warnings: {o.py_warnings[:3]}")
    return bad


def log_case(record: dict) -> None:
    path = os.environ.get("CYCLERKIT_FUZZ_LOG")
    if path:
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(record, default=str) + "\n")


class Cases:
    """Runs cases and collects their problems, so one test reports every failing case."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.n = 0
        self.failures: list[str] = []

    def run(self, argv: Sequence[str], *, names: Sequence[str], work: Path, out: Path | None = None,
            what: str = "", on_success: Callable[[Outcome], list[str]] | None = None) -> Outcome:
        hidden = hidden_entries(work)
        before = snapshot(out) if out is not None else None
        t0 = time.perf_counter()
        o = run_cli(argv)
        seconds = time.perf_counter() - t0
        bad = problems(o, names=names, work=work, hidden_before=hidden, out=out, out_before=before)
        if not bad and o.rc == 0 and on_success is not None:
            try:
                bad = on_success(o)
            except Exception as exc:  # noqa: BLE001 - the value check itself must not hide a case
                bad = [f"value check raised {type(exc).__name__}: {exc}"]
        self.n += 1
        log_case({"suite": self.label, "what": what, "argv": o.argv[:6], "rc": o.rc, "seconds": round(seconds, 3),
                  "problems": bad})
        if bad:
            self.failures.append(f"[{what}] cyclerkit {' '.join(o.argv)[:200]} -> {o.rc}: {'; '.join(bad)}")
        return o

    def check(self) -> None:
        assert not self.failures, f"{len(self.failures)} of {self.n} {self.label} cases failed:\n" + \
            "\n".join(self.failures[:40])


# ------------------------------------------------------------------ mutations
@dataclass
class Mutation:
    kind: str
    data: bytes
    #: 0-based indices of the data rows (of the original file) the mutation may have changed;
    #: None: anything may have changed (header, encoding, binary structure)
    touched: set[int] | None = None
    #: the rows left form a prefix of the original rows (a truncation)
    prefix: bool = False


def body_lines(data: bytes, n_rows: int) -> list[tuple[int, int]] | None:
    """(start, end) byte spans of the data lines of a text export whose last *n_rows*
    non-empty lines are its rows; None where that does not hold."""
    spans, pos = [], 0
    for line in data.split(b"\n"):
        end = pos + len(line)
        if line.strip(b"\r\t ,;"):
            spans.append((pos, end))
        pos = end + 1
    if len(spans) <= n_rows or n_rows < 3:
        return None
    return spans[len(spans) - n_rows:]


def _row_at(spans, offset: int) -> int | None:
    for k, (a, b) in enumerate(spans):
        if a <= offset <= b:
            return k
    return None


TEXT_KINDS = ["flip_body", "flip_any", "truncate", "delete_field", "join_lines", "split_line", "first_row_short",
              "utf16", "utf16_nobom", "latin1_deep", "bad_byte_deep", "garbage_line", "duplicate_header",
              "nul_run", "crlf_swap", "delete_row", "empty_field"]


def text_mutations(data: bytes, spans, rng: np.random.Generator, n: int, offset: int = 0) -> list[Mutation]:
    """*n* seeded mutations of a text export whose data rows span *spans* (or None): the kinds of
    :data:`TEXT_KINDS` in turn from *offset* (every kind once in 17), then random kinds."""
    out: list[Mutation] = []
    kinds = TEXT_KINDS
    for i in range(n):
        kind = kinds[(i + offset) % len(kinds)] if i < len(kinds) else str(rng.choice(kinds))
        out.append(_text_mutation(kind, data, spans, rng))
    return out


def _text_mutation(kind: str, data: bytes, spans, rng) -> Mutation:
    b = bytearray(data)
    has_body = spans is not None
    if kind == "truncate":
        cut = int(rng.integers(0, len(b)))
        return Mutation(kind, bytes(b[:cut]), prefix=has_body)
    if not has_body or kind in ("flip_any", "utf16", "utf16_nobom", "crlf_swap", "nul_run", "duplicate_header"):
        if kind == "utf16":
            return Mutation(kind, data.decode("latin-1").encode("utf-16"))
        if kind == "utf16_nobom":
            return Mutation(kind, data.decode("latin-1").encode("utf-16-le"))
        if kind == "crlf_swap":
            d = data.replace(b"\r\n", b"\n") if b"\r\n" in data else data.replace(b"\n", b"\r\n")
            return Mutation(kind, d, touched=set() if has_body else None)
        if kind == "nul_run":
            k = int(rng.integers(0, len(b)))
            return Mutation(kind, bytes(b[:k] + b"\x00" * 64 + b[k:]))
        if kind == "duplicate_header" and has_body:
            a = spans[0][0]
            head = data[:a].rstrip(b"\r\n").split(b"\n")[-1]
            k = spans[len(spans) // 2][0]
            return Mutation(kind, data[:k] + head + b"\n" + data[k:], touched=set())
        for _ in range(int(rng.integers(1, 5))):
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        return Mutation(kind, bytes(b))
    r = int(rng.integers(0, len(spans)))
    a, e = spans[r]
    line = bytes(b[a:e])
    delim = b"\t" if b"\t" in line else b";" if line.count(b";") > line.count(b",") else b","
    if kind == "flip_body":
        k = int(rng.integers(a, max(e, a + 1)))
        b[k] = int(rng.integers(0, 256))
        return Mutation(kind, bytes(b), touched={r} | ({r + 1} if b[k] in (10, 13) else set()))
    if kind in ("delete_field", "first_row_short", "empty_field"):
        if kind == "first_row_short":
            r, (a, e) = 0, spans[0]
            line = bytes(b[a:e])
        fields = line.split(delim)
        if len(fields) < 2:
            return Mutation(kind, bytes(b), touched={r})
        j = int(rng.integers(0, len(fields)))
        if kind == "empty_field":
            fields[j] = b""
        else:
            del fields[j]
        return Mutation(kind, bytes(b[:a]) + delim.join(fields) + bytes(b[e:]), touched={r})
    if kind == "join_lines" and r + 1 < len(spans):
        nl = data.index(b"\n", e)
        return Mutation(kind, data[:e].rstrip(b"\r") + data[nl + 1:], touched={r, r + 1})
    if kind == "split_line":
        k = int(rng.integers(a + 1, max(e, a + 2)))
        return Mutation(kind, data[:k] + b"\n" + data[k:], touched={r})
    if kind == "latin1_deep":
        k = int(rng.integers(a, max(e, a + 1)))
        return Mutation(kind, data[:k] + "\u00b0".encode("latin-1") + data[k:], touched={r})
    if kind == "bad_byte_deep":
        r = max(r, len(spans) - 1 - int(rng.integers(0, 3)))   # near the end: past any sniffed head
        a, e = spans[r]
        k = int(rng.integers(a, max(e, a + 1)))
        return Mutation(kind, data[:k] + b"\xff\xfe" + data[k:], touched={r})
    if kind == "garbage_line":
        g = bytes(rng.integers(32, 127, int(rng.integers(1, 60)), dtype=np.uint8))
        return Mutation(kind, data[:a] + g + b"\n" + data[a:], touched=set())
    if kind == "delete_row":
        nl = data.find(b"\n", e)
        return Mutation(kind, data[:a] + (data[nl + 1:] if nl >= 0 else b""), touched={r})
    k = int(rng.integers(a, max(e, a + 1)))
    b[k] = int(rng.integers(0, 256))
    return Mutation(kind, bytes(b), touched={r})


def binary_mutations(data: bytes, rng: np.random.Generator, n: int) -> list[Mutation]:
    """Truncations, byte flips, zeroed blocks and appended junk of a binary file."""
    out = []
    for i in range(n):
        kind = ("truncate", "flip", "zero_block", "append", "flip_head")[i % 5]
        b = bytearray(data)
        if kind == "truncate":
            b = b[:int(rng.integers(0, len(b)))]
        elif kind == "flip":
            for _ in range(int(rng.integers(1, 9))):
                b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        elif kind == "flip_head":
            b[int(rng.integers(0, min(len(b), 64)))] ^= 0xFF
        elif kind == "zero_block":
            k = int(rng.integers(0, len(b)))
            b[k:k + 256] = bytes(len(b[k:k + 256]))
        else:
            b += bytes(rng.integers(0, 256, 100, dtype=np.uint8))
        out.append(Mutation(kind, bytes(b)))
    return out


COLS = ("test_time_second", "current_ampere", "voltage_volt")


def compare_rows(orig, got, m: Mutation) -> list[str]:
    """Rows the mutation did not touch must equal the original's (exactly, NaN = NaN)."""
    if m.touched is None and not m.prefix:
        return []
    a = np.column_stack([orig[c].to_numpy(float) for c in COLS])
    b = np.column_stack([got[c].to_numpy(float) for c in COLS])
    if m.prefix:
        n = min(len(b), len(a))
        same = np.all((a[:n] == b[:n]) | (np.isnan(a[:n]) & np.isnan(b[:n])), axis=1)
        bad = np.flatnonzero(~same[:max(n - 1, 0)])  # the last row kept may be cut inside a number
        if len(b) > len(a) or bad.size:
            return [f"truncated file: {len(b)} rows, row {bad[0] if bad.size else n} differs from the original"]
        return []
    # the untouched rows, in order, must all be there; at most len(touched) + 1 rows (the touched rows,
    # read another way, a line split in two) may stand between them
    keep = np.array([k for k in range(len(a)) if k not in m.touched], dtype=int)
    a = a[keep]
    ok, p = _contains(a, b, len(m.touched) + 1)
    if not ok and 0 in m.touched and len(a) and len(b):
        # a test time counted from the first row's wall clock moves when that row is dropped (warned)
        a2, b2 = a.copy(), b.copy()
        a2[:, 0] -= a2[0, 0]
        b2[:, 0] -= b2[0, 0]
        ok, _ = _contains(a2, b2, len(m.touched) + 1)
    if not ok:
        return [f"{m.kind}: rows {sorted(m.touched)} touched, but untouched row {keep[p] if p < len(keep) else p} "
                f"differs or is missing ({len(keep) + len(m.touched)} -> {len(b)} rows)"]
    return []


def _contains(a: np.ndarray, b: np.ndarray, slack: int) -> tuple[bool, int]:
    """Whether *b* is *a* with at most *slack* rows inserted in one place; and the length of the common prefix."""
    eq = lambda x, y: bool(np.all(np.isclose(x, y, rtol=1e-12, atol=1e-9, equal_nan=True)))
    p = 0
    while p < min(len(a), len(b)) and eq(a[p], b[p]):
        p += 1
    s = 0
    while s < min(len(a), len(b)) - p and eq(a[len(a) - 1 - s], b[len(b) - 1 - s]):
        s += 1
    return p + s >= len(a) and len(b) - len(a) <= slack, p
