"""The current sign: BDF's ``current_ampere > 0`` charges the cell.

Three sources of truth, in this order:

1. the user (``sign="charge-positive"`` / ``"discharge-positive"``,
   ``--sign`` on the command line);
2. the vendor: a state / mode column (:class:`~._layout.StateSign`) or the
   layout's documented convention (``current_positive``);
3. the cell itself: the voltage response.  A cell's voltage jumps *up* when
   the current steps towards charge (the ohmic drop ``R0 * dI``) and drifts up
   while it charges; it falls on discharge.  Counting current edges and
   loaded stretches where voltage and current move together or against each
   other tells how the source signs its current.

The response is evidence for layouts that say nothing (plain
Time/Current/Voltage sheets, header-less files: ``current_positive="infer"``),
and a check everywhere else: a vendor rule the data contradict gets a
warning.  Every decision and its evidence go into ``meta.extra["current_sign"]``
so ``cyclerkit info`` can show why.
"""
from __future__ import annotations

import re
import threading
from dataclasses import asdict, dataclass

import numpy as np
import pyarrow as pa

from ..schema import RecordMetadata
from . import _threads
from ._arrow import dictionary, to_numpy
from ._layout import Layout, StateSign
from ._sanity import median

#: The user's override values.
SIGN_CHOICES = ("charge-positive", "discharge-positive")

#: Share of the decisive observations that must agree for a decision.
AGREEMENT = 0.8
#: Decisive observations needed for a decision.
MIN_OBSERVATIONS = 3


def encode_text(values) -> tuple[np.ndarray, list]:
    """Dictionary-encode text values: per-row codes (-1 for empty) and the
    trimmed distinct values.  Trimming the few distinct values, not every
    row, keeps this cheap on millions of rows."""
    if isinstance(values, pa.ChunkedArray):
        values = values.combine_chunks()
    if not isinstance(values, pa.Array):
        values = pa.array(np.asarray(values, dtype=object), type=pa.string(), from_pandas=True)
    if pa.types.is_dictionary(values.type):
        enc = values
    else:
        import pyarrow.compute as pc  # here: its import (~0.1 s) is not needed for dictionary columns
        enc = pc.dictionary_encode(values)
    codes = to_numpy(enc.indices, fill=-1).astype(np.int64)
    raw = [("" if u is None else str(u)).strip(" \t\r\"'") for u in enc.dictionary.to_pylist()]
    # distinct raw values may trim to the same label: merge them
    labels = list(dict.fromkeys(u for u in raw if u))
    pos = {u: k for k, u in enumerate(labels)}
    remap = np.array([pos.get(u, -1) for u in raw] + [-1], dtype=np.int64)
    return remap[codes], labels


def state_codes(states, rule: StateSign) -> tuple[np.ndarray, dict[str, str]]:
    """+1 charge, -1 discharge, 0 rest, NaN other, per row (vectorised via
    the few unique state values)."""
    codes, uniques = encode_text(states)
    mapping: dict[str, str] = {}
    val = np.full(len(uniques) + 1, np.nan)
    for k, u in enumerate(uniques):
        if any(re.fullmatch(p, u, flags=re.IGNORECASE) for p in rule.charge):
            val[k], mapping[u] = 1.0, "charge"
        elif any(re.fullmatch(p, u, flags=re.IGNORECASE) for p in rule.discharge):
            val[k], mapping[u] = -1.0, "discharge"
        elif any(re.fullmatch(p, u, flags=re.IGNORECASE) for p in rule.rest):
            val[k], mapping[u] = 0.0, "rest"
        else:
            mapping[u] = "other"
    return val[codes], mapping


def step_type_from_states(code: np.ndarray) -> pa.DictionaryArray:
    """Canonical step types (``CHG``, ``DCH``, ``REST``, ``OTHER``) of the state codes."""
    idx = np.where(code == 1.0, 0, np.where(code == -1.0, 1, np.where(code == 0.0, 2, 3)))
    cats = np.array(["CHG", "DCH", "REST", "OTHER"], dtype=object)
    used = np.flatnonzero(np.bincount(idx, minlength=4))  # np.unique's values, without sorting every row
    remap = np.full(4, -1)
    remap[used] = np.arange(len(used))
    return dictionary(remap[idx], list(cats[used]))


