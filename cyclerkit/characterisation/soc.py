"""Capacity, coulombic efficiency and state of charge by coulomb counting.

SOC by coulomb counting (METHOD.md section 2, paper eq. 7, written here with
cyclerkit's sign, current > 0 = charge)::

    SOC(t) = SOC(t_a) + (1 / C_N) * integral_{t_a}^{t} eta(I) * I dt,
    eta(I) = eta for I > 0 (charge), 1 for I <= 0

with C_N in Ah and t_a the *anchor*.  Anchoring rule (``anchor="auto"``):

1. the end of the first CV-terminated charge (a ``cv_charge`` step; SOC = 1
   there), else
2. the end of the first CC/CV discharge step that ends at the record's lower
   cut-off (its lowest voltage, within 20 mV; SOC = 0 there), else
3. the start of the record if it begins at rest at (within 20 mV of) the
   highest voltage of the record (SOC = 1), else
4. :class:`~cyclerkit.errors.DataError`: the caller must give ``anchor`` as a
   number (the SOC of the first row).

Time gaps in the record (data not logged, e.g. the SOC-decrement discharges
of the Panasonic 18650PF HPPC files) are bridged with the capacity counter of
the record (see :func:`cyclerkit.characterisation.segment.interval_charge_Ah`); eta is applied
to the counted charge of a gap too when it is positive.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import DataError
from .segment import gap_mask, interval_charge_Ah, segment_steps

#: Voltage window (V) for "at the cut-off" / "at the top of charge".
LIMIT_TOL_V = 0.02


@dataclass
class CapacityEstimate:
    """Capacity of the cell and how it was obtained.

    Attributes
    ----------
    capacity_Ah : float
        Discharge capacity between the voltage limits (Ah).
    method : str
        ``"user"``, ``"full_discharge"`` (fully charged state to the lower
        cut-off), ``"charge_span"`` (span of the counted charge over the
        record: a lower bound when the record does not start fully charged or
        end empty).
    coulombic_efficiency : float
        Charge out / charge in over full cycles (median), 1.0 where the
        record has none, and capped at 1.0 (a note keeps the measured value).
    notes : list of str
    full_discharges_Ah : list of float
        Every full discharge found (Ah).
    """

    capacity_Ah: float
    method: str
    coulombic_efficiency: float = 1.0
    notes: list[str] = field(default_factory=list)
    full_discharges_Ah: list[float] = field(default_factory=list)


def cumulative_charge_Ah(df: pd.DataFrame, *, coulombic_efficiency: float = 1.0,
                         steps: pd.DataFrame | None = None) -> np.ndarray:
    """Counted charge from the first row (Ah, + = charge), one value per row,
    with eta applied to charging intervals and gaps bridged by the capacity
    counter; with the step table *steps*, the interval into each step carries
    that step's current (:func:`cyclerkit.characterisation.segment.interval_charge_Ah`)."""
    starts = steps["start_row"].to_numpy(int) if steps is not None else None
    dq, _gaps, _src = interval_charge_Ah(df, step_starts=starts)
    if coulombic_efficiency != 1.0:
        dq = np.where(dq > 0, coulombic_efficiency * dq, dq)
    return np.concatenate(([0.0], np.cumsum(dq)))


def _full_charge_rows(steps: pd.DataFrame, v_max: float) -> np.ndarray:
    """Last row of each CV-terminated charge step ending within 20 mV of the
    record's highest voltage (a CC charge to the cut-off is not "full": it
    stops short by the polarisation at that rate)."""
    kinds = steps["kind"].to_numpy().astype(str)
    full = (kinds == "cv_charge") & (steps["v_end_V"].to_numpy() >= v_max - LIMIT_TOL_V)
    return steps["stop_row"].to_numpy()[full] - 1


