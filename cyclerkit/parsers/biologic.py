"""BioLogic EC-Lab / BT-Lab ASCII exports (``.mpt``, ``.txt``).

One layout, ``biologic_mpt``, covers what the field produces:

* the full export: magic line ``EC-Lab ASCII FILE`` or ``BT-Lab ASCII
  FILE``, ``Nb header lines : N`` (the column header is line N), a preamble
  with ``Acquisition started on : MM/DD/YYYY HH:MM:SS.fff``, the device, the
  software version, ``Run on channel``, ``Battery capacity``; tab-separated;
* the same data exported without the preamble (no magic line), tab- or
  ``;``-separated (EC-Lab's auto-export ``.csv``): found by header score
  alone;
* German-locale exports with decimal commas everywhere (``3,4228721E+000``),
  latin-1 ``°C`` / ``µF`` or U+FFFD where the file passed through an editor;
* ``Ewe/V`` (EC-Lab) or ``Ecell/V`` (BT-Lab / BCS), ``I/mA`` or ``<I>/mA``;
* ``time/s`` holding seconds, or absolute timestamps
  (``11/20/2024 11:38:41.707``, month first) in some BT-Lab exports;
* EIS rows interleaved with cycling rows (``freq/Hz``, ``Re(Z)/Ohm``,
  ``-Im(Z)/Ohm``).

Sign.  BioLogic current is signed, positive = oxidation of the working
electrode, which charges a full cell wired with its positive electrode as
WE; that is BDF's convention, so the current is kept as exported.  The
``ox/red`` flag is *not* used as a :class:`~._layout.StateSign`: it is
derived by the instrument from the current's own sign and lags it at step
edges and in rests with noise (``mb.old.mpt``: 99.5 % agreement on loaded
rows), so letting it decide would flip those rows and would add nothing
where it agrees.  It is used as a check instead: a file where it disagrees
with the current sign on more than 5 % of clearly loaded rows gets a warning.

Capacities.  ``(Q-Qo)/mA.h`` is BDF's ``net_capacity_ah``.  ``Q charge`` /
``Q discharge`` and ``Energy charge`` / ``Energy discharge`` reset every half
cycle; they are accumulated over the test (sum of positive increments,
resets detected) into the never-resetting ``charging_capacity_ah``,
``discharging_capacity_ah``, ``charging_energy_wh``, ``discharging_energy_wh``.

Step type from ``mode`` (1 galvanostatic, 2 potentiostatic, 3 rest) and the
current sign: ``CC_CHG``/``CC_DCH``, ``CV_CHG``/``CV_DCH``, ``REST``, and
``EIS`` on rows with an impedance frequency.

References
----------
EC-Lab Software User's Manual (BioLogic), chapter "Data file formats";
galvani ``BioLogic.MPTfile``; cycler_formats.md §8 "BioLogic".
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import re

import numpy as np

from ..schema import RecordMetadata
from ._layout import Column, Layout
from ._record import SourceColumn

#: Format of the one-value wall-clock column built from a preamble start time
#: (see :func:`start_time_origin`); layouts using it list it in their formats.
ISO_FORMAT = "%Y-%m-%dT%H:%M:%S.%f"

DATETIME_FORMATS = ("%m/%d/%Y %H:%M:%S.%f", "%m/%d/%Y %H:%M:%S", ISO_FORMAT)

_META = {
    "start_time": (r"^Acquisition started on\s*:[ \t]*(?P<v>\d[^\n]*?)\s*$",),
    # the same text again, kept raw: German exports write '14:36:53,355' (see _tidy_meta)
    "start_time_raw": (r"^Acquisition started on\s*:[ \t]*(?P<v>\d[^\n]*?)\s*$",),
    "software_version": (r"^(?P<v>(?:EC|BT)-Lab for windows v[\d.]+)",
                         r"^(?P<v>(?:EC|BT)-Lab[^\n]*?v[\d.]+)[^\n]*\(software\)"),
    "channel": (r"^Run on channel\s*:[ \t]*(?P<v>\S+)",),
    "cell_id": (r"^Electrode material\s*:[ \t]*(?P<v>\S[^\n]*?)[ \t]*$",),
    "device": (r"^Device\s*:[ \t]*(?P<v>\S[^\n]*?)[ \t]*$",),
    "technique": (r"\A(?:EC|BT)-Lab ASCII FILE\s*\nNb header lines[^\n]*\n\s*\n(?P<v>[^\n]+?)[ \t]*$",),
    "capacity_Ah": (r"^Battery capacity\s*:[ \t]*(?P<v>[\d.,]+[ \t]*m?A\.h)",),
    "nb_header_lines": (r"^Nb header lines\s*:[ \t]*(?P<v>\d+)",),
}

_Q = r"(?P<unit>[mµu]?A\.h)"
_E = r"(?P<unit>[mk]?W\.h)"




BIOLOGIC_MPT = Layout(
    name="biologic_mpt", vendor="BioLogic EC-Lab / BT-Lab",
    description="BioLogic EC-Lab / BT-Lab ASCII export (.mpt/.txt with the 'EC-Lab/BT-Lab ASCII FILE' preamble)",
    columns=(
        # read as text: some BT-Lab exports write absolute timestamps here (see _fixup)
        Column("test_time_second", (r"time/(?P<unit>s)",), "time", kind="str", required=True),
        # the cell voltage first: 3-electrode files carry Ewe (WE vs reference) next to it
        # EC-Lab >= 11.50 writes '<Ewe/V>' (brackets around name and unit) for averaged values
        Column("voltage_volt", (r"<?Ecell>?/(?P<unit>m?V)", r"<Ecell/(?P<unit>m?V)>", r"<?Ewe-Ece>?/(?P<unit>m?V)",
                                r"<Ewe-Ece/(?P<unit>m?V)>"), "voltage", required=True),
        Column("voltage_volt", (r"<?Ewe>?/(?P<unit>m?V)", r"<Ewe/(?P<unit>m?V)>"), "voltage", required=True),
        Column("_ece", (r"<?Ece>?/(?P<unit>m?V)", r"<Ece/(?P<unit>m?V)>"), "voltage"),
        Column("current_ampere", (r"<?I>?/(?P<unit>[mµu]?A)", r"<I/(?P<unit>[mµu]?A)>"), "current", required=True),
        Column("step_id", (r"Ns",), kind="int"),
        Column("cycle_count", (r"cycle number",), kind="int"),
        Column("step_time_second", (r"step time/(?P<unit>s)",), "time"),
        Column("net_capacity_ah", (rf"\(Q-Qo\)/{_Q}",), "capacity"),
        Column("_q_charge", (rf"Q charge/{_Q}",), "capacity"),
        Column("_q_discharge", (rf"Q discharge/{_Q}",), "capacity"),
        Column("_e_charge", (rf"Energy charge/{_E}",), "energy"),
        Column("_e_discharge", (rf"Energy discharge/{_E}",), "energy"),
        Column("power_watt", (r"P/(?P<unit>m?W)",), "power"),
        Column("internal_resistance_ohm", (r"R/(?P<unit>m?Ohm)",), "resistance"),
        Column("temperature_t1_celsius", (r"Temperature/(?P<unit>.{0,3}C)",), "temperature"),
        Column("frequency_hertz", (r"freq/Hz",)),
        Column("real_impedance_ohm", (r"Re\(Z\)/(?P<unit>m?Ohm)",), "resistance"),
        Column("_minus_im_z", (r"-Im\(Z\)/(?P<unit>m?Ohm)",), "resistance"),
        Column("_mode", (r"mode",), kind="int"),
        Column("_oxred", (r"ox/red",), kind="int"),
    ),
    magic=(r"\A\s*(?:EC|BT)-Lab ASCII FILE",),
    delimiters=("\t", ";"), datetime_formats=DATETIME_FORMATS, meta=_META, min_score=0.15, priority=2,
    legacy_encoding="cp1252",
    fixup=lambda cols, meta: _fixup(cols, meta),
)

#: The same export saved without its preamble (no magic line): found by its
#: header alone, so it is scored against every file and ranks below layouts
#: that a magic token selected.
BIOLOGIC_MPT_NOHEADER = dataclasses.replace(
    BIOLOGIC_MPT, name="biologic_mpt_noheader", magic=(), priority=1,
    description="BioLogic EC-Lab / BT-Lab ASCII export saved without its preamble (header line first)")

LAYOUTS = (BIOLOGIC_MPT, BIOLOGIC_MPT_NOHEADER)


def accumulate_resetting(q: np.ndarray) -> np.ndarray:
    """Never-resetting running total of a counter that resets to ~0.

    A drop to less than half of the previous value is a reset: the new value
    is the increment since it; any other change (including float noise
    below zero) is added as it is.  NaN counts as no change.

    Parameters
    ----------
    q
        Counter values (e.g. BioLogic ``Q charge/mA.h``, any unit).

    Returns
    -------
    numpy.ndarray
        Running total in the unit of *q*, starting at ``q[0]``.
    """
    q = np.nan_to_num(np.asarray(q, dtype="float64"), nan=0.0)
    if q.size == 0:
        return q
    prev = q[:-1]
    inc = np.diff(q)
    reset = (inc < 0) & (np.abs(q[1:]) < 0.5 * np.abs(prev))
    inc = np.where(reset, q[1:], inc)
    return np.concatenate(([q[0]], q[0] + np.cumsum(inc)))


def _spec(target: str, base: Column, **changes) -> Column:
    return dataclasses.replace(base, target=target, patterns=(), required=False, **changes)


def _as_float(values: np.ndarray) -> np.ndarray:
    try:  # fast path: plain numbers with a decimal point
        return np.asarray(values).astype("float64")
    except (TypeError, ValueError):
        pass
    import pandas as pd
    s = pd.Series(values, dtype="string").str.strip()
    head = s.dropna().head(20)
    if head.str.contains(",", regex=False).any() and not head.str.contains(".", regex=False).any():
        s = s.str.replace(",", ".", regex=False)
    return pd.to_numeric(s, errors="coerce").to_numpy("float64", na_value=np.nan)


def _fixup(cols: dict[str, SourceColumn], meta: RecordMetadata) -> None:
    """BioLogic quirks the declarative layout cannot say (see module docstring)."""
    _time_column(cols, meta)
    _tidy_meta(meta)
    start_time_origin(cols, meta, "Acquisition started on")
    # test-scoped accumulators from the half-cycle counters
    for src, dst in (("_q_charge", "charging_capacity_ah"), ("_q_discharge", "discharging_capacity_ah"),
                     ("_e_charge", "charging_energy_wh"), ("_e_discharge", "discharging_energy_wh")):
        sc = cols.pop(src, None)
        if sc is not None:
            cols[dst] = SourceColumn(accumulate_resetting(sc.values), sc.header, sc.unit,
                                     _spec(dst, sc.spec))
            meta.conversions.append(f"'{sc.header}' (resets every half cycle) accumulated over the test "
                                    f"-> {dst}")
    eis = None
    if "frequency_hertz" in cols:
        f = np.asarray(cols["frequency_hertz"].values, dtype="float64")
        eis = np.isfinite(f) & (f > 0)
        for t in ("frequency_hertz", "real_impedance_ohm", "_minus_im_z"):
            if t in cols:
                v = np.asarray(cols[t].values, dtype="float64").copy()
                v[~eis] = np.nan  # 0 Hz / 0 ohm on cycling rows means "not measured"
                cols[t] = dataclasses.replace(cols[t], values=v)
        meta.units["frequency_hertz"] = "Hz"
    mz = cols.pop("_minus_im_z", None)
    if mz is not None:
        cols["imaginary_impedance_ohm"] = SourceColumn(-np.asarray(mz.values, dtype="float64"), mz.header,
                                                       mz.unit, _spec("imaginary_impedance_ohm", mz.spec))
        meta.conversions.append(f"'{mz.header}' negated -> imaginary_impedance_ohm = Im(Z)")
    ece = cols.pop("_ece", None)
    if ece is not None and re.match(r"<?Ewe>?/|<Ewe/", cols["voltage_volt"].header):
        _cell_voltage(cols, ece, meta)
    current = np.asarray(cols["current_ampere"].values, dtype="float64")
    oxred = cols.pop("_oxred", None)
    if oxred is not None:
        _check_oxred(current, np.asarray(oxred.values, dtype="float64"), oxred.header, meta, eis)
    mode = cols.pop("_mode", None)
    if mode is not None:
        cols["step_type"] = SourceColumn(_step_types(np.asarray(mode.values, dtype="float64"), current, eis),
                                         mode.header, None, Column("step_type", (), kind="str"))


def _cell_voltage(cols: dict[str, SourceColumn], ece: SourceColumn, meta: RecordMetadata) -> None:
    """Cell voltage Ewe - Ece of a 3-electrode record without an Ecell column."""
    from . import _units
    we = cols["voltage_volt"]
    f_we = _units.factor("voltage", we.unit or "V") or 1.0
    f_ce = _units.factor("voltage", ece.unit or "V") or 1.0
    v = (np.asarray(we.values, dtype="float64") * f_we - np.asarray(ece.values, dtype="float64") * f_ce) / f_we
    cols["voltage_volt"] = dataclasses.replace(we, values=v, header=f"{we.header} - {ece.header}")
    meta.conversions.append(f"voltage_volt = '{we.header}' - '{ece.header}' (cell voltage of a 3-electrode record)")


def _time_column(cols: dict[str, SourceColumn], meta: RecordMetadata) -> None:
    import pandas as pd
    sc = cols["test_time_second"]
    num = _as_float(sc.values)
    given = pd.Series(sc.values, dtype="string").str.strip().fillna("") != ""
    if np.isfinite(num).sum() >= 0.5 * max(int(given.sum()), 1):
        cols["test_time_second"] = dataclasses.replace(sc, values=num, spec=dataclasses.replace(sc.spec, kind="float"))
        return
    # absolute wall-clock timestamps in the 'time/s' column
    del cols["test_time_second"]
    # German exports write the milliseconds with a decimal comma: '11:38:41,707'
    stamps = pd.Series(sc.values, dtype="string").str.replace(r"(:\d\d),(\d)", r"\1.\2", regex=True)
    cols["_datetime"] = SourceColumn(stamps.to_numpy(dtype=object, na_value=None), sc.header, None,
                                     Column("_datetime", (), kind="datetime"))
    meta.conversions.append(f"'{sc.header}' holds wall-clock timestamps, not seconds: test time derived from them")


def _tidy_meta(meta: RecordMetadata) -> None:
    raw = meta.extra.pop("start_time_raw", None)
    if raw and "start_time_local" not in meta.extra:
        for fmt in DATETIME_FORMATS:
            try:
                start = _dt.datetime.strptime(raw.replace(",", "."), fmt)
            except ValueError:
                continue
            meta.extra["start_time_local"] = start.isoformat()
            break
        else:
            meta.warn(f"'Acquisition started on : {raw}' is not a date the reader knows: no Unix time")
    if meta.software_version:
        meta.software_version = re.sub(r"\s+for windows\s+", " ", meta.software_version)
    cap = meta.extra.get("capacity_Ah")
    if isinstance(cap, str):
        m = re.match(r"([\d.,]+)\s*(m?)A\.h", cap)
        if m:
            meta.extra["capacity_Ah"] = float(m.group(1).replace(",", ".")) * (1e-3 if m.group(2) else 1.0)
    nb = meta.extra.pop("nb_header_lines", None)
    if nb is not None and int(nb) != int(meta.extra.get("header_line", nb)):
        meta.warn(f"preamble says 'Nb header lines : {nb}' but the column header is on line "
                  f"{meta.extra.get('header_line')}; the header found by its columns was used")


def start_time_origin(cols: dict[str, SourceColumn], meta: RecordMetadata,
                      label: str = "preamble start time") -> None:
    """Make the preamble start time the origin of ``unix_time_second``.

    The engine takes Unix time from a wall-clock column only; a preamble
    start (``Acquisition started on``, ``~Start of Test``) is handed to it as
    a one-value wall-clock column at the first row (start + first test time,
    in :data:`ISO_FORMAT`, which the layout must list), so the user's time
    zone applies as for any timestamp.  Nothing is done where the file has a
    timestamp column or the preamble no start time.  *label* names the
    preamble field in the metadata.
    """
    local = meta.extra.get("start_time_local")
    if local is None or "_datetime" in cols or "test_time_second" not in cols:
        return
    t = np.asarray(cols["test_time_second"].values, dtype="float64")
    if t.size == 0 or not np.isfinite(t[0]):
        return
    if cols["test_time_second"].spec.kind != "float" or cols["test_time_second"].spec.quantity != "time":
        return
    from . import _units
    unit = cols["test_time_second"].unit or cols["test_time_second"].spec.unit or "s"
    scale = _units.factor("time", unit) or 1.0
    first = _dt.datetime.fromisoformat(local) + _dt.timedelta(seconds=float(t[0]) * scale)
    values = np.full(t.size, None, dtype=object)
    values[0] = first.strftime(ISO_FORMAT)
    cols["_datetime"] = SourceColumn(values, label, None, Column("_datetime", (), kind="datetime"))


def _check_oxred(current: np.ndarray, oxred: np.ndarray, header: str, meta: RecordMetadata,
                 eis: np.ndarray | None) -> None:
    mag = np.abs(current)
    if not np.isfinite(mag).any():
        return
    loaded = mag > 0.01 * np.nanmax(mag)
    if eis is not None:
        loaded &= ~eis
    n = int(loaded.sum())
    if n == 0:
        return
    agree = int(((current[loaded] > 0) == (oxred[loaded] == 1)).sum())
    meta.extra["oxred_agreement"] = round(agree / n, 4)
    if agree < 0.95 * n:
        meta.warn(f"'{header}' disagrees with the sign of the current on {n - agree} of {n} loaded rows; "
                  "the current's own sign was kept (positive = oxidation = charge)")


_STEP_LABELS = np.array(["OTHER", "CC_CHG", "CC_DCH", "CV_CHG", "CV_DCH", "REST", "EIS"], dtype=object)


def _step_types(mode: np.ndarray, current: np.ndarray, eis: np.ndarray | None) -> np.ndarray:
    dch = (current <= 0).astype(np.int8)
    code = np.zeros(mode.size, dtype=np.int8)
    code = np.where(mode == 1, 1 + dch, code)
    code = np.where(mode == 2, 3 + dch, code)
    code = np.where(mode == 3, 5, code)
    if eis is not None:
        code = np.where(eis, 6, code)
    return _STEP_LABELS[code]


def read_biologic_mpt(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a BioLogic EC-Lab / BT-Lab ASCII export (``.mpt`` / ``.txt``).

    Parameters
    ----------
    path
        File to read.
    tz
        IANA zone of the naive ``Acquisition started on`` / timestamp values.

    Returns
    -------
    (pandas.DataFrame, RecordMetadata)
    """
    from ._detect import read_layouts
    return read_layouts(path, (BIOLOGIC_MPT,), tz=tz, sign=sign)