@dataclass
class SignEvidence:
    """What the voltage says about the sign of a current column.

    ``edges_*``: current steps across which the voltage jumped with (agree)
    or against (against) the current change, if the current were positive on
    charge; ``drift_*``: loaded stretches over which the voltage drifted with
    or against the current's sign.
    """

    edges_agree: int = 0
    edges_against: int = 0
    drift_agree: int = 0
    drift_against: int = 0

    @property
    def agree(self) -> int:
        return self.edges_agree + self.drift_agree

    @property
    def against(self) -> int:
        return self.edges_against + self.drift_against

    @property
    def decision(self) -> str | None:
        """``"charge"`` (positive = charge), ``"discharge"`` or None (uncertain)."""
        n = self.agree + self.against
        if n < MIN_OBSERVATIONS:
            return None
        if self.agree >= AGREEMENT * n:
            return "charge"
        if self.against >= AGREEMENT * n:
            return "discharge"
        return None

    def flipped(self) -> "SignEvidence":
        return SignEvidence(self.edges_against, self.edges_agree, self.drift_against, self.drift_agree)

    def text(self) -> str:
        return (f"voltage response: {self.edges_agree} current edges with the voltage jumping the same way, "
                f"{self.edges_against} the other way; {self.drift_agree} loaded stretches drifting with the "
                f"current, {self.drift_against} against")

    def to_dict(self) -> dict:
        return {**asdict(self), "decision": self.decision}


def voltage_response(voltage_V: np.ndarray, current_A: np.ndarray) -> SignEvidence:
    """Count how voltage and current move together (see :class:`SignEvidence`).

    Parameters
    ----------
    voltage_V, current_A
        Voltage and current per sample (any consistent units, any sign rule).
    """
    v = np.asarray(voltage_V, dtype="float64")
    i = np.asarray(current_A, dtype="float64")
    n = min(len(v), len(i))
    ev = SignEvidence()
    if n < 3:
        return ev
    v, i = v[:n], i[:n]
    ok = np.isfinite(v) & np.isfinite(i)
    if ok.sum() < 3:
        return ev
    if not ok.all():
        v, i = v[ok], i[ok]
        n = len(v)
    imax = float(np.max(np.abs(i)))
    if imax <= 0:
        return ev
    thr = 0.05 * imax
    di = np.diff(i)
    steady = np.abs(di) < thr
    # (temporaries made in place and released early: this runs beside the rest of the record's work)
    dv_all = np.diff(v)
    np.abs(dv_all, out=dv_all)
    noise = median(dv_all[steady], overwrite=True) if steady.any() else 0.0
    del dv_all, steady
    # 5x the typical sample-to-sample change of steady stretches: noise alone
    # crosses it on fewer than 1 in 1000 edges
    vthr = 5.0 * noise
    if 1e-4 * max(float(np.max(np.abs(v))), 1e-9) > vthr:  # else the median below cannot win (it is <= the max)
        vthr = max(vthr, 1e-4 * max(median(np.abs(v), overwrite=True), 1e-9))
    k = np.flatnonzero(np.abs(di) > thr) + 1  # the current changed between k-1 and k
    if k.size:
        nxt = np.minimum(k + 1, n - 1)
        after = np.where((k + 1 < n) & (np.abs(i[nxt] - i[k]) < thr), v[nxt], v[k])
        prv = np.maximum(k - 2, 0)
        # current and voltage are not always logged in step: take the voltage
        # one sample earlier where the current had not moved yet either
        before = np.where((k >= 2) & (np.abs(i[prv] - i[k - 1]) < thr), v[prv], v[k - 1])
        dv = after - before
        decisive = np.abs(dv) > vthr
        s = np.sign(dv[decisive]) * np.sign(di[k[decisive] - 1])
        ev.edges_agree, ev.edges_against = int((s > 0).sum()), int((s < 0).sum())
    del di
    # the sign of each loaded sample (-1, 0, 1: one byte a sample)
    loaded = np.zeros(n, dtype=np.int8)
    cut = 0.2 * imax
    loaded[i > cut] = 1
    loaded[i < -cut] = -1
    change = np.flatnonzero(np.diff(loaded) != 0) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, n] - 1
    long = (ends - starts >= 10) & (loaded[starts] != 0)
    if long.any():
        s0, s1 = starts[long] + 1, ends[long]
        dv = v[s1] - v[s0]
        decisive = np.abs(dv) > 3 * vthr
        s = np.sign(dv[decisive]) * loaded[s0[decisive]]
        ev.drift_agree, ev.drift_against = int((s > 0).sum()), int((s < 0).sum())
    return ev


