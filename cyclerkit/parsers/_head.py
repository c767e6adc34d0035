"""The head of a text export: decode its first bytes (UTF-8 with or without
BOM, UTF-16 with or without BOM, else cp1252 / latin-1), find the header line
and separator for a :class:`~cyclerkit.parsers._layout.Layout`, and read the
preamble's metadata."""
from __future__ import annotations

import datetime as _dt
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ParseError
from ._layout import Layout
from ._source import Source

HEAD_BYTES = 256 * 1024
MAX_HEADER_LINE = 400

#: A UTF-16 export is transcoded to UTF-8 in memory; beyond this size it is
#: refused with a message saying how to re-save it.
MAX_UTF16_BYTES = 1 << 30


@dataclass
class Head:
    """The first bytes of a file, decoded."""

    path: str
    raw: bytes
    text: str
    encoding: str
    lines: list[str]
    offsets: list[int]  # byte offset of the start of each line in *raw*
    complete: bool  # the head is the whole file
    source: Source = field(default=None)  # type: ignore[assignment]
    transcoded_from: str | None = None  # "utf-16-le" ... when the bytes were transcoded to UTF-8
    _wordy: list[bool] | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.source is None:
            self.source = Source(self.path)

    def wordy(self, i: int) -> bool:
        """Line *i* could be a header (words, not numbers); computed once per head."""
        if self._wordy is None:
            self._wordy = [bool(ln.strip()) and _has_words(ln) for ln in self.lines[:MAX_HEADER_LINE]]
        return self._wordy[i] if i < len(self._wordy) else False