def _empty_rows(steps: pd.DataFrame, v_min: float, df: pd.DataFrame | None = None) -> np.ndarray:
    """Last row of each CC/CV discharge step that ends at the lower cut-off
    (a short pulse reaching the lowest voltage is not "empty").

    With the record *df*, a CC step must also end on the knee of the
    discharge curve: a record that simply stops (or was cut) in the middle of
    a discharge also ends at its lowest voltage, but on a flat slope, and
    calling that 0 % SOC would shift every SOC silently."""
    kinds = steps["kind"].to_numpy().astype(str)
    # a short discharge into the cut-off counts when a long rest follows it (the record's
    # first discharge to empty); an HPPC pulse that hits the limit is followed by a short rest
    nxt_long = np.append((kinds[1:] == "rest") & (steps["duration_s"].to_numpy(float)[1:] >= 600.0), False)
    dis = (np.isin(kinds, ["cc_discharge", "cv_discharge"]) | ((kinds == "pulse_discharge") & nxt_long)) & \
        (steps["v_end_V"].to_numpy() <= v_min + LIMIT_TOL_V)
    rows = steps["stop_row"].to_numpy()[dis] - 1
    if df is None or not len(rows):
        return rows
    t = df["test_time_second"].to_numpy(dtype=float)
    v = df["voltage_volt"].to_numpy(dtype=float)
    starts = steps["start_row"].to_numpy()[dis]
    # typical voltage slope of the record's CC discharges (V/s), for steps
    # that lie wholly on the steep end of the curve
    cc = kinds == "cc_discharge"
    dur = steps["duration_s"].to_numpy(dtype=float)[cc]
    dv = np.abs(steps["v_end_V"].to_numpy(dtype=float) - steps["v_start_V"].to_numpy(dtype=float))[cc]
    ok = dur > 0
    typical = float(np.median(dv[ok] / dur[ok])) if ok.any() else np.nan
    keep = [k for k, (a, b) in enumerate(zip(starts, rows)) if kinds[dis][k] == "cv_discharge"
            or _ends_on_knee(t[a:b + 1], v[a:b + 1], typical)]
    return rows[keep]


def _ends_on_knee(t: np.ndarray, v: np.ndarray, typical_slope: float = np.nan, ratio: float = 3.0) -> bool:
    """The voltage falls at least *ratio* times faster over the last 5 % of
    the step than over its middle half, or than the record's typical CC
    discharge slope *typical_slope* (V/s): the cut-off knee."""
    if t.size < 8 or not np.isfinite(t).all() or t[-1] <= t[0]:
        return True  # too few samples to judge: keep the old rule
    span = t[-1] - t[0]
    mid = (t >= t[0] + 0.25 * span) & (t <= t[0] + 0.75 * span)
    end = t >= t[-1] - 0.05 * span
    if mid.sum() < 2 or end.sum() < 2:
        return True
    slope_mid = abs(np.polyfit(t[mid], v[mid], 1)[0])
    slope_end = abs(np.polyfit(t[end], v[end], 1)[0])
    if slope_end >= ratio * max(slope_mid, 1e-9):
        return True
    return bool(np.isfinite(typical_slope) and slope_end >= ratio * max(typical_slope, 1e-9))


