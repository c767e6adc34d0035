"""The canonical time-series record of cyclerkit.

Every reader returns a :class:`pandas.DataFrame` whose columns are Battery
Data Format (BDF, Battery Data Alliance, ontology 1.3) machine names with
fixed units, plus a :class:`RecordMetadata`.

Sign convention (BDF's, used everywhere in cyclerkit):
``current_ampere > 0`` charges the cell, ``< 0`` discharges it.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pandas is imported by whoever makes a frame, not by the schema
    import pandas as pd

#: Required columns: every reader produces them.
REQUIRED = ("test_time_second", "voltage_volt", "current_ampere")

#: Canonical column -> numpy dtype.  Columns not present in a source are absent
#: from the frame (not filled with NaN), except where documented.
COLUMNS: dict[str, str] = {
    "test_time_second": "float64",
    "voltage_volt": "float64",
    "current_ampere": "float64",
    "unix_time_second": "float64",
    "step_count": "int64",
    "step_id": "int64",
    "cycle_count": "int64",
    "step_type": "category",
    "step_time_second": "float64",
    "record_index": "int64",
    "ambient_temperature_celsius": "float64",
    "surface_temperature_celsius": "float64",
    "temperature_t1_celsius": "float64",
    "temperature_t2_celsius": "float64",
    "temperature_t3_celsius": "float64",
    "temperature_t4_celsius": "float64",
    "power_watt": "float64",
    "charging_capacity_ah": "float64",
    "discharging_capacity_ah": "float64",
    "charging_energy_wh": "float64",
    "discharging_energy_wh": "float64",
    "net_capacity_ah": "float64",
    "step_net_capacity_ah": "float64",
    "step_cumulative_capacity_ah": "float64",
    "step_cumulative_energy_wh": "float64",
    "step_charging_capacity_ah": "float64",
    "step_discharging_capacity_ah": "float64",
    "schedule_charging_capacity_ah": "float64",
    "schedule_discharging_capacity_ah": "float64",
    "schedule_charging_energy_wh": "float64",
    "schedule_discharging_energy_wh": "float64",
    "internal_resistance_ohm": "float64",
    "dc_internal_resistance_ohm": "float64",
    "ac_internal_resistance_ohm": "float64",
    "frequency_hertz": "float64",
    "real_impedance_ohm": "float64",
    "imaginary_impedance_ohm": "float64",
    # the rest of BDF's optional columns (ontology 1.3), so a BDF file keeps them
    "step_record_index": "int64",
    "temperature_t5_celsius": "float64",
    "net_energy_wh": "float64",
    "cumulative_capacity_ah": "float64",
    "cumulative_energy_wh": "float64",
    "step_net_energy_wh": "float64",
    "step_charging_energy_wh": "float64",
    "step_discharging_energy_wh": "float64",
    "cycle_charging_capacity_ah": "float64",
    "cycle_discharging_capacity_ah": "float64",
    "cycle_charging_energy_wh": "float64",
    "cycle_discharging_energy_wh": "float64",
    "cycle_net_capacity_ah": "float64",
    "cycle_net_energy_wh": "float64",
    "cycle_cumulative_capacity_ah": "float64",
    "cycle_cumulative_energy_wh": "float64",
    "absolute_impedance_ohm": "float64",
    "phase_degree": "float64",
    "ambient_pressure_pa": "float64",
    "applied_pressure_pa": "float64",
    "surface_pressure_pa": "float64",
}

#: Deprecated or older BDF names still found in files -> current machine name
#: (BDF CHANGELOG 0.2.0; the shipped Landt reference still has ``step_index``,
#: which holds program step numbers).
BDF_SYNONYMS: dict[str, str] = {
    "step_index": "step_id",
    "step_capacity_ah": "step_cumulative_capacity_ah",
    "step_energy_wh": "step_cumulative_energy_wh",
}

#: Preferred BDF labels ("Quantity / unit") for the machine names above.
PREFERRED_LABELS: dict[str, str] = {
    "test_time_second": "Test Time / s",
    "voltage_volt": "Voltage / V",
    "current_ampere": "Current / A",
    "unix_time_second": "Unix Time / s",
    "step_count": "Step Count / 1",
    "step_id": "Step ID",
    "cycle_count": "Cycle Count / 1",
    "step_type": "Step Type",
    "step_time_second": "Step Time / s",
    "record_index": "Record Index / 1",
    "ambient_temperature_celsius": "Ambient Temperature / degC",
    "surface_temperature_celsius": "Surface Temperature / degC",
    "temperature_t1_celsius": "Temperature T1 / degC",
    "temperature_t2_celsius": "Temperature T2 / degC",
    "temperature_t3_celsius": "Temperature T3 / degC",
    "temperature_t4_celsius": "Temperature T4 / degC",
    "power_watt": "Power / W",
    "charging_capacity_ah": "Charging Capacity / Ah",
    "discharging_capacity_ah": "Discharging Capacity / Ah",
    "charging_energy_wh": "Charging Energy / Wh",
    "discharging_energy_wh": "Discharging Energy / Wh",
    "net_capacity_ah": "Net Capacity / Ah",
    "step_net_capacity_ah": "Step Net Capacity / Ah",
    "step_cumulative_capacity_ah": "Step Cumulative Capacity / Ah",
    "step_cumulative_energy_wh": "Step Cumulative Energy / Wh",
    "step_charging_capacity_ah": "Step Charging Capacity / Ah",
    "step_discharging_capacity_ah": "Step Discharging Capacity / Ah",
    "schedule_charging_capacity_ah": "Schedule Charging Capacity / Ah",
    "schedule_discharging_capacity_ah": "Schedule Discharging Capacity / Ah",
    "schedule_charging_energy_wh": "Schedule Charging Energy / Wh",
    "schedule_discharging_energy_wh": "Schedule Discharging Energy / Wh",
    "internal_resistance_ohm": "Internal Resistance / ohm",
    "dc_internal_resistance_ohm": "DC Internal Resistance / ohm",
    "ac_internal_resistance_ohm": "AC Internal Resistance / ohm",
    "frequency_hertz": "Frequency / Hz",
    "real_impedance_ohm": "Real Impedance / ohm",
    "imaginary_impedance_ohm": "Imaginary Impedance / ohm",
    "step_record_index": "Step Record Index / 1",
    "temperature_t5_celsius": "Temperature T5 / degC",
    "net_energy_wh": "Net Energy / Wh",
    "cumulative_capacity_ah": "Cumulative Capacity / Ah",
    "cumulative_energy_wh": "Cumulative Energy / Wh",
    "step_net_energy_wh": "Step Net Energy / Wh",
    "step_charging_energy_wh": "Step Charging Energy / Wh",
    "step_discharging_energy_wh": "Step Discharging Energy / Wh",
    "cycle_charging_capacity_ah": "Cycle Charging Capacity / Ah",
    "cycle_discharging_capacity_ah": "Cycle Discharging Capacity / Ah",
    "cycle_charging_energy_wh": "Cycle Charging Energy / Wh",
    "cycle_discharging_energy_wh": "Cycle Discharging Energy / Wh",
    "cycle_net_capacity_ah": "Cycle Net Capacity / Ah",
    "cycle_net_energy_wh": "Cycle Net Energy / Wh",
    "cycle_cumulative_capacity_ah": "Cycle Cumulative Capacity / Ah",
    "cycle_cumulative_energy_wh": "Cycle Cumulative Energy / Wh",
    "absolute_impedance_ohm": "Absolute Impedance / ohm",
    "phase_degree": "Phase / deg",
    "ambient_pressure_pa": "Ambient Pressure / Pa",
    "applied_pressure_pa": "Applied Pressure / Pa",
    "surface_pressure_pa": "Surface Pressure / Pa",
}

#: Canonical step types (BDF "Common values" plus cyclerkit's).
STEP_TYPES = ("REST", "CC_CHG", "CC_DCH", "CV_CHG", "CV_DCH", "CCCV_CHG", "CCCV_DCH",
              "CHG", "DCH", "OCV", "EIS", "OTHER")

#: Temperature columns in the order a characterisation prefers them
#: (cell surface first, then aux thermocouples, then the chamber).
TEMPERATURE_PREFERENCE = ("surface_temperature_celsius", "temperature_t1_celsius",
                          "temperature_t2_celsius", "ambient_temperature_celsius")


@dataclass
class RecordMetadata:
    """What a reader learnt about a file besides the time series.

    Attributes
    ----------
    source_path : str
        File that was read.
    format : str
        Detected (or forced) layout name, e.g. ``"maccor_txt"``.
    software_version : str or None
        Cycler software / version where the file says it.
    channel, cell_id : str or None
        Tester channel and cell name / barcode where the file says them.
    start_time_utc : datetime or None
        Test start as an aware UTC datetime.
    timezone : str
        Zone in which naive wall-clock timestamps were interpreted.
    source_current_sign : str
        How the source signs current, e.g. ``"positive = charge"``,
        ``"magnitude + state column 'State'"``.
    units : dict
        Source unit of each canonical column, e.g. ``{"current_ampere": "mA"}``.
    conversions : list of str
        Human-readable list of what was converted (units, sign, time).
    warnings : list of str
        Problems found while reading that did not stop it.
    column_map : dict
        Canonical column -> source column header.
    extra : dict
        Anything else the preamble held (procedure, comments, ...).
    """

    source_path: str
    format: str
    software_version: str | None = None
    channel: str | None = None
    cell_id: str | None = None
    start_time_utc: _dt.datetime | None = None
    timezone: str = "UTC"
    source_current_sign: str = "positive = charge"
    units: dict[str, str] = field(default_factory=dict)
    conversions: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    column_map: dict[str, str] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def warn(self, message: str) -> None:
        """Record a warning (kept in order, duplicates dropped)."""
        if message not in self.warnings:
            self.warnings.append(message)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["start_time_utc"] = None if self.start_time_utc is None else self.start_time_utc.isoformat()
        d["extra"] = {k: _jsonable(v) for k, v in self.extra.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RecordMetadata":
        d = dict(d)
        st = d.get("start_time_utc")
        if st:
            d["start_time_utc"] = _dt.datetime.fromisoformat(st)
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, ensure_ascii=False)


def _jsonable(v: Any) -> Any:
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, (np.integer, np.floating)):
        return v.item()
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return str(v)


def canonical_order(df: "pd.DataFrame") -> "pd.DataFrame":
    """Return *df* with canonical columns first (in :data:`COLUMNS` order),
    cast to their canonical dtypes; unknown columns are kept after them."""
    cols = [c for c in COLUMNS if c in df.columns] + [c for c in df.columns if c not in COLUMNS]
    out = df[cols]
    casts = {}
    for c in cols:
        want = COLUMNS.get(c)
        if want is None or str(out[c].dtype) == want:
            continue
        casts[c] = want
    if casts:
        out = out.astype(casts)
    return out.reset_index(drop=True)


def table_from_arrays(arrays: dict[str, Any]):
    """Canonical Arrow table from column arrays, without copying numeric ones.

    Canonical columns come first in :data:`COLUMNS` order, cast to their
    canonical dtypes; categoricals (pandas or Arrow dictionaries) stay
    dictionary-encoded.
    """
    import pyarrow as pa
    order = [c for c in COLUMNS if c in arrays] + [c for c in arrays if c not in COLUMNS]
    cols = {}
    for name in order:
        v = arrays[name]
        want = COLUMNS.get(name)
        if hasattr(v, "codes") and hasattr(v, "categories"):  # a pandas Categorical
            v = pa.DictionaryArray.from_arrays(pa.array(v.codes, mask=v.codes < 0),
                                               pa.array(np.asarray(v.categories, dtype=object), type=pa.string()))
        elif isinstance(v, (pa.Array, pa.ChunkedArray)):
            pass
        else:
            v = np.asarray(v)
            if want in ("float64", "int64") and v.dtype != want:
                v = v.astype(want)
            v = pa.array(v)
        cols[name] = v
    return pa.table(cols)


def frame_from_arrays(arrays: dict[str, Any]) -> "pd.DataFrame":
    """Canonical DataFrame from column arrays without copying them.

    Built through Arrow (:func:`table_from_arrays`) with ``split_blocks``,
    which avoids the block consolidation (a full copy) of
    ``pandas.DataFrame(dict)``.
    """
    return table_from_arrays(arrays).to_pandas(split_blocks=True, self_destruct=True)


def step_count_from(key: np.ndarray) -> np.ndarray:
    """Step counter (1, 2, ...) that increments at every change of *key*."""
    change = np.ones(len(key), dtype=bool)
    if len(key) > 1:
        change[1:] = key[1:] != key[:-1]
    return np.cumsum(change).astype("int64")
