"""Declarative description of a cycler export layout.

A vendor layout is data, not code (the idea of the Battery Data Format
reader): magic tokens in the preamble, header synonyms with their unit, how
the current is signed, which preamble lines hold metadata.  Detection checks
in stages: binary magic / extension, preamble tokens, then header scores.
Adding a layout is a few declarative lines in the vendor's module.
"""
from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from typing import Callable, Mapping


@functools.lru_cache(maxsize=4096)
def _compiled(pattern: str) -> re.Pattern:
    return re.compile(pattern, flags=re.IGNORECASE)

#: Regex fragment that captures a unit written after a quantity name in any of
#: the usual ways: ``Current (A)``, ``Current(A)``, ``Current [A]``, ``I/mA``,
#: ``Current / A``, ``Voltage#V``.
_UNIT_TAIL = (r"\s*(?:[\(\[]\s*(?P<unit>[^\)\]]*?)\s*[\)\]]"
              r"|/\s*(?P<unit_slash>[^/\s][^/]*?)"
              r"|#(?P<unit_hash>\S+))?")


def with_unit(name: str, *, unit_required: bool = False) -> str:
    """Pattern for header ``name`` optionally followed by a unit.

    Parameters
    ----------
    name
        Regular expression of the quantity name (matched case-insensitively).
    unit_required
        If true the unit part must be present.
    """
    tail = _UNIT_TAIL if not unit_required else _UNIT_TAIL[:-1]
    return rf"(?:{name}){tail}"


def describe_pattern(pattern: str) -> str:
    """Readable words for a header pattern, for messages:
    ``with_unit("Test[ _]?Time")`` -> ``Test Time (unit)``,
    ``(?P<unit>m?Amps)`` -> ``Amps``."""
    unit = ""
    pattern = pattern.replace("<?", "").replace(">?", "")
    for tail in (_UNIT_TAIL, _UNIT_TAIL[:-1]):
        if pattern.endswith(tail):
            pattern, unit = pattern[: -len(tail)], " (unit)"
            break
    if pattern.startswith("(?:") and pattern.endswith(")"):
        pattern = pattern[3:-1]
    p = re.sub(r"\(\?P<unit>([^)]*)\)", lambda m: m.group(1).split("|")[0].replace("m?", ""), pattern)
    for a, b in (("[ _]?", " "), ("[ _]", " "), (" ?", " "), ("\\s*", " "), ("\\s+", " ")):
        p = p.replace(a, b)
    p = p.split("|")[0]
    p = re.sub(r"\\(.)", r"\1", p).replace("?", "").replace("#", "#")
    return re.sub(r"\s+", " ", p).strip() + unit


@dataclass(frozen=True)
class Column:
    """How one canonical column is found in the source header.

    Attributes
    ----------
    target
        Canonical BDF machine name, or ``"_state"`` (the vendor's mode / state
        column that decides the current sign) or ``"_datetime"`` (wall-clock
        timestamp) or ``"_capacity"`` (an unsigned per-step capacity).
    patterns
        Regular expressions, full-matched case-insensitively against the
        stripped header cell.  A named group ``unit`` (see :func:`with_unit`)
        captures the unit.
    quantity
        Physical quantity for unit conversion (``"current"``, ``"voltage"``,
        ``"time"``, ``"capacity"``, ``"energy"``, ``"power"``,
        ``"resistance"``, ``"temperature"``) or ``None``.
    unit
        Unit assumed when the header carries none (reported as "assumed").
    kind
        ``"float"``, ``"int"``, ``"str"``, ``"duration"`` (``1d 02:18:47.4``,
        ``130:57:00``), ``"datetime"`` (wall-clock string), ``"epoch"`` (Unix
        seconds) or ``"excel"`` (Excel serial days).
    required
        The layout is not detected unless this column is found.
    """

    target: str
    patterns: tuple[str, ...]
    quantity: str | None = None
    unit: str | None = None
    kind: str = "float"
    required: bool = False

    @property
    def quantity_name(self) -> str:
        """Plain words for the target (``voltage``, ``state / mode column``)."""
        special = {"_state": "state / mode column", "_datetime": "timestamp", "_exclude": "Exclude column",
                   "test_time_second": "test time"}
        return special.get(self.target, self.target.strip("_").split("_")[0])

    @property
    def label(self) -> str:
        """A readable example header for messages (``Voltage (V)``)."""
        return describe_pattern(self.patterns[0]) + (f" ({self.unit})" if self.unit and "(?P<unit" not in
                                                      self.patterns[0] else "")

    def match(self, header: str) -> re.Match | None:
        for p in self.patterns:
            m = _compiled(p).fullmatch(header)
            if m:
                return m
        return None


@dataclass(frozen=True)
class StateSign:
    """Current sign decided by a vendor state / mode column.

    Each tuple holds regular expressions full-matched (case-insensitively)
    against the stripped state value.  Rows in ``charge`` states get
    ``+|I|``, rows in ``discharge`` states ``-|I|``; rows in ``rest`` states
    keep their (near-zero) value.  A source that already signs its current
    consistently with the states is kept as it is, so a dynamic step whose
    current crosses zero inside one state is not flattened.
    """

    charge: tuple[str, ...]
    discharge: tuple[str, ...]
    rest: tuple[str, ...] = ()