def estimate_capacity(df: pd.DataFrame, steps: pd.DataFrame | None = None, *,
                      capacity_Ah: float | None = None) -> CapacityEstimate:
    """Capacity (Ah) and coulombic efficiency of the cell in *df*.

    Parameters
    ----------
    df : DataFrame
        Canonical record.
    steps : DataFrame, optional
        :func:`cyclerkit.characterisation.segment.segment_steps` of *df* (computed if omitted).
    capacity_Ah : float, optional
        The user's value; used as is (``method="user"``) but the efficiency is
        still measured where possible.

    Notes
    -----
    A *full discharge* runs from a fully charged state (the end of a CV
    charge) to the end of a discharge step at the lower cut-off (the lowest
    voltage of the record, +-20 mV); its capacity is the net counted charge
    between them (charge pulses in between are subtracted, rests add nothing),
    i.e. the capacity at the rates of the test.  The coulombic efficiency is
    Q_out / Q_in of a full cycle: a full discharge followed by a charge back to
    a CV-terminated full state.
    """
    if steps is None:
        steps = segment_steps(df)
    v = df["voltage_volt"].to_numpy(dtype=float)
    v_min, v_max = float(np.nanmin(v)), float(np.nanmax(v))
    q = cumulative_charge_Ah(df, steps=steps)
    full = _full_charge_rows(steps, v_max)
    empty = _empty_rows(steps, v_min, df)
    notes: list[str] = []
    discharges: list[float] = []
    pairs: list[tuple[int, int]] = []
    for e in empty:
        prior = full[full < e]
        if len(prior):
            f = int(prior[-1])
            # one pair per full charge: keep the first cut-off reached after it
            if pairs and pairs[-1][0] == f:
                continue
            pairs.append((f, int(e)))
            discharges.append(float(q[f] - q[e]))
    eta = 1.0
    etas = []
    for f, e in pairs:
        nxt = full[full > e]
        if len(nxt):
            g = int(nxt[0])
            seg_dq = np.diff(q[e:g + 1])
            q_in = float(seg_dq[seg_dq > 0].sum())
            q_out = float(-seg_dq[seg_dq < 0].sum())
            if q_in > 0:
                etas.append((q[f] - q[e]) / (q_in - q_out) if q_in - q_out > 0 else np.nan)
    # the other order: a charge from the cut-off to full, then the full discharge back to it
    for f, e in pairs:
        before = empty[empty < f]
        if len(before) and not np.any((full > before[-1]) & (full < f)):
            e0 = int(before[-1])
            seg_dq = np.diff(q[e0:f + 1])
            q_in = float(seg_dq[seg_dq > 0].sum())
            q_out = float(-seg_dq[seg_dq < 0].sum())
            if q_in - q_out > 0:
                etas.append((q[f] - q[e]) / (q_in - q_out))
    etas = [x for x in etas if np.isfinite(x) and 0.8 < x <= 1.05]
    if etas:
        eta = float(np.median(etas))
        notes.append(f"coulombic efficiency {eta:.4f} from {len(etas)} full cycle(s) (discharge Ah / recharge Ah)")
        if eta > 1.0:
            # more charge out than in is counter drift or a temperature / rate change between the
            # cycles, not a property of the cell
            notes.append(f"measured efficiency {eta:.4f} > 1 (counter drift or cycles at different "
                         "conditions): 1.0 is used")
            eta = 1.0
    else:
        notes.append("no full discharge-recharge cycle in the record: coulombic efficiency taken as 1.0")
    if capacity_Ah is not None:
        if not np.isfinite(capacity_Ah) or capacity_Ah <= 0:
            raise DataError(f"capacity_Ah must be a positive number of Ah, got {capacity_Ah!r}")
        if discharges:
            notes.append(f"user capacity {capacity_Ah:.4g} Ah; the record's full discharge gives "
                         f"{np.median(discharges):.4g} Ah")
        return CapacityEstimate(float(capacity_Ah), "user", eta, notes, discharges)
    if discharges:
        cap = float(np.median(discharges))
        notes.insert(0, f"{len(discharges)} full discharge(s) from the end of a CV charge to the "
                        f"lower cut-off {v_min:.3f} V")
        return CapacityEstimate(cap, "full_discharge", eta, notes, discharges)
    # fallback: span of the counted charge over the record
    cap = float(np.ptp(q))
    if not np.isfinite(cap) or cap <= 0:
        raise DataError("no full discharge (fully charged state to the lower cut-off) and no charge moved in "
                        "the record: give the capacity (capacity_Ah / --capacity-Ah)")
    notes.insert(0, "no full discharge from a CV-terminated charge to the lower cut-off was found: capacity is "
                    f"the span of the counted charge over the record (voltage {v_min:.3f}-{v_max:.3f} V), "
                    "a lower bound unless the record starts full and ends empty; "
                    "give capacity_Ah to override")
    return CapacityEstimate(cap, "charge_span", eta, notes, discharges)


def soc_anchor(df: pd.DataFrame, steps: pd.DataFrame | None = None) -> tuple[int, float, str]:
    """Row and SOC value of the anchor (rule in the module docstring).

    Returns
    -------
    row : int
    soc : float
    reason : str
    """
    if steps is None:
        steps = segment_steps(df)
    v = df["voltage_volt"].to_numpy(dtype=float)
    v_min, v_max = float(np.nanmin(v)), float(np.nanmax(v))
    full = _full_charge_rows(steps, v_max)
    if len(full):
        return int(full[0]), 1.0, f"end of the first CV charge (row {int(full[0])}) = 100 % SOC"
    empty = _empty_rows(steps, v_min, df)
    if len(empty):
        return int(empty[0]), 0.0, f"end of the first discharge to the lower cut-off {v_min:.3f} V = 0 % SOC"
    kinds = steps["kind"].to_numpy().astype(str)
    if kinds[0] == "rest" and v[0] >= v_max - LIMIT_TOL_V:
        return 0, 1.0, f"record starts at rest at its highest voltage {v[0]:.3f} V = 100 % SOC"
    raise DataError("cannot anchor the SOC: the record has no CV-terminated charge, no discharge to a cut-off "
                    "and does not start at rest at its top voltage; give the SOC of the first row (--soc0 0.8 on the "
                    "command line, soc0=0.8 / anchor=0.8 in Python)")


