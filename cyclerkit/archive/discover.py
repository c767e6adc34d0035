"""Find the cycler exports in folder trees.

:func:`walk` lists candidate files under one or more roots (recursively,
following symbolic links without looping, in a stable sorted order, with
``--include`` / ``--exclude`` globs); :func:`sniff` decides from the name
and the first few kilobytes whether a file can be a cycler export;
:func:`iter_exports` is the two together.  Nothing here logs above DEBUG:
an archive's readmes, images and office documents are skipped silently.

What :func:`sniff` keeps
------------------------
- binary exports by their magic bytes (Parquet, MATLAB 5, Access ``.res``,
  BioLogic ``.mpr``), Excel workbooks whose strings hold a voltage and a
  current heading, Neware ``.ndax`` (a zip with ``.ndc`` members);
- text with a delimited line (3 or more fields) that names a voltage and a
  current (``Voltage(V)``, ``Volts``, ``Ewe/V``, ``U[V]``, ``Potential``,
  ``电压`` ... and ``Current``, ``Amps``, ``<I>/mA``, ``I[A]``, ``电流`` ...):
  every cycler writes both; or a frequency and an impedance (EIS exports);
- what it cannot judge but that a user would want reported: empty files and
  unknown binary content under an export's extension (``.csv``, ``.txt``,
  ``.res`` ...), and files it cannot open (permissions).  Those become
  catalogue rows with their error.

It skips hidden files and folders, office lock files (``~$...``), files whose
extension is never an export (images, PDF, Markdown, Word, code, archives ...),
files named README / LICENSE / SOURCES / CHANGELOG (which may quote an export's
header line), Office documents that are not workbooks, workbooks that do not
mention voltage and current, and text without such a header line.
"""
from __future__ import annotations

import fnmatch
import logging
import os
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence

_log = logging.getLogger("cyclerkit")

#: Extensions that are never a cycler export (lower case, with the dot).
NOT_EXPORT_EXTENSIONS = frozenset(
    ".png .jpg .jpeg .gif .bmp .tif .tiff .svg .webp .ico .heic .eps .ps .pdf .md .rst .html .htm .xml .css "
    ".js .doc .docx .ppt .pptx .odt .odp .rtf .tex .bib .py .pyc .ipynb .m .r .c .h .cpp .java .sh .bat .ps1 "
    ".exe .dll .so .dylib .zip .gz .tgz .bz2 .xz .7z .rar .tar .toml .yaml .yml .ini .cfg .json .lock .db "
    ".sqlite .lnk .url .mp4 .avi .mov .wav .mp3 .log .bak .tmp .pkl .npy .npz .h5 .hdf5 .pdf~".split())

#: Extensions under which unreadable or unrecognised content is still reported
#: (a damaged export is worth a catalogue row with its error).
EXPORT_EXTENSIONS = frozenset(
    ".csv .txt .tsv .dat .res .mpr .mpt .nda .ndax .xlsx .xls .mat .parquet .cex .raw .asc".split())

#: Names that describe an archive rather than hold data (any extension).
_DOC_NAMES = re.compile(r"^(readme|license|licence|sources|changelog|citation|notice|authors|copying)\b",
                        re.IGNORECASE)

_VOLTAGE = re.compile(r"volt|\bewe\b|ecell|potential|spannung|电压|\bu\s*[\[(/]|\bv\s*[\[(/]", re.IGNORECASE)
_CURRENT = re.compile(r"curr|amps?\b|\bamp[\s(\[]|strom|电流|<i>|\bi\s*[\[(/]", re.IGNORECASE)
_FREQUENCY = re.compile(r"freq", re.IGNORECASE)
_IMPEDANCE = re.compile(r"\bz\s*['\"]|\bzre|\bre\s*\(z|imped|z-?mag|\|z\|", re.IGNORECASE)
_SPLIT = re.compile(r"[,;\t]| {2,}")

_MAGIC = (b"PAR1", b"MATLAB 5.0 MAT-file", b"\x00\x01\x00\x00Standard Jet DB",
          b"\x00\x01\x00\x00Standard ACE DB", b"BIO-LOGIC MODULAR FILE")
