"""Same values before and after a parser change: every real export in
``/work/shared/data/real_exports`` and ``real_pulse_data`` (and any files
given) is read by the code of a git revision (default ``HEAD``) and by the
working tree, through :func:`cyclerkit.read` (the DataFrame) and
:func:`cyclerkit.parsers.read_table` (the Arrow table ``convert`` writes);
frames, tables, metadata and errors must be identical, floats bit for bit.

``--fast`` also reads every file with the polars fast path forced on
(``_fast.FAST_MIN_BYTES = 0``), so that the small real files go through it
wherever it applies; ``--damaged N`` adds synthetic Arbin / Maccor / Neware
exports of N rows with the damage real files show (short rows, a flipped
byte, a cut-off last line, a lone carriage return, blank lines, a byte that
is not UTF-8, a null word, an infinite value, a long row, a record counter that is
not an integer, -0 or beyond int64).

Usage: ``python benchmarks/parse_identity.py [--rev REV] [--fast] [--damaged 20000] [FILES...]``
"""
from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tarfile
import io
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = Path("/work/shared/data")

DUMP = r"""
import pickle, sys, warnings
from pathlib import Path
import cyclerkit
from cyclerkit.parsers import read_table
fast = sys.argv[2] == "1"
if fast:
    try:
        from cyclerkit.parsers import _fast
        _fast.FAST_MIN_BYTES = 0
    except ImportError:
        pass
used = []
try:
    from cyclerkit.parsers import _body, _fast
    _orig = _fast.read_fast

    def _spy(*a, **k):
        t = _orig(*a, **k)
        used.append(t is not None)
        return t
    _body.read_fast = _spy
except ImportError:
    pass
out = {}
for f in Path(sys.argv[1]).read_text().splitlines():
    used.clear()
    res = {}
    try:
        df, meta = cyclerkit.read(f)
        res["frame"] = df
        res["meta"] = meta.to_dict()
    except Exception as exc:
        res["frame_error"] = f"{type(exc).__name__}: {exc}"
    try:
        t, meta = read_table(f)
        res["table"] = t
        res["table_meta"] = meta.to_dict()
    except Exception as exc:
        res["table_error"] = f"{type(exc).__name__}: {exc}"
    res["fast"] = any(used)
    out[f] = res
with open(sys.argv[3], "wb") as fh:
    pickle.dump(out, fh)
"""


def _files(extra: list[str]) -> list[str]:
    files = []
    for sub in ("real_exports", "real_pulse_data"):
        root = SHARED / sub
        if root.is_dir():
            files += [str(p) for p in sorted(root.rglob("*")) if p.is_file() and p.name not in (
                "SOURCES.md", "LICENSE", "LICENSE.txt", "Readme")]
    return files + extra