def _record(meta: RecordMetadata, rule: str, evidence, **more) -> None:
    entry = {"rule": rule, **more}
    if isinstance(evidence, _Pending):
        evidence.entry = entry  # filled in when the worker's evidence is asked for
    elif evidence is not None:
        entry["voltage_response"] = evidence.to_dict()
    meta.extra["current_sign"] = entry


class Response:
    """:func:`voltage_response` of the source current, counted in a worker
    thread while the rest of the record is built (numpy releases the GIL on
    large arrays: the second core does it).  The evidence for the current as
    finally signed is the same count, with the roles swapped where the
    current was negated (every threshold of the count depends on ``|I|``
    only).  Small records are counted in the calling thread."""

    def __init__(self, voltage_V: np.ndarray, current_A: np.ndarray, *, start: bool = True):
        self._voltage, self._current = voltage_V, current_A
        self._result: SignEvidence | None = None
        self._error: BaseException | None = None
        self._pending: list[_Pending] = []
        self._children: list[Response] = []
        self._thread = None
        if start:
            self._start()

    @classmethod
    def early(cls, voltage_V: np.ndarray, current_A: np.ndarray, states, layout: Layout,
              override: str | None) -> "Response":
        """The count started on the source current, unless a state column
        will sign an unsigned current by its states (magnitude + state: the
        count then waits for that current, :meth:`for_current`)."""
        by_magnitude = (override is None and layout.sign is not None and states is not None
                        and not (current_A < 0).any())
        return cls(voltage_V, current_A, start=not by_magnitude)

    def _start(self) -> None:
        if min(len(self._voltage), len(self._current)) >= _threads.THREAD_MIN_ROWS:
            self._thread = threading.Thread(target=self._run, name="cyclerkit-sign", daemon=True)
            self._thread.start()

    def for_current(self, out: np.ndarray) -> "Response":
        """The count for another current *out* (one signed by the states): this
        one, if its count has not started yet, else a new count (completed by
        this one's :meth:`finish`)."""
        if self._thread is None and self._result is None and self._error is None and not self._pending:
            self._current = out
            self._start()
            return self
        child = Response(self._voltage, out)
        self._children.append(child)
        return child

    def _run(self) -> None:
        try:
            self._result = voltage_response(self._voltage, self._current)
        except BaseException as exc:  # noqa: BLE001 - raised again in the caller's thread by result()
            self._error = exc

    def matches(self, voltage: np.ndarray | None, out: np.ndarray) -> int:
        """+1 when *out* is the counted current, -1 when it is its negation, 0 otherwise."""
        if voltage is not self._voltage:
            return 0
        if out is self._current:
            return 1
        return -1 if getattr(self, "_negated", None) is out else 0

    def negated(self) -> np.ndarray:
        """``-current``, remembered so that the evidence for it is the swapped count."""
        out = -self._current
        self._negated = out
        return out

    def result(self, sign: int = 1) -> SignEvidence:
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        elif self._result is None and self._error is None:
            self._run()
        if self._error is not None:
            raise self._error
        return self._result if sign > 0 else self._result.flipped()

    def defer(self, meta: RecordMetadata, sign: int, what: str) -> "_Pending":
        pending = _Pending(meta, sign, what, len(meta.warnings))
        self._pending.append(pending)
        return pending

    def finish(self) -> None:
        """Complete the deferred checks: their evidence in ``meta.extra`` and
        their warning at the place it would have had without the thread."""
        for child in self._children:
            child.finish()
        self._children.clear()
        for pending in self._pending:
            ev = self.result(pending.sign)
            msg = _contradiction(ev, pending.what)
            if msg is not None and msg not in pending.meta.warnings:
                pending.meta.warnings.insert(pending.at, msg)
            if pending.entry is not None:
                pending.entry["voltage_response"] = ev.to_dict()
        self._pending.clear()