#: Magic bytes of content that is never an export (images, PDF, archives, executables).
_NOT_EXPORT_MAGIC = (b"\x89PNG", b"\xff\xd8\xff", b"GIF8", b"%PDF", b"\x1f\x8b", b"BZh", b"7z\xbc\xaf",
                     b"Rar!", b"\x7fELF", b"MZ", b"II*\x00", b"MM\x00*", b"RIFF", b"\x00\x00\x01\x00")

HEAD_BYTES = 64 * 1024


@dataclass(frozen=True)
class Found:
    """A file found under a root.

    Attributes
    ----------
    path : Path
        The file as reached by the walk (through symbolic links, not resolved).
    root : Path
        The root it was found under.
    relative : str
        Its path relative to *root*, POSIX separators.
    """

    path: Path
    root: Path
    relative: str


def _matches(rel: str, name: str, patterns: Sequence[str]) -> bool:
    return any(fnmatch.fnmatch(rel, p) or fnmatch.fnmatch(name, p) for p in patterns)


def _skipped_name(name: str) -> bool:
    return name.startswith(".") or name.startswith("~$") or name in ("Thumbs.db", "desktop.ini")


def walk(roots: Iterable[str | os.PathLike], *, include: Sequence[str] | None = None,
         exclude: Sequence[str] | None = None, recursive: bool = True) -> Iterator[Found]:
    """Files under *roots* (a root may itself be a file), sorted within each folder.

    Symbolic links to files and folders are followed; a folder already visited
    (same device and inode: a link loop, or two links to one folder) is not
    entered again.  Broken links and files that cannot be examined are skipped
    (DEBUG log).  *include* / *exclude* are shell globs matched against the path
    relative to the root and against the file name; an excluded folder is not
    entered.  Hidden files and folders (``.name``) are skipped.

    Yields
    ------
    Found
    """
    include = list(include or [])
    exclude = list(exclude or [])
    for root in roots:
        root = Path(root)
        try:
            st = root.stat()
        except OSError as exc:
            _log.debug(f"batch: skipping {root}: {exc.strerror or exc}")
            continue
        if not root.is_dir():
            if not (include and not _matches(root.name, root.name, include)) and \
                    not _matches(root.name, root.name, exclude):
                yield Found(root, root.parent, root.name)
            continue
        seen = {(st.st_dev, st.st_ino)}
        for folder, dirs, files in os.walk(root, followlinks=True, onerror=_walk_error):
            rel_dir = os.path.relpath(folder, root)
            rel_dir = "" if rel_dir == "." else rel_dir.replace(os.sep, "/") + "/"
            keep = []
            for d in sorted(dirs):
                if _skipped_name(d) or _matches(rel_dir + d, d, exclude) or not recursive:
                    continue
                try:
                    dst = os.stat(os.path.join(folder, d))
                except OSError as exc:
                    _log.debug(f"batch: skipping folder {os.path.join(folder, d)}: {exc.strerror or exc}")
                    continue
                key = (dst.st_dev, dst.st_ino)
                if key in seen:
                    _log.debug(f"batch: not entering {os.path.join(folder, d)} again (link loop or second link)")
                    continue
                seen.add(key)
                keep.append(d)
            dirs[:] = keep
            for f in sorted(files):
                rel = rel_dir + f
                if _skipped_name(f) or _matches(rel, f, exclude) or (include and not _matches(rel, f, include)):
                    continue
                p = Path(folder, f)
                try:
                    if not p.is_file():  # broken link, link loop (ELOOP), socket, fifo
                        _log.debug(f"batch: skipping {p}: not a regular file (broken or looping link?)")
                        continue
                except OSError as exc:
                    _log.debug(f"batch: skipping {p}: {exc.strerror or exc}")
                    continue
                yield Found(p, root, rel)


def _walk_error(exc: OSError) -> None:
    _log.debug(f"batch: cannot list {exc.filename}: {exc.strerror or exc}")


def _header_line(text: str) -> bool:
    for line in text.splitlines()[:400]:
        if len(line) > 20000:
            continue
        fields = [f for f in _SPLIT.split(line) if f.strip()]
        if len(fields) < 3:
            continue
        if any(_VOLTAGE.search(f) for f in fields) and any(_CURRENT.search(f) for f in fields):
            return True
        # impedance exports (Maccor .EDA, EC-Lab PEIS) tabulate frequency and impedance instead
        if any(_FREQUENCY.search(f) for f in fields) and any(_IMPEDANCE.search(f) for f in fields):
            return True
    return False