@dataclass(frozen=True)
class Layout:
    """A delimited-text (or tabular) export layout.

    Attributes
    ----------
    name
        Format name used by ``--format`` and in the metadata.
    vendor
        Cycler maker / software.
    columns
        Header synonyms, see :class:`Column`.
    magic
        Regexes searched (case-insensitively, multi-line) in the first few KB;
        when given, at least one must match for the layout to be considered.
    delimiters
        Candidate field separators, tried in order.
    sign
        :class:`StateSign` where a state column decides the sign, else None.
    current_positive
        For sources signed without a state column: ``"charge"`` (BDF) or
        ``"discharge"`` (the current is negated on reading).
    datetime_formats
        ``strftime`` formats tried for ``_datetime`` columns (explicit, so
        that day/month order is never guessed).
    meta
        Canonical metadata field -> regexes with a group ``v`` searched in the
        preamble (``start_time``, ``channel``, ``cell_id``,
        ``software_version``, ``procedure``, ``capacity_Ah``).
    line_filter
        Regex a data line must match (e.g. the record rows of a hierarchical
        export); slow path, for small files only.
    line_skip
        With *line_filter*: regex of the other lines the layout expects (the
        cycle and step rows of a hierarchical export), skipped quietly; a line
        that is neither is skipped with a warning that names it.
    strip_line_quotes
        Data lines are wrapped in double quotes as a whole (Novonix HPC).
    header_prefix
        Characters stripped from the start of the header line (Basytec ``~``).
    min_score
        Fraction of the layout's columns that must be found for detection.
    priority
        Tie-breaker between layouts with equal scores (higher wins).
    """

    name: str
    vendor: str
    columns: tuple[Column, ...]
    magic: tuple[str, ...] = ()
    delimiters: tuple[str, ...] = (",", "\t", ";")
    sign: StateSign | None = None
    current_positive: str = "charge"
    datetime_formats: tuple[str, ...] = ()
    meta: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    line_filter: str | None = None
    line_skip: str | None = None
    strip_line_quotes: bool = False
    header_prefix: str = ""
    min_score: float = 0.5
    priority: int = 0
    description: str = ""
    # Optional hook ``(raw_columns, meta) -> None`` for a quirk that cannot be
    # said declaratively; keep it small and documented.
    fixup: Callable | None = None
    #: The vendor software's legacy 8-bit encoding: a body byte that is not
    #: UTF-8 in an otherwise ASCII file means the file is in this encoding.
    legacy_encoding: str | None = None
    #: The vendor's column order for exports saved without their header
    #: line (e.g. Bitrode): read by content inference when the data fit it.
    implied_header: tuple[str, ...] = ()
    #: The fixup reads or makes the wall-clock column (``_datetime``); when
    #: False the clock may be read lazily (only its two ends) as without a fixup.
    fixup_uses_clock: bool = True
    #: Regex of a line right after the header that holds the units (Digatron's
    #: ``,,,,,,,,[V],[A],[C],...``): skipped, and said so, when it matches.
    units_row: str | None = None
    #: Score by how much of the header the layout explains only (a generic
    #: layout must not win a vendor file by covering its own few names).
    explain_header: bool = False

    @property
    def required(self) -> tuple[Column, ...]:
        return tuple(c for c in self.columns if c.required)

    def match_header(self, headers: list[str]) -> dict[str, tuple[int, str | None, "Column"]]:
        """Map canonical targets to ``(column index, unit or None, Column)``.

        The first header matching a column's patterns wins; a header is used
        for one target only.
        """
        found: dict[str, tuple[int, str | None]] = {}
        used: set[int] = set()
        for col in self.columns:
            if col.target in found:
                continue
            for i, h in enumerate(headers):
                if i in used:
                    continue
                m = col.match(h)
                if m:
                    gd = m.groupdict()
                    unit = gd.get("unit") or gd.get("unit_slash") or gd.get("unit_hash")
                    found[col.target] = (i, unit.strip() if unit else None, col)
                    used.add(i)
                    break
        return found

    def score(self, headers: list[str]) -> float:
        """Header score in [0, 1]; 0 when a required column is missing.

        The larger of two fractions: how much of the layout's vocabulary the
        header covers, and how much of the header the layout explains (a
        schema-wide layout such as BDF covers little of its vocabulary but
        explains every column of its own files)."""
        if not headers:
            return 0.0
        # cheap rejection first: most lines of most files lack a required column
        for target in {c.target for c in self.required}:
            if not any(c.match(h) for c in self.columns if c.target == target for h in headers if h):
                return 0.0
        found = self.match_header(headers)
        if any(c.target not in found for c in self.required):
            return 0.0
        targets = {c.target for c in self.columns}
        named = sum(1 for h in headers if h)
        if self.explain_header:
            return len(found) / max(named, 1)
        return max(len(found) / max(len(targets), 1), len(found) / max(named, 1))

    def missing_required(self, headers: list[str]) -> tuple[int, list["Column"]]:
        """``(columns found, required columns missing)`` for messages."""
        found = self.match_header(headers)
        missing: dict[str, Column] = {}
        for c in self.required:  # one entry per quantity (a layout may give it several spellings)
            if c.target not in found:
                missing.setdefault(c.target, c)
        return len(found), list(missing.values())

    def labels_for(self, target: str, limit: int = 6) -> str:
        """Example headers of every spelling of *target*: ``'Ewe/V', 'Ecell/V' or '<Ewe/V>'``."""
        seen: list[str] = []
        for c in self.columns:
            if c.target != target:
                continue
            for p in c.patterns:
                lab = describe_pattern(p) + (f" ({c.unit})" if c.unit and "(?P<unit" not in p else "")
                if lab and lab not in seen:
                    seen.append(lab)
        seen = [repr(x) for x in seen[:limit]]
        return seen[0] if len(seen) == 1 else ", ".join(seen[:-1]) + " or " + seen[-1] if seen else repr(target)

    def column(self, target: str) -> Column:
        for c in self.columns:
            if c.target == target:
                return c
        raise KeyError(target)