def _utf16(first: bytes) -> str | None:
    """``"utf-16-le"`` / ``"utf-16-be"`` when *first* is UTF-16 text (with a
    BOM, or without one: every other byte NUL in mostly-ASCII text)."""
    if first.startswith(b"\xff\xfe") and not first.startswith(b"\xff\xfe\x00\x00"):
        return "utf-16-le"
    if first.startswith(b"\xfe\xff"):
        return "utf-16-be"
    sample = first[:4096]
    if len(sample) < 16:
        return None
    sample = sample[: len(sample) // 2 * 2]
    even, odd = sample[0::2], sample[1::2]
    for kind, zeros, chars in (("utf-16-le", odd, even), ("utf-16-be", even, odd)):
        if zeros.count(0) > 0.6 * len(zeros) and chars.count(0) < 0.05 * len(chars):
            text = sample.decode(kind, errors="replace")
            printable = sum(ch.isprintable() or ch in "\r\n\t" for ch in text)
            if printable > 0.95 * len(text):
                return kind
    return None


#: Words of Chinese cycler headers: a head that decodes as GB18030 into
#: these is a Chinese-language export (LANHE / Landt, Neware), not cp1252.
_CHINESE_HEADER_WORDS = ("电流", "电压", "时间", "容量", "循环", "工步", "能量", "序号")


def _chinese(first: bytes) -> bool:
    try:
        text = first[: min(len(first), 16384)].decode("gb18030")
    except UnicodeDecodeError:
        text = first[: min(len(first), 16384)].decode("gb18030", errors="ignore")
        if not any(w in text for w in _CHINESE_HEADER_WORDS):
            return False
    return sum(w in text for w in _CHINESE_HEADER_WORDS) >= 2


def read_head(path: str | Path, nbytes: int = HEAD_BYTES) -> Head:
    """Read and decode the start of *path*.

    UTF-8 with or without BOM; UTF-16 (Windows tools write it) is transcoded
    to UTF-8 in memory and read like any other file; otherwise cp1252, else
    latin-1.  Control bytes in preambles are tolerated.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            raw = fh.read(nbytes + 1)
    except IsADirectoryError:
        raise ParseError(str(p), "is a folder, not a file") from None
    except OSError as exc:
        raise ParseError(str(p), f"cannot read the file: {exc.strerror or exc}") from None
    source = Source(p)
    transcoded = _utf16(raw)
    if transcoded is None and not _is_utf8(raw) and _chinese(raw):
        transcoded = "gb18030"  # GBK, written by the Chinese-language cycler software
    if transcoded is not None:
        size = source.size
        if size > MAX_UTF16_BYTES:
            raise ParseError(str(p), f"{transcoded} text of {size / 1e9:.1f} GB: re-save it as UTF-8 to read it")
        whole = source.read()
        bom = transcoded.startswith("utf-16") and whole[:2] in (b"\xff\xfe", b"\xfe\xff")
        data = whole[2 if bom else 0:].decode(transcoded, errors="replace").encode("utf-8")
        source = Source(p, data)
        raw = data[: nbytes + 1]
    complete = len(raw) <= nbytes
    raw = raw[:nbytes]
    if not complete:
        # cut at the last newline so the last line is whole
        cut = raw.rfind(b"\n")
        if cut > 0:
            raw = raw[: cut + 1]
    bom = raw.startswith(b"\xef\xbb\xbf")
    body = raw[3:] if bom else raw
    try:
        text = body.decode("utf-8")
        encoding = "utf-8-sig" if bom else "utf-8"
    except UnicodeDecodeError:
        try:
            text = body.decode("cp1252")
            encoding = "cp1252"
        except UnicodeDecodeError:
            text = body.decode("latin-1")
            encoding = "latin-1"
    offsets = [0]
    pos = raw.find(b"\n")
    while pos >= 0:
        offsets.append(pos + 1)
        pos = raw.find(b"\n", pos + 1)
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    lines = [ln.rstrip("\r") for ln in lines]
    return Head(str(p), raw, text, encoding, lines, offsets, complete, source, transcoded)


def _is_utf8(raw: bytes) -> bool:
    try:
        raw.decode("utf-8")
        return True
    except UnicodeDecodeError as exc:
        return exc.start >= len(raw) - 3  # only the cut-off last character


def looks_binary(head: Head) -> bool:
    """True for content that is not text: NUL bytes at the start or in more
    than 1 % of the head (binary formats; UTF-16 text was transcoded before
    this check), or many control bytes.  A text export with a few garbage
    bytes further on (a damaged last line) is text: the reader drops that
    line with a warning."""
    sample = head.raw[:8192]
    if not sample:
        return False
    if b"\x00" in sample[:512] or sample.count(b"\x00") > 0.01 * len(sample):
        return True
    ctrl = sum(1 for b in sample if b < 9 or 13 < b < 32)
    return ctrl > 0.05 * len(sample)


def split_fields(line: str, delimiter: str, prefix: str = "") -> list[str]:
    """Split a header line; strip BOM, quotes, whitespace and a layout prefix."""
    if prefix and line.startswith(prefix):
        line = line[len(prefix):]
    line = line.lstrip("\ufeff")
    if len(line) > 1 and line[0] == line[-1] == '"' and line.count('"') == 2:
        line = line[1:-1]  # a header line wrapped in quotes as a whole (Novonix HPC)
    fields = line.split(delimiter)
    return [f.strip().strip('"').strip("'").strip() for f in fields]


@dataclass
class HeaderMatch:
    layout: Layout
    line_index: int  # 0-based line of the header in the head; -1: no header line (columns inferred)
    delimiter: str
    headers: list[str]
    score: float
    inferred: object = None  # an :class:`~cyclerkit.parsers._infer.Inference` for header-less files


def find_header(head: Head, layout: Layout) -> HeaderMatch | None:
    """Best header line for *layout* among the first lines of the head."""
    best: HeaderMatch | None = None
    since_best = 0
    for i, line in enumerate(head.lines[:MAX_HEADER_LINE]):
        if best is not None:
            since_best += 1
            # the header precedes the data: once found, a few more lines suffice
            if best.score >= 0.999 or since_best > 20:
                break
        if not head.wordy(i):
            continue
        for d in layout.delimiters:
            if d not in line:
                continue
            headers = split_fields(line, d, layout.header_prefix)
            if len(headers) < 3:
                continue
            s = layout.score(headers)
            if s >= layout.min_score and (best is None or s > best.score + 1e-9):
                best = HeaderMatch(layout, i, d, headers, s)
                since_best = 0
    return best


_WORD = re.compile(r"[A-Za-z\u00c0-\uffff]{2,}")


def _has_words(line: str) -> bool:
    """Cheap pre-filter: a header line has two alphabetic tokens or is mostly
    letters (terse headers such as ``t;U;I``); numeric data lines are not."""
    it = _WORD.finditer(line)
    if next(it, None) is not None and next(it, None) is not None:
        return True
    letters = sum(ch.isalpha() for ch in line)
    return letters >= 0.3 * max(1, len(line.replace(" ", "")))


def unique_names(headers: list[str]) -> list[str]:
    """Column names for the reader: blanks named, repeats numbered."""
    seen: dict[str, int] = {}
    out = []
    for h in headers:
        name = h or "_blank"
        if name in seen:
            seen[name] += 1
            name = f"{name}__{seen[name]}"
        else:
            seen[name] = 0
        out.append(name)
    return out


def preamble_meta(head: Head, layout: Layout, header_line: int) -> dict[str, str]:
    """Metadata values found by the layout's ``meta`` regexes in the lines
    before the header (and in the header line's own preamble for one-line
    preambles)."""
    text = "\n".join(head.lines[: header_line + 1])
    found: dict[str, str] = {}
    for key, patterns in layout.meta.items():
        for p in patterns:
            m = re.search(p, text, flags=re.IGNORECASE | re.MULTILINE)
            if m and m.group("v").strip():
                found[key] = m.group("v").strip()
                break
    return found


def parse_start(value: str, formats: tuple[str, ...]) -> _dt.datetime | None:
    """A preamble date by the first of *formats* that parses it, else None."""
    for fmt in formats:
        try:
            return _dt.datetime.strptime(value.strip(), fmt)
        except ValueError:
            continue
    return None


#: Formats tried for preamble dates ("Date of Test", "Started", ...).
PREAMBLE_DATE_FORMATS = (
    "%m/%d/%Y %H:%M:%S", "%m/%d/%Y %I:%M:%S %p", "%m/%d/%Y %I:%M %p", "%m/%d/%Y", "%d %B %Y, %I:%M:%S %p",
    "%d %B %Y", "%d.%m.%Y %H:%M:%S", "%Y-%m-%d %H:%M:%S", "%d-%b-%y %I:%M:%S %p", "%d-%b-%y",
    "%m/%d/%Y %H:%M:%S.%f", "%Y/%m/%d %H:%M:%S",
)


def closest_layout(head: Head, pool) -> str:
    """'; closest: arbin_csv (line 1) lacks voltage (a column like ...)' for messages."""
    best = None
    for lay in pool:
        for i, line in enumerate(head.lines[:60]):
            for d in lay.delimiters:
                if d not in line:
                    continue
                headers = split_fields(line, d, lay.header_prefix)
                n, missing = lay.missing_required(headers)
                if n >= 3 and missing and (best is None or n > best[0]):
                    best = (n, lay, i, missing)
    if best is None:
        return ""
    n, lay, i, missing = best
    what = ", ".join(f"{c.quantity_name} (a column like {lay.labels_for(c.target)})" for c in missing)
    return f"; closest: {lay.name} (header on line {i + 1}, {n} columns recognised) but it lacks {what}"


__all__ = ["Head", "HeaderMatch", "read_head", "looks_binary", "find_header", "split_fields", "unique_names",
           "preamble_meta", "parse_start", "PREAMBLE_DATE_FORMATS", "closest_layout", "HEAD_BYTES",
           "MAX_HEADER_LINE"]