def _damaged(folder: Path, rows: int) -> list[str]:
    """Synthetic exports with the damage of issue 9, each a few bytes off a clean file."""
    sys.path.insert(0, str(REPO))
    sys.path.insert(0, str(REPO / "benchmarks"))
    from parse_speed import synthetic_frame

    from cyclerkit.parsers import writers
    frame = synthetic_frame(rows)
    out = []
    for kind, writer, ext in (("arbin", writers.write_arbin_csv, "csv"), ("maccor", writers.write_maccor_txt, "txt"),
                              ("neware", writers.write_neware_csv, "csv")):
        clean = folder / f"{kind}_clean.{ext}"
        writer(frame, clean)
        data = clean.read_bytes()
        lines = data.split(b"\n")
        mid = len(lines) // 2
        sep = b"\t" if kind == "maccor" else b","

        def edit(name: str, new: bytes) -> None:
            p = folder / f"{kind}_{name}.{ext}"
            p.write_bytes(new)
            out.append(str(p))

        def with_line(k: int, line: bytes) -> bytes:
            return b"\n".join(lines[:k] + [line] + lines[k + 1:])
        fields = lines[mid].split(sep)
        edit("short_row", with_line(mid, sep.join(fields[:-1])))
        edit("short_row_first", with_line(2 if kind == "maccor" else 1, sep.join(lines[2 if kind == "maccor" else 1]
                                                                              .split(sep)[:-2])))
        edit("long_row", with_line(mid, lines[mid] + sep + b"9"))
        edit("lost_delimiter", with_line(mid, lines[mid].replace(sep, b" ", 1)))
        edit("split_row", b"\n".join(lines[:mid] + [sep.join(fields[:3]), sep.join(fields[3:])] + lines[mid + 1:]))
        edit("truncated", data[: len(data) - len(lines[-2]) // 2 - 1])
        edit("truncated_mid_number", data[:-3])
        edit("lone_cr", with_line(mid, lines[mid].replace(sep, sep + b"\r", 1)))
        edit("lone_cr_end", with_line(mid, lines[mid] + b"\r\r"))
        edit("blank_line", with_line(mid, lines[mid] + b"\n"))
        edit("blank_lines_end", data + b"\n\n")
        edit("crlf", data.replace(b"\n", b"\r\n"))
        edit("not_utf8", with_line(mid, lines[mid][:-1] + b"\xe9"))
        edit("not_utf8_text", with_line(mid, lines[mid].replace(b"R", b"R\xff", 1).replace(b"C", b"\xffC", 1)))
        edit("null_word", with_line(mid, sep.join(fields[:-2] + [b"N/A"] + fields[-1:])))
        edit("inf", with_line(mid, sep.join(fields[:-2] + [b"inf"] + fields[-1:])))
        edit("Inf", with_line(mid, sep.join(fields[:-2] + [b"Inf"] + fields[-1:])))
        edit("nan", with_line(mid, sep.join(fields[:-2] + [b"nan"] + fields[-1:])))
        edit("quote", with_line(mid, lines[mid].replace(sep, sep + b'"', 1)))
        edit("flip", data[: len(data) // 2] + bytes([data[len(data) // 2] ^ 0x10]) + data[len(data) // 2 + 1:])
        edit("repeated_header", b"\n".join(lines[:mid] + [lines[1 if kind == "maccor" else 0]] + lines[mid:]))
        edit("empty_last_cells", b"\n".join(ln + sep if k > (1 if kind == "maccor" else 0) and ln else ln
                                            for k, ln in enumerate(lines)))
        edit("space_number", with_line(mid, sep.join([b" " + fields[0]] + fields[1:])))
        # the record counter (first field of all three) read as integers by the fast path
        edit("counter_decimal", with_line(mid, sep.join([fields[0] + b".5"] + fields[1:])))
        edit("counter_negative_zero", with_line(mid, sep.join([b"-0"] + fields[1:])))
        edit("counter_huge", with_line(mid, sep.join([b"123456789012345678901234"] + fields[1:])))
    return out


def _run(code_dir: Path, files_list: Path, fast: bool, out: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(code_dir)}
    proc = subprocess.run([sys.executable, "-c", DUMP, str(files_list), "1" if fast else "0", str(out)], env=env,
                          capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"reading with {code_dir} failed:\n{proc.stderr[-3000:]}")
    with open(out, "rb") as fh:
        return pickle.load(fh)


def _same_frame(a, b) -> str | None:
    import numpy as np
    if list(a.columns) != list(b.columns):
        return f"columns {list(a.columns)} != {list(b.columns)}"
    if len(a) != len(b):
        return f"rows {len(a)} != {len(b)}"
    for c in a.columns:
        x, y = a[c], b[c]
        if str(x.dtype) != str(y.dtype):
            return f"column {c}: dtype {x.dtype} != {y.dtype}"
        if str(x.dtype) == "category":
            if list(x.cat.categories) != list(y.cat.categories) or not np.array_equal(x.cat.codes, y.cat.codes):
                return f"column {c}: categories differ"
            continue
        xv, yv = x.to_numpy(), y.to_numpy()
        if xv.dtype.kind == "f":
            if not np.array_equal(xv.view(np.uint64), yv.view(np.uint64)):
                k = int(np.flatnonzero(xv.view(np.uint64) != yv.view(np.uint64))[0])
                return f"column {c}: row {k}: {xv[k]!r} != {yv[k]!r} (bits)"
        elif not np.array_equal(xv, yv):
            return f"column {c}: values differ"
    if a.attrs != b.attrs:
        return "attrs differ"
    return None


def _same_table(a, b) -> str | None:
    if a.schema != b.schema:
        return f"schema {a.schema} != {b.schema}"
    import numpy as np
    import pyarrow as pa
    for name in a.column_names:
        x, y = a.column(name).combine_chunks(), b.column(name).combine_chunks()
        if pa.types.is_floating(x.type):
            # Arrow's equals() says NaN != NaN: compare the bits (and the nulls)
            xv = x.to_numpy(zero_copy_only=False).view(np.uint64)
            yv = y.to_numpy(zero_copy_only=False).view(np.uint64)
            same = x.null_count == y.null_count and np.array_equal(xv, yv) and \
                x.is_null().equals(y.is_null())
        else:
            same = x.equals(y)
        if not same:
            return f"column {name} differs"
    return None


def _compare(before: dict, after: dict, label: str, verbose: bool = False) -> int:
    bad = 0
    for f in before:
        b, a = before[f], after[f]
        problems = []
        for key in ("frame_error", "table_error", "meta", "table_meta"):
            if b.get(key) != a.get(key):
                problems.append(f"{key}: {b.get(key)!r:.300} != {a.get(key)!r:.300}")
        if "frame" in b and "frame" in a:
            diff = _same_frame(b["frame"], a["frame"])
            if diff:
                problems.append("frame " + diff)
        if "table" in b and "table" in a:
            diff = _same_table(b["table"], a["table"])
            if diff:
                problems.append("table " + diff)
        rows = len(b["frame"]) if "frame" in b else b.get("frame_error", "")[:70]
        if problems or verbose:
            print(f"  {'DIFFERENT' if problems else 'same':9s} {label:6s} {'polars' if a['fast'] else 'pyarrow':7s} "
                  f"{Path(f).name[:50]:50s} {rows}")
        for p in problems:
            print("      ", p[:600])
        bad += bool(problems)
    fast = sum(r["fast"] for r in after.values())
    print(f"{label}: {len(before) - bad} of {len(before)} files identical ({fast} read by the polars fast path)")
    return bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*")
    ap.add_argument("--rev", default="HEAD", help="git revision of the 'before' code (default HEAD)")
    ap.add_argument("--fast", action="store_true", help="also force the polars fast path on every file")
    ap.add_argument("-v", "--verbose", action="store_true", help="list every file, not only the differences")
    ap.add_argument("--damaged", type=int, default=0, metavar="ROWS",
                    help="add damaged synthetic exports of ROWS rows")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="cyclerkit-identity-") as tmp:
        tmp = Path(tmp)
        before_dir = tmp / "before"
        before_dir.mkdir()
        blob = subprocess.run(["git", "-C", str(REPO), "archive", args.rev, "cyclerkit"], check=True,
                              capture_output=True).stdout
        tarfile.open(fileobj=io.BytesIO(blob)).extractall(before_dir)
        files = _files(args.files)
        if args.damaged:
            (tmp / "damaged").mkdir()
            files += _damaged(tmp / "damaged", args.damaged)
        lst = tmp / "files.txt"
        lst.write_text("\n".join(files))
        print(f"{len(files)} files; before = {args.rev}, after = working tree {REPO}")
        before = _run(before_dir, lst, False, tmp / "before.pkl")
        bad = _compare(before, _run(REPO, lst, False, tmp / "after.pkl"), "after", args.verbose)
        if args.fast:
            bad += _compare(before, _run(REPO, lst, True, tmp / "fast.pkl"), "fast", args.verbose)
    print(f"{bad} difference(s)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