def soc_trace(df: pd.DataFrame, capacity_Ah: float, *, coulombic_efficiency: float = 1.0,
              anchor: str | float = "auto", steps: pd.DataFrame | None = None) -> np.ndarray:
    """SOC (fraction, 1 = full) of every row by coulomb counting.

    Parameters
    ----------
    df : DataFrame
        Canonical record (current > 0 charges).
    capacity_Ah : float
        Capacity C_N (Ah).
    coulombic_efficiency : float
        eta, applied to charge (current > 0).
    anchor : {"auto", "full", "empty"} or float
        ``"auto"``: rule of the module docstring; ``"full"``: SOC = 1 at the end
        of the first CV charge; ``"empty"``: SOC = 0 at the first discharge to
        the lower cut-off; a number: the SOC of the first row.
    steps : DataFrame, optional
        Step table of *df* (computed if omitted).

    Returns
    -------
    ndarray of float
        SOC per row; not clipped (values slightly outside [0, 1] show
        counting drift or a capacity below the true one).
    """
    if not np.isfinite(capacity_Ah) or capacity_Ah <= 0:
        raise DataError(f"capacity_Ah must be a positive number of Ah, got {capacity_Ah!r}")
    if steps is None and not (isinstance(anchor, (int, float, np.floating)) and not isinstance(anchor, bool)):
        steps = segment_steps(df)
    q = cumulative_charge_Ah(df, coulombic_efficiency=coulombic_efficiency, steps=steps)
    if isinstance(anchor, (int, float, np.floating)) and not isinstance(anchor, bool):
        return float(anchor) + q / capacity_Ah
    v = df["voltage_volt"].to_numpy(dtype=float)
    if anchor == "full":
        rows = _full_charge_rows(steps, float(np.nanmax(v)))
        if not len(rows):
            raise DataError("anchor='full' but the record has no CV-terminated charge")
        row, val = int(rows[0]), 1.0
    elif anchor == "empty":
        rows = _empty_rows(steps, float(np.nanmin(v)), df)
        if not len(rows):
            raise DataError("anchor='empty' but no discharge step ends at the record's lowest voltage")
        row, val = int(rows[0]), 0.0
    elif anchor == "auto":
        row, val, _ = soc_anchor(df, steps)
    else:
        raise DataError(f"anchor must be 'auto', 'full', 'empty' or a number, got {anchor!r}")
    return val + (q - q[row]) / capacity_Ah


#: A rest voltage that moves by more than this (V) across an unlogged gap moved the SOC there.
UNLOGGED_MOVE_V = 0.010


def unlogged_soc_moves(df: pd.DataFrame, steps: pd.DataFrame, *, min_move_V: float = UNLOGGED_MOVE_V
                       ) -> list[tuple[int, float, float, float]]:
    """Time gaps that no counter bridges, across which the cell's rest voltage moved.

    A logging pause inside a rest leaves the rest voltage where it was; records joined
    from separate files (one pulse per SOC level, the discharges between them not
    logged, as in the LG M50 pulse file) show a different rest voltage on each side.
    The charge moved there is not in the data, so the SOC counted after such a gap is
    not the cell's.

    Returns
    -------
    list of (row, gap_s, v_before_V, v_after_V)
        *row* is the first row after the gap.
    """
    t = df["test_time_second"].to_numpy(dtype=float)
    if t.size < 3 or len(steps) < 2:
        return []
    long_dt = np.flatnonzero(gap_mask(t))
    if not long_dt.size:
        return []
    v = df["voltage_volt"].to_numpy(dtype=float)
    i = np.nan_to_num(df["current_ampere"].to_numpy(dtype=float))
    rest_A = max(float(steps.attrs.get("rest_current_A", 0.0)), 1e-9)
    bridged = set()
    if "gap_before" in steps.columns:
        st = steps["start_row"].to_numpy()
        bridged = {int(r) for r in st[steps["gap_before"].to_numpy(bool)]}
    out = []
    for k in long_dt:
        row = int(k) + 1
        if row in bridged or abs(i[k]) > rest_A or abs(i[row]) > rest_A:
            continue  # a counter gave the charge, or a load runs across the gap (counted)
        if abs(v[row] - v[k]) > min_move_V:
            out.append((row, float(t[row] - t[k]), float(v[k]), float(v[row])))
    return out
