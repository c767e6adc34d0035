"""Exports saved without their header line: columns inferred from content.

Two ways, tried in order on the first rows of the file:

1. a vendor layout that declares its column order
   (:attr:`~._layout.Layout.implied_header`, e.g. Bitrode) is taken when the
   field count matches and every mapped column holds what it should: a
   monotone time, integer step / cycle counters, a voltage inside 0-10 V, a
   state column of the vendor's words (``REST`` / ``CHRG`` / ``DCHG``) with
   no current in rest rows;
2. otherwise, for a file whose first line is data, each column is scored
   for the roles time, voltage and current from what it holds (time:
   monotone with many distinct values; voltage: inside 0-10 V, never zero,
   narrow spread, not integer; current: exact zeros or sign changes, with
   edges where the voltage jumps; power is told from current by ``P = U I``).
   A role whose runner-up scores close to the winner is reported as
   *uncertain* in the warnings and in ``meta.extra["inferred_columns"]``:
   a wrong inference is never made silently.  The current sign then comes
   from the voltage response (:mod:`._sign`).

Either way the warnings say that the columns were inferred, and from what.
"""
from __future__ import annotations

import csv
import io
import re
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParseError
from ..schema import RecordMetadata
from ._head import Head, HeaderMatch
from ._layout import Column, Layout, StateSign

#: Lines of the head used for the inference.
SAMPLE_LINES = 3000
#: A runner-up within this fraction of the winner makes a role uncertain.
MARGIN = 0.8

#: State words of the common cyclers, for a header-less state column.
GENERIC_STATES = StateSign(
    charge=(r"CHRG", r"CHG", r"CHARGE", r"C", r"CC[ _-]?CHG", r"CCCV[ _-]?CHG", r"CV[ _-]?CHG"),
    discharge=(r"DCHG", r"DCHRG", r"DCH", r"DISCHARGE", r"D", r"CC[ _-]?DCHG", r"CC[ _-]?DCH"),
    rest=(r"REST", r"R", r"PAUSE", r"OCV", r"O", r"P"),
)


@dataclass
class Inference:
    """The outcome of a header-less read: which column plays which role."""

    how: str  # "vendor layout 'bitrode_csv'" or "content scores"
    roles: dict[str, int]  # canonical target -> 0-based column
    evidence: dict[str, str] = field(default_factory=dict)
    uncertain: list[str] = field(default_factory=list)

    def describe(self, meta: RecordMetadata) -> None:
        cols = ", ".join(f"{t} = column {k + 1}" for t, k in self.roles.items() if not t.startswith("_"))
        extra = [f"{t.strip('_')} = column {k + 1}" for t, k in self.roles.items() if t.startswith("_")]
        meta.extra["inferred_columns"] = {"how": self.how, "roles": {t: k + 1 for t, k in self.roles.items()},
                                          "evidence": self.evidence, "uncertain": self.uncertain}
        note = f"no header line: columns inferred from content ({self.how}): {cols}"
        if extra:
            note += " (" + ", ".join(extra) + ")"
        if self.uncertain:
            meta.extra["inference_uncertain"] = True
            note += "; UNCERTAIN: " + "; ".join(self.uncertain) + " - check them, or read with --map"
        meta.warn(note)


def _data_like(line: str) -> bool:
    tokens = [t.strip().strip('"') for t in re.split(r"[,\t;]", line) if t.strip()]
    if len(tokens) < 3:
        return False
    numeric = sum(1 for t in tokens if _is_number(t))
    return numeric >= 0.5 * len(tokens)


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def _table(head: Head) -> tuple[str, list[list[str]]] | None:
    """Delimiter and rows of the head when it is header-less data."""
    lines = [ln.lstrip("\ufeff") for ln in head.lines[:SAMPLE_LINES] if ln.strip()]
    if not head.complete and len(lines) > 1:
        lines = lines[:-1]
    if len(lines) < 3 or not _data_like(lines[0]):
        return None
    best = None
    for d in (",", "\t", ";"):
        rows = list(csv.reader(io.StringIO("\n".join(lines)), delimiter=d, quotechar='"'))
        counts = Counter(len(r) for r in rows)
        m, c = counts.most_common(1)[0]
        if m >= 3 and c >= 0.9 * len(rows) and (best is None or m > best[0]):
            best = (m, d, [r for r in rows if len(r) == m])
    if best is None:
        return None
    return best[1], best[2]