@dataclass
class _Pending:
    meta: RecordMetadata
    sign: int
    what: str
    at: int
    entry: dict | None = None


def _contradiction(ev: SignEvidence, what: str) -> str | None:
    n = ev.agree + ev.against
    if n >= MIN_OBSERVATIONS and ev.against >= 0.9 * n:
        return (f"the current sign from {what} contradicts the voltage response ({ev.text()}): check the sign "
                "(override with --sign charge-positive|discharge-positive)")
    return None


def _check(meta: RecordMetadata, out: np.ndarray, voltage: np.ndarray | None, what: str,
           response: Response | None = None):
    """Voltage-response check of a current already signed by a rule; a strong
    contradiction is a warning (the rule is kept).  With a *response*
    counting this current (or its negation) in a worker thread, the check is
    completed by :meth:`Response.finish`."""
    if voltage is None:
        return None
    sign = response.matches(voltage, out) if response is not None else 0
    if sign:
        return response.defer(meta, sign, what)
    ev = voltage_response(voltage, out)
    msg = _contradiction(ev, what)
    if msg is not None:
        meta.warn(msg)
    return ev


def apply_sign(current: np.ndarray, states, layout: Layout, meta: RecordMetadata, header: str,
               state_header: str | None, *, voltage: np.ndarray | None = None,
               override: str | None = None, response: Response | None = None) -> np.ndarray:
    """Return the current with + = charge (see the module docstring).

    Parameters
    ----------
    current
        Source current (canonical unit, source sign).
    states
        The vendor state column, or None.
    voltage
        Voltage per row, for the voltage-response evidence.
    override
        ``"charge-positive"`` or ``"discharge-positive"``: the user says how
        the source is signed.
    response
        The voltage response of (*voltage*, *current*) being counted in a
        worker thread; the checks it serves are completed by
        :meth:`Response.finish` (call it before using *meta*).
    """
    if response is not None and response.matches(voltage, current) != 1:
        response = None
    neg = response.negated if response is not None else (lambda: -current)
    if override is not None:
        out = current if override == "charge-positive" else neg()
        meta.source_current_sign = f"set by the user: source is {override.replace('-', ' ')} ('{header}')"
        if override == "discharge-positive":
            meta.conversions.append("current negated (--sign discharge-positive)")
        ev = _check(meta, out, voltage, f"--sign {override}", response)
        _record(meta, f"--sign {override}", ev)
        return out
    if layout.sign is not None and states is not None:
        out = _by_states(current, states, layout, meta, state_header, voltage, response, neg)
        if out is not None:
            return out
    if layout.current_positive == "infer":
        return _inferred(current, voltage, meta, header, response)
    if layout.current_positive == "discharge":
        meta.source_current_sign = f"signed, positive = discharge ('{header}')"
        meta.conversions.append("current negated (source is positive on discharge)")
        out = neg()
    else:
        meta.source_current_sign = f"signed, positive = charge ('{header}')"
        out = current
    ev = _check(meta, out, voltage, f"the {layout.vendor} convention", response)
    _record(meta, f"{layout.vendor} convention: positive = {layout.current_positive}", ev)
    return out