def _decode(raw: bytes) -> str:
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        return raw.decode("utf-16", errors="replace")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _looks_binary(raw: bytes) -> bool:
    sample = raw[:8192]
    if sample.startswith((b"\xff\xfe", b"\xfe\xff")):  # UTF-16 text (some Windows exports)
        return False
    if b"\x00" in sample[:512] or sample.count(b"\x00") > 0.01 * max(len(sample), 1):
        return True
    ctrl = sum(1 for b in sample if b < 9 or 13 < b < 32)
    return ctrl > 0.05 * max(len(sample), 1)


def _workbook_mentions_quantities(path: Path) -> bool | None:
    """For an Office zip: True if a workbook whose strings name voltage and
    current, False if not (or not a workbook), None if a Neware ``.ndax``."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            if any(n.endswith(".ndc") for n in names):
                return None
            if not any(n.startswith("xl/") for n in names):
                return False
            texts = []
            for member in ("xl/sharedStrings.xml", "xl/workbook.xml"):
                if member in names:
                    with zf.open(member) as fh:
                        texts.append(fh.read(HEAD_BYTES * 4).decode("utf-8", errors="replace"))
            sheets = sorted(n for n in names if n.startswith("xl/worksheets/sheet"))[:3]
            for s in sheets:  # inline strings in sheets written without a shared-string table
                with zf.open(s) as fh:
                    texts.append(fh.read(HEAD_BYTES).decode("utf-8", errors="replace"))
    except (zipfile.BadZipFile, OSError, KeyError):
        return True  # a damaged workbook: let the reader say what is wrong
    text = re.sub(r"<[^>]+>", " ", " ".join(texts))
    return bool(_VOLTAGE.search(text) and _CURRENT.search(text))


def sniff(path: str | os.PathLike) -> str | None:
    """``None`` if *path* may be a cycler export, else why it is skipped.

    Reads at most the first 64 kB (and, for a workbook, its shared strings).
    Files that cannot be opened under an export's extension return ``None``
    (the reader then reports the error).
    """
    p = Path(path)
    name = p.name
    ext = p.suffix.lower()
    if _skipped_name(name):
        return "hidden or lock file"
    if ext in NOT_EXPORT_EXTENSIONS:
        return f"{ext} files are not cycler exports"
    if _DOC_NAMES.match(name):
        return "documentation file"
    known_ext = ext in EXPORT_EXTENSIONS or (ext[1:].isdigit() and len(ext) >= 3)  # Maccor .001 ...
    try:
        with open(p, "rb") as fh:
            raw = fh.read(HEAD_BYTES)
    except OSError as exc:
        return None if known_ext else f"cannot be read ({exc.strerror or exc})"
    if not raw.strip():
        return None if known_ext else "empty file"
    if raw.startswith(_MAGIC):
        return None
    if raw.startswith(b"PK\x03\x04"):
        verdict = _workbook_mentions_quantities(p)
        if verdict is False:
            return "office document or archive that is not a cycler export"
        return None
    if raw.startswith(b"\xd0\xcf\x11\xe0"):  # OLE2: legacy .xls (Arbin) or .doc / .ppt
        return None if ext in (".xls", ".res") else "legacy office document"
    if raw.startswith(_NOT_EXPORT_MAGIC):
        return "image, PDF, archive or program"
    if _looks_binary(raw):
        return None if known_ext else "binary content of no known cycler format"
    if _header_line(_decode(raw)):
        return None
    return "text without a voltage and current header line"


def iter_exports(roots: Iterable[str | os.PathLike], *, include: Sequence[str] | None = None,
                 exclude: Sequence[str] | None = None, recursive: bool = True) -> Iterator[Found]:
    """The files under *roots* that :func:`sniff` takes for cycler exports
    (see :func:`walk` for the options)."""
    for found in walk(roots, include=include, exclude=exclude, recursive=recursive):
        why = sniff(found.path)
        if why is None:
            yield found
        else:
            _log.debug(f"batch: skipping {found.path}: {why}")


__all__ = ["Found", "walk", "sniff", "iter_exports", "NOT_EXPORT_EXTENSIONS", "EXPORT_EXTENSIONS"]