def _numbers(col: list[str]) -> np.ndarray:
    out = np.full(len(col), np.nan)
    for k, s in enumerate(col):
        try:
            out[k] = float(s)
        except ValueError:
            pass
    return out


def _monotone(x: np.ndarray) -> float:
    d = np.diff(x[np.isfinite(x)])
    return float((d >= 0).mean()) if d.size else 0.0


def _time_like(x: np.ndarray) -> bool:
    """Never decreasing *and* mostly increasing (a constant current is neither)."""
    d = np.diff(x[np.isfinite(x)])
    return bool(d.size) and float((d >= 0).mean()) >= 0.99 and float((d > 0).mean()) >= 0.5


def _integer(x: np.ndarray) -> bool:
    f = x[np.isfinite(x)]
    return f.size > 0 and bool(np.all(f == np.round(f)))


# ------------------------------------------------------------------ vendor layouts
def _fits(layout: Layout, columns: list[list[str]]) -> tuple[dict[str, int], list[str]]:
    """Mapping of the layout's implied header, and what in the data contradicts it."""
    names = list(layout.implied_header) + [""] * max(0, len(columns) - len(layout.implied_header))
    mapping = layout.match_header(names)
    problems: list[str] = []
    roles = {t: idx for t, (idx, _, _) in mapping.items()}
    nums = {t: _numbers(columns[idx]) for t, idx in roles.items()}
    for target, (idx, _, spec) in mapping.items():
        x = nums[target]
        n_ok = np.isfinite(x).mean()
        if spec.kind in ("float", "int"):
            if n_ok < 0.95:
                problems.append(f"column {idx + 1} ({target}) is not numeric")
                continue
            if target == "test_time_second" and _monotone(x) < 0.99:
                problems.append(f"column {idx + 1} (time) is not monotone")
            elif target == "voltage_volt" and not (np.nanmin(x) >= 0 and np.nanmax(x) <= 10):
                problems.append(f"column {idx + 1} (voltage) is outside 0-10 V")
            elif spec.kind == "int" and not _integer(x):
                problems.append(f"column {idx + 1} ({target}) is not an integer counter")
        elif target == "_state" and layout.sign is not None:
            words = {s.strip() for s in columns[idx] if s.strip()}
            rule = layout.sign
            known = [w for w in words if any(re.fullmatch(p, w, re.I) for p in rule.charge + rule.discharge + rule.rest)]
            if len(known) < len(words) or not words:
                problems.append(f"column {idx + 1} (state) holds {sorted(words - set(known))[:4]}, not the "
                                f"{layout.vendor} states")
            elif "current_ampere" in nums:
                i = nums["current_ampere"]
                rest = np.array([any(re.fullmatch(p, s.strip(), re.I) for p in rule.rest) for s in columns[idx]])
                imax = np.nanmax(np.abs(i)) if np.isfinite(i).any() else 0
                if rest.any() and imax > 0 and np.nanmax(np.abs(i[rest])) > 0.01 * imax:
                    problems.append("current is not zero in rest rows")
        elif n_ok > 0.5 and spec.kind == "str":
            problems.append(f"column {idx + 1} ({target}) holds numbers, not words")
    for need in ("test_time_second", "voltage_volt", "current_ampere"):
        if need not in roles:
            problems.append(f"the {layout.vendor} column order has no {need}")
    return roles, problems