def _inferred(current: np.ndarray, voltage: np.ndarray | None, meta: RecordMetadata, header: str,
              response: Response | None = None) -> np.ndarray:
    if voltage is None:
        ev = SignEvidence()
    else:
        ev = response.result() if response is not None else voltage_response(voltage, current)
    decision = ev.decision
    if decision == "charge":
        meta.source_current_sign = f"inferred from the voltage response: positive = charge ('{header}')"
        meta.warn(f"current sign inferred from the voltage response: '{header}' is positive on charge, kept "
                  f"({ev.text()}); override with --sign")
        out = current
    elif decision == "discharge":
        meta.source_current_sign = f"inferred from the voltage response: positive = discharge ('{header}'), negated"
        meta.warn(f"current sign inferred from the voltage response: '{header}' is positive on discharge, negated "
                  f"({ev.text()}); override with --sign")
        meta.conversions.append("current negated (voltage response: the source is positive on discharge)")
        out = -current
    else:
        out = current
        meta.source_current_sign = f"unknown: kept as exported, positive = charge assumed ('{header}')"
        meta.warn(f"current sign could not be inferred ({ev.text()}): kept as exported, positive = charge "
                  "ASSUMED (uncertain); state it with --sign charge-positive|discharge-positive")
    # the evidence is kept as it reads on the canonical current (+ = charge)
    _record(meta, "inferred from the voltage response", ev.flipped() if decision == "discharge" else ev,
            uncertain=decision is None)
    return out


def _by_states(current, states, layout: Layout, meta: RecordMetadata, state_header, voltage, response=None,
               neg=None) -> np.ndarray | None:
    code, mapping = state_codes(states, layout.sign)
    meta.extra["_state_code"] = code
    loaded = np.abs(current) > 0
    chg = loaded & (code == 1.0)
    dch = loaded & (code == -1.0)
    n_c, n_d = int(chg.sum()), int(dch.sum())
    agree = int((current[chg] > 0).sum() + (current[dch] < 0).sum())
    inverted = int((current[chg] < 0).sum() + (current[dch] > 0).sum())
    has_negative = bool((current < 0).any())
    meta.extra["state_mapping"] = mapping
    evidence = {"state_column": state_header, "loaded_rows_in_charge_or_discharge_states": n_c + n_d,
                "rows_signed_like_their_state": agree}
    if not (n_c + n_d) and has_negative:
        # every loaded row is in a state that names no direction (a Digatron TABLE profile) and the
        # current has both signs: the state column says nothing, the export's own sign rule applies
        return None
    if (n_c + n_d) and has_negative and agree >= 0.99 * (n_c + n_d):
        meta.source_current_sign = (f"signed, positive = charge, consistent with state column "
                                    f"'{state_header}' ({agree}/{n_c + n_d} loaded rows)")
        _record(meta, f"state column '{state_header}'", _check(meta, current, voltage, f"'{state_header}'",
                                                               response), **evidence)
        return current
    if (n_c + n_d) and has_negative and inverted >= 0.99 * (n_c + n_d):
        meta.source_current_sign = f"signed, positive = discharge (state column '{state_header}' decides)"
        meta.conversions.append(f"current negated: '{state_header}' shows the source is positive on discharge")
        out = neg() if neg is not None else -current
        _record(meta, f"state column '{state_header}'", _check(meta, out, voltage, f"'{state_header}'", response),
                **evidence)
        return out
    sign = np.where(np.isnan(code), np.sign(current), code)
    out = np.abs(current) * np.where(sign == 0, 1.0, sign)
    # rest rows keep their measured (near-zero) value with its own sign
    rest = code == 0.0
    out[rest] = current[rest]
    other = np.isnan(code) & loaded
    if other.any():
        labels = sorted({k for k, v in mapping.items() if v == "other" and k})
        meta.warn(f"{int(other.sum())} rows with current in state(s) {labels} that are neither charge "
                  f"nor discharge: their sign was kept as exported")
    if has_negative:
        meta.warn(f"current sign disagreed with state column '{state_header}' on "
                  f"{(n_c + n_d) - agree} loaded rows; the state column decided")
    meta.source_current_sign = f"magnitude + state column '{state_header}' (state decides the sign)"
    meta.conversions.append(f"current sign taken from state column '{state_header}'")
    response = response.for_current(out) if response is not None else None
    _record(meta, f"state column '{state_header}' (magnitude + state)", _check(meta, out, voltage,
                                                                              f"'{state_header}'", response),
            **evidence)
    return out


__all__ = ["apply_sign", "voltage_response", "Response", "SignEvidence", "state_codes", "encode_text",
           "step_type_from_states", "SIGN_CHOICES"]
