"""The content of a report, independent of its output format.

A :class:`Report` is a title, key figures, sections of blocks (:class:`Paragraph`,
:class:`KeyValues`, :class:`Table`, :class:`Figure`, :class:`Notes`) and the list of what
was missing.  :mod:`.html` and :mod:`.pdf` lay the same object out, so both documents hold
the same content.  Every string is plain text; the renderers escape it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Union


@dataclass
class Paragraph:
    text: str
    kind: str = ""            # "" | "warning" | "muted"


@dataclass
class KeyValues:
    items: list[tuple[str, str]]


@dataclass
class Table:
    columns: list[str]
    rows: list[list[str]]
    title: str = ""
    #: per row: "" or "flagged" (at a bound, not within tolerance) or "extrapolated"
    row_classes: list[str] = field(default_factory=list)
    note: str = ""
    #: HTML only: also offer the full table (every column) folded away
    full: "Table | None" = None


@dataclass
class Figure:
    """A figure: ``draw(fig)`` draws into a matplotlib Figure or SubFigure of *size_in* (inches)."""

    key: str
    title: str
    draw: Callable
    size_in: tuple[float, float] = (7.1, 4.0)
    caption: str = ""


@dataclass
class Notes:
    """Flags or explanations: (headline, explanation, what to do)."""

    items: list[tuple[str, str, str]]


Block = Union[Paragraph, KeyValues, Table, Figure, Notes]


@dataclass
class Section:
    id: str
    title: str
    blocks: list[Block] = field(default_factory=list)


@dataclass
class Report:
    title: str
    subtitle: str = ""
    key_figures: list[tuple[str, str]] = field(default_factory=list)
    sections: list[Section] = field(default_factory=list)
    missing: list[tuple[str, str, str]] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)

    def figures(self) -> list[Figure]:
        return [b for s in self.sections for b in s.blocks if isinstance(b, Figure)]


def fmt(x, spec: str = ".4g", unit: str = "", none: str = "–") -> str:
    """A number for a table or text: *none* for None/NaN/non-numbers."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return none
    if v != v or v in (float("inf"), float("-inf")):
        return none
    if spec.endswith("d"):
        return f"{int(round(v)):{spec}}{unit}"
    return f"{v:{spec}}{unit}"