# ------------------------------------------------------------------ content scores
def _scores(num: list[np.ndarray], raw: list[list[str]]) -> dict[str, list[tuple[float, int, str]]]:
    """Per role, ``(score, column, why)`` sorted best first."""
    out: dict[str, list[tuple[float, int, str]]] = {"test_time_second": [], "voltage_volt": [], "current_ampere": []}
    n = len(num[0]) if num else 0
    for k, x in enumerate(num):
        fin = np.isfinite(x)
        if fin.mean() < 0.95 or n < 3:
            continue
        f = x[fin]
        distinct = len(np.unique(f)) / len(f)
        if np.ptp(f) == 0:
            continue
        mono = _monotone(x)
        timelike = _time_like(x)
        if timelike and f[0] >= 0:
            d = np.diff(f)
            counter = _integer(f) and np.all(d == 1)
            s = mono * distinct * (0.5 if counter else 1.0)
            out["test_time_second"].append((s, k, f"monotone, {distinct:.0%} distinct values"
                                            + (" (a counter?)" if counter else "")))
        zeros = float((f == 0).mean())
        if f.min() >= 0 and f.max() <= 10 and zeros < 0.01 and not timelike:
            spread = (np.percentile(f, 99) - np.percentile(f, 1)) / max(np.median(f), 1e-9)
            s = (1 - zeros) * (0.1 if _integer(f) else 1.0) * (1.0 if spread < 1.5 else 0.3)
            out["voltage_volt"].append((s, k, f"{f.min():.3g}..{f.max():.3g}, never zero"))
        signs = np.sign(f)
        if (zeros > 0 or (signs > 0).any() and (signs < 0).any()) and not timelike:
            out["current_ampere"].append((1.0, k, f"{zeros:.0%} exact zeros"
                                          + (", both signs" if (signs < 0).any() and (signs > 0).any() else "")))
    for role in out:
        out[role].sort(key=lambda s: -s[0])
    return out


def _edge_score(i: np.ndarray, v: np.ndarray) -> float:
    """How well the jumps of a current candidate line up with voltage jumps."""
    di, dv = np.abs(np.diff(i)), np.abs(np.diff(v))
    ok = np.isfinite(di) & np.isfinite(dv)
    if ok.sum() < 3 or di[ok].std() == 0 or dv[ok].std() == 0:
        return 0.0
    return max(0.0, float(np.corrcoef(di[ok], dv[ok])[0, 1]))


def _power_of(p: np.ndarray, i: np.ndarray, v: np.ndarray) -> bool:
    """True when *p* is ``i * v`` (a power column, not the current)."""
    loaded = np.isfinite(p) & np.isfinite(i) & (np.abs(i) > 0)
    if loaded.sum() < 3:
        return False
    rel = np.abs(p[loaded] - i[loaded] * v[loaded]) / np.maximum(np.abs(p[loaded]), 1e-12)
    return float(np.median(rel)) < 0.05


def _current_rival(num: list[np.ndarray], roles: dict[str, int], best: tuple, v: np.ndarray) -> int | None:
    """A column that is no current candidate (no exact zero, one sign: a rest read as 0.01 A) but
    steps where the chosen one does, as a current would: the choice between them is not certain
    (a power column rounded to 0.0 W at rest looks more like a current than the current)."""
    i = num[best[1]]
    for k, x in enumerate(num):
        if k in roles.values() or k == best[1]:
            continue
        fin = np.isfinite(x)
        d = np.abs(np.diff(x[fin]))
        if fin.mean() < 0.95 or d.size < 3 or d.max() == 0 or _time_like(x) or _power_of(x, i, v):
            continue
        if float(np.median(d)) > 0.01 * float(d.max()):
            continue  # not piecewise constant (a step time, a capacity counting through a load)
        if _edge_score(x, v) >= MARGIN * best[0]:
            return k
    return None


