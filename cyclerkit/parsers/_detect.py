"""Stage 3 of detection: score the header lines of a text export against a pool
of declarative layouts, and say which layout came closest when none fits."""
from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

from ..errors import ParseError, UnknownFormatError
from ._layout import Layout
from ._head import Head, HeaderMatch, closest_layout, find_header, read_head
from ._text import read_delimited


def best_layout(path: Path, head: Head, pool: Sequence[Layout]) -> tuple[Layout, HeaderMatch]:
    """The layout of *pool* whose header fits *head* best (magic tokens first).

    Raises
    ------
    UnknownFormatError
        No layout fits, or two fit equally well.
    """
    head_text = "\n".join(head.lines[:60])
    by_magic = [lay for lay in pool if lay.magic and any(
        re.search(m, head_text, flags=re.IGNORECASE | re.MULTILINE) for m in lay.magic)]
    scored = []
    for lay in (by_magic or pool):
        if lay.magic and lay not in by_magic:
            continue
        hm = find_header(head, lay)
        if hm is not None:
            scored.append((hm.score, lay.priority, lay.name, hm, lay))
    if not scored and by_magic:
        # a magic token matched but its columns did not: try the rest
        for lay in pool:
            if lay.magic:
                continue
            hm = find_header(head, lay)
            if hm is not None:
                scored.append((hm.score, lay.priority, lay.name, hm, lay))
    if not scored:
        from ._infer import infer_headerless
        inferred = infer_headerless(head, pool)
        if inferred is not None:
            return inferred.layout, inferred
        first = head.lines[0][:80] if head.lines else ""
        tried = sorted(lay.name for lay in pool)
        closest = closest_layout(head, pool)
        raise UnknownFormatError(str(path), f"not a known cycler export: first line {first!r}; no header "
                                 f"matched the formats {tried}{closest} (use --format, or generic_csv with --map)")
    scored.sort(key=lambda s: (s[0], s[1]), reverse=True)
    best = scored[0]
    if len(scored) > 1 and abs(scored[1][0] - best[0]) < 1e-9 and scored[1][1] == best[1]:
        raise UnknownFormatError(str(path), f"ambiguous: formats {best[2]!r} and {scored[1][2]!r} fit the header "
                                 "equally well; choose one with --format")
    return best[4], best[3]


def read_layouts(path: str | Path, layouts: Sequence[Layout], *, tz: str = "UTC", sign: str | None = None):
    """Read *path* as whichever of *layouts* fits its header best (a vendor's dialects).

    Returns
    -------
    (pandas.DataFrame, RecordMetadata)
    """
    p = Path(path)
    if not p.exists():
        raise ParseError(str(p), "no such file")
    if len(layouts) == 1:
        return read_delimited(p, layouts[0], tz=tz, sign=sign)
    head = read_head(p)
    if not head.raw.strip():
        raise ParseError(str(p), "file is empty")
    lay, hm = best_layout(p, head, layouts)
    return read_delimited(p, lay, tz=tz, head=head, header=hm, sign=sign)