def _generic(delimiter: str, rows: list[list[str]]) -> tuple[Layout, list[str], Inference] | None:
    m = len(rows[0])
    raw = [[r[k].strip() for r in rows] for k in range(m)]
    num = [_numbers(c) for c in raw]
    scores = _scores(num, raw)
    roles: dict[str, int] = {}
    evidence: dict[str, str] = {}
    uncertain: list[str] = []
    for role in ("test_time_second", "voltage_volt"):
        cands = [c for c in scores[role] if c[1] not in roles.values()]
        if not cands:
            return None
        best = cands[0]
        roles[role], evidence[role] = best[1], best[2]
        if len(cands) > 1 and cands[1][0] >= MARGIN * best[0]:
            uncertain.append(f"{role.split('_')[0]}: column {best[1] + 1} or column {cands[1][1] + 1}")
    v = num[roles["voltage_volt"]]
    cands = []
    for _, k, why in scores["current_ampere"]:
        if k in roles.values():
            continue
        cands.append((_edge_score(num[k], v), k, why))
    cands.sort(key=lambda c: -c[0])
    # a power column (P = U I) looks like the current: keep the current
    cands = [c for c in cands if not any(_power_of(num[c[1]], num[o[1]], v) for o in cands if o[1] != c[1])]
    if not cands or cands[0][0] <= 0.05:
        return None
    best = cands[0]
    roles["current_ampere"], evidence["current_ampere"] = best[1], f"{best[2]}, edges match the voltage " \
                                                                     f"(r = {best[0]:.2f})"
    rival = cands[1][1] if len(cands) > 1 and cands[1][0] >= MARGIN * best[0] else _current_rival(num, roles, best, v)
    if rival is not None:
        uncertain.append(f"current: column {best[1] + 1} or column {rival + 1}")
    state = None
    for k, col in enumerate(raw):
        words = {s for s in col if s}
        if k in roles.values() or not words or len(words) > 12 or any(_is_number(w) for w in words):
            continue
        rule = GENERIC_STATES
        if all(any(re.fullmatch(p, w, re.I) for p in rule.charge + rule.discharge + rule.rest) for w in words):
            state = k
            break
    names = [f"column {k + 1}" for k in range(m)]
    columns = [Column("test_time_second", (re.escape(names[roles["test_time_second"]]),), "time", unit="s"),
               Column("voltage_volt", (re.escape(names[roles["voltage_volt"]]),), "voltage", unit="V"),
               Column("current_ampere", (re.escape(names[roles["current_ampere"]]),), "current", unit="A")]
    if state is not None:
        roles["_state"] = state
        columns.append(Column("_state", (re.escape(names[state]),), kind="str"))
    layout = Layout(name="headerless_csv", vendor="header-less text", columns=tuple(columns),
                    delimiters=(delimiter,), sign=GENERIC_STATES if state is not None else None,
                    current_positive="infer", min_score=0.0,
                    description="delimited text without a header line, columns inferred from content")
    inf = Inference("content scores; units assumed s, V, A", roles, evidence, uncertain)
    return layout, names, inf


def infer_headerless(head: Head, pool, *, forced: bool = False) -> HeaderMatch | None:
    """A :class:`~._head.HeaderMatch` for a file without a header line, or None.

    Parameters
    ----------
    pool
        Layouts to try (their :attr:`~._layout.Layout.implied_header`).
    forced
        The user named the format: a vendor column order that does not fit
        is an error saying why; the generic inference is not tried unless
        the forced layout is ``headerless_csv``.

    Raises
    ------
    ParseError
        *forced* and the data contradict the layout's column order.
    """
    found = _table(head)
    if found is None:
        return None
    delimiter, rows = found
    columns = [[r[k] for r in rows] for k in range(len(rows[0]))]
    reasons = []
    for lay in pool:
        if not lay.implied_header or delimiter not in lay.delimiters:
            continue
        n = len(lay.implied_header)
        if len(columns) not in (n, n + 1):
            reasons.append(f"{lay.name} has {n} columns, the file {len(columns)}")
            continue
        roles, problems = _fits(lay, columns)
        if problems:
            reasons.append(f"{lay.name}: " + "; ".join(problems))
            continue
        headers = list(lay.implied_header) + [""] * (len(columns) - n)
        inf = Inference(f"the {lay.vendor} column order ({lay.name})", roles,
                        {t: f"column {k + 1} fits" for t, k in roles.items()})
        return HeaderMatch(lay, -1, delimiter, headers, 1.0, inf)
    if forced and not any(lay.name == "headerless_csv" for lay in pool):
        if reasons:
            raise ParseError(head.path, "no header line, and the data do not fit the vendor's column order: "
                             + "; ".join(reasons))
        return None
    generic = _generic(delimiter, rows)
    if generic is None:
        return None
    layout, names, inf = generic
    return HeaderMatch(layout, -1, delimiter, names, 0.5, inf)


__all__ = ["infer_headerless", "Inference", "GENERIC_STATES"]
