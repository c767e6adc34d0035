"""Vehicle configuration: body (road load and driveline), motor, DC/DC and
pack, read from a vehicle TOML file or a built-in preset.

Every field is SI with its unit in the name; :func:`vehicle_from_dict` checks
each value against a physical range and names the file, section and field of
anything missing or unphysical (``cyclerkit/data/vehicles/paper-ev.toml``
shows every key).
"""
from __future__ import annotations

import difflib
import math
import numbers
import sys
from dataclasses import asdict, dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .._io import read_config_text
from ..errors import ConfigError
from .motor import INDUCTION_LOSSES, PMSM_LOSSES, LossCoefficients, MotorMap, loss_model_map, read_map_csv

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Built-in vehicle presets (files in ``cyclerkit/data/vehicles``).
PRESETS = ("paper-ev", "leaf", "compact-ev", "suv-ev", "van-ev")


@dataclass(frozen=True)
class VehicleBody:
    """Road-load and driveline parameters (SI units).

    Attributes
    ----------
    mass_kg
        Test mass (vehicle + payload), kg.
    drag_coefficient
        Aerodynamic drag coefficient Cd, -.
    frontal_area_m2
        Frontal area A, m^2.
    rolling_f1
        Constant rolling-resistance coefficient f1, -.
    rolling_f2_s_per_m
        Speed-proportional rolling coefficient f2, s/m (f = f1 + f2 v).
    wheel_radius_m
        Dynamic tyre radius, m.
    gear_ratio
        Motor speed / wheel speed, -.
    gear_efficiency
        Gearbox + final drive efficiency, -.
    accessory_W
        Accessory (auxiliary) load on the battery, W, drawn at all times.
    regen_fraction
        Fraction of the braking force offered to the motor (rest: friction).
    regen_min_speed_m_s
        Below this average speed no regeneration (friction brakes only).
    rotating_mass_factor
        Equivalent-mass factor for the inertia term (>= 1; 1 in the paper).
    air_density_kg_m3, gravity_m_s2
        Constants (1.2 kg/m^3, 9.81 m/s^2 as FASTSim).
    """

    mass_kg: float
    drag_coefficient: float
    frontal_area_m2: float
    rolling_f1: float
    wheel_radius_m: float
    gear_ratio: float
    rolling_f2_s_per_m: float = 0.0
    gear_efficiency: float = 0.95
    accessory_W: float = 0.0
    regen_fraction: float = 1.0
    regen_min_speed_m_s: float = 0.0
    rotating_mass_factor: float = 1.0
    air_density_kg_m3: float = 1.2
    gravity_m_s2: float = 9.81


#: Cell formats with a documented default thermal model (:data:`cyclerkit.vehicle.pack.THERMAL_DEFAULTS`).
CELL_FORMATS = ("cylindrical", "pouch", "prismatic")


@dataclass(frozen=True)
class PackConfig:
    """Battery pack built from ``n_series`` x ``n_parallel`` identical cells.

    Attributes
    ----------
    n_series, n_parallel
        Cells in series and strings in parallel.
    soc0
        Initial SOC, fraction.
    ambient_C
        Ambient temperature, degC.
    current_limit_A
        Pack current limit, both directions, A (None: only the voltage limits).
    v_min_V, v_max_V
        Pack voltage limits, V (default: the cell limits of the parameters
        file x ``n_series``).
    soc_min, soc_max
        The usable SOC window.  At ``soc_min`` the pack is "empty": the rest of
        the cycle is not driven (zero current, flag ``limit_battery_empty``).
        Regeneration that would charge it above ``soc_max`` is refused (it
        goes to the friction brakes).  The ECM's tables are clamped at their
        SOC ends, so without the window the coulomb counter could leave 0-1.
    interconnect_resistance_ohm
        Busbar, weld and fuse resistance per cell, ohm, in series with every
        cell (lumped with its R0: its heat goes into the cell's thermal model).
    cell_format
        ``"cylindrical"``, ``"pouch"`` or ``"prismatic"``: selects the
        documented default thermal parameters used when the cell fit could
        not identify them (:data:`cyclerkit.vehicle.pack.THERMAL_DEFAULTS`).
    heat_capacity_J_per_K, thermal_resistance_K_per_W
        Per-cell lumped thermal parameters used when the cell fit could not
        identify them (they win over the ``cell_format`` default).
    """

    n_series: int
    n_parallel: int = 1
    soc0: float = 0.9
    ambient_C: float = 25.0
    current_limit_A: float | None = None
    v_min_V: float | None = None
    v_max_V: float | None = None
    soc_min: float = 0.0
    soc_max: float = 1.0
    interconnect_resistance_ohm: float = 0.0
    cell_format: str | None = None
    heat_capacity_J_per_K: float | None = None
    thermal_resistance_K_per_W: float | None = None

    def __post_init__(self) -> None:
        # one rule for the vehicle file, simulate_drive(soc0=...) and the CLI's --soc0
        for key in ("soc0", "soc_min", "soc_max", "ambient_C"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ConfigError(f"[pack] {key}: expected a finite number, got {v!r}")
            object.__setattr__(self, key, float(v))
        if int(self.n_series) < 1 or int(self.n_parallel) < 1:
            raise ConfigError(f"pack layout {self.n_series}s{self.n_parallel}p: needs >= 1 cell in series and "
                              "in parallel")
        for nm in ("soc0", "soc_min", "soc_max"):
            val = getattr(self, nm)
            if not (math.isfinite(val) and 0.0 <= val <= 1.0):
                raise ConfigError(f"pack {nm} = {val!r}: must be a fraction 0-1")
        if not self.soc_min < self.soc_max:
            raise ConfigError(f"pack SOC window: soc_min ({self.soc_min:g}) must be below soc_max ({self.soc_max:g})")
        if not self.soc_min < self.soc0 <= self.soc_max + 1e-12:
            raise ConfigError(f"pack soc0 ({self.soc0:g}) must lie in the SOC window ({self.soc_min:g}, "
                              f"{self.soc_max:g}]")
        if self.interconnect_resistance_ohm < 0 or not math.isfinite(self.interconnect_resistance_ohm):
            raise ConfigError(f"pack interconnect_resistance_ohm = {self.interconnect_resistance_ohm!r}: must be >= 0")
        if self.cell_format is not None and self.cell_format not in CELL_FORMATS:
            raise ConfigError(f"pack cell_format {self.cell_format!r}: expected one of {', '.join(CELL_FORMATS)}")

    @property
    def n_cells(self) -> int:
        return int(self.n_series) * int(self.n_parallel)

    @property
    def layout(self) -> str:
        """``"96s2p"``."""
        return f"{self.n_series}s{self.n_parallel}p"


@dataclass(frozen=True)
class AuxiliaryLoad:
    """Auxiliary (accessory, HVAC, 12 V) load on the battery, W, drawn at all
    times: constant, or tabulated against the ambient temperature (linear
    between the points, held beyond the ends), e.g. heating in the cold and
    air conditioning in the heat.

    Attributes
    ----------
    power_W
        Load at each ``ambient_C`` point, W (one value: constant).
    ambient_C
        Ascending ambient temperatures of the table, degC (empty: constant).
    """

    power_W: tuple[float, ...]
    ambient_C: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        p = tuple(float(x) for x in self.power_W)
        t = tuple(float(x) for x in self.ambient_C)
        if not p or any(not math.isfinite(x) or x < 0 for x in p):
            raise ConfigError(f"auxiliary load power_W {self.power_W!r}: needs finite values >= 0 W")
        if t and (len(t) != len(p) or any(not math.isfinite(x) for x in t)
                  or any(b <= a for a, b in zip(t, t[1:]))):
            raise ConfigError("auxiliary load: ambient_C must be ascending, one value per power_W value")
        if not t and len(p) != 1:
            raise ConfigError("auxiliary load: several power_W values need their ambient_C temperatures")
        object.__setattr__(self, "power_W", p)
        object.__setattr__(self, "ambient_C", t)

    def at(self, ambient_C: float) -> float:
        """Load at *ambient_C*, W."""
        if not self.ambient_C:
            return self.power_W[0]
        return float(np.interp(ambient_C, self.ambient_C, self.power_W))

    def describe(self) -> str:
        if not self.ambient_C:
            return f"{self.power_W[0]:g} W (constant)"
        return ", ".join(f"{p:g} W at {t:g} degC" for t, p in zip(self.ambient_C, self.power_W)) + \
            " (linear in the ambient temperature, held beyond the ends)"


@dataclass(frozen=True)
class VehicleConfig:
    """Vehicle body, motor, DC/DC, pack and auxiliary load.

    ``auxiliary`` (when set) replaces ``body.accessory_W`` by a load that may
    depend on the ambient temperature (:meth:`accessory_W_at`).
    """

    name: str
    body: VehicleBody
    motor: MotorMap
    pack: PackConfig
    dcdc_efficiency: float = 1.0
    description: str = ""
    source: str = ""
    auxiliary: AuxiliaryLoad | None = None
    references: tuple[str, ...] = ()

    def accessory_W_at(self, ambient_C: float) -> float:
        """Auxiliary load at *ambient_C*, W."""
        return self.auxiliary.at(ambient_C) if self.auxiliary is not None else self.body.accessory_W

    def summary(self) -> dict[str, Any]:
        """JSON-friendly description (without the map tables)."""
        m = self.motor
        return {
            "name": self.name, "description": self.description, "source": self.source,
            "references": list(self.references),
            "vehicle": asdict(self.body),
            "motor": {"name": m.name, "rated_power_W": m.rated_power_W,
                      "peak_torque_Nm": float(m.max_torque_Nm.max()),
                      "max_speed_rpm": float(m.speed_rpm[-1]), "voltage_V": m.voltage_V,
                      "current_limit_A": m.current_limit_A},
            "dcdc_efficiency": self.dcdc_efficiency,
            "pack": asdict(self.pack) | {"layout": self.pack.layout},
            "auxiliary": (self.auxiliary.describe() if self.auxiliary is not None
                          else f"{self.body.accessory_W:g} W (constant)"),
        }


#: Valid keys of every section of a vehicle file ("" = top level).
KNOWN_KEYS: dict[str, frozenset[str]] = {
    "": frozenset({"name", "description", "references", "vehicle", "motor", "dcdc", "pack", "auxiliary"}),
    "vehicle": frozenset({f.name for f in fields(VehicleBody)}),
    "motor": frozenset({"type", "name", "rated_power_W", "peak_torque_Nm", "base_speed_rpm", "max_speed_rpm",
                        "voltage_V", "current_limit_A", "generating_torque_fraction", "losses", "map_csv",
                        "torque_curve_csv"}),
    "motor.losses": frozenset({"constant", "copper", "iron", "windage"}),
    "dcdc": frozenset({"efficiency"}),
    "pack": frozenset({f.name for f in fields(PackConfig)}),
    "auxiliary": frozenset({"power_W", "ambient_C"}),
}


def _check_keys(sec: dict, section: str, src: str) -> None:
    """Unknown keys are errors (a typo would otherwise silently leave a
    default in place), with the closest valid name suggested."""
    valid = KNOWN_KEYS[section]
    for key in sec:
        if key in valid:
            continue
        close = difflib.get_close_matches(str(key), sorted(valid), n=1, cutoff=0.6)
        if section == "" :
            what = f"{src}: unknown {'section [' + str(key) + ']' if isinstance(sec[key], dict) else 'key ' + repr(key)}"
            hint = f"; did you mean {'[' + close[0] + ']' if isinstance(sec[key], dict) else repr(close[0])}?" \
                if close else f"; valid: {', '.join(sorted(valid))}"
        else:
            what = f"{src}: [{section}] {key}: unknown key"
            hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(sorted(valid))}"
        raise ConfigError(what + hint)


_REQ = object()


def _get(sec: dict, secname: str, key: str, src: str, default: Any = _REQ, *,
         lo: float | None = None, hi: float | None = None, lo_open: bool = False,
         integer: bool = False, optional: bool = False) -> Any:
    where = f"{src}: [{secname}] {key}"
    if key not in sec:
        if default is _REQ:
            raise ConfigError(f"{where}: missing (required)")
        return default
    val = sec[key]
    if optional and val is None:
        return None
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {val!r}")
    if integer and (not float(val).is_integer()):
        raise ConfigError(f"{where}: expected an integer, got {val!r}")
    val = int(val) if integer else float(val)
    if not math.isfinite(val):
        raise ConfigError(f"{where}: must be finite, got {val!r}")
    if lo is not None and (val <= lo if lo_open else val < lo):
        raise ConfigError(f"{where}: must be {'>' if lo_open else '>='} {lo:g}, got {val:g} (unphysical)")
    if hi is not None and val > hi:
        raise ConfigError(f"{where}: must be <= {hi:g}, got {val:g} (unphysical)")
    return val


def _get_str(sec: dict, secname: str, key: str, src: str, choices: tuple[str, ...] | None = None) -> str | None:
    if key not in sec:
        return None
    val = sec[key]
    if not isinstance(val, str):
        raise ConfigError(f"{src}: [{secname}] {key}: expected a string, got {val!r}")
    if choices is not None and val not in choices:
        close = difflib.get_close_matches(val, choices, n=1)
        raise ConfigError(f"{src}: [{secname}] {key}: expected one of {', '.join(choices)}, got {val!r}"
                          + (f" (did you mean {close[0]!r}?)" if close else ""))
    return val


def _auxiliary(sec: dict, src: str) -> AuxiliaryLoad:
    _check_keys(sec, "auxiliary", src)
    where = f"{src}: [auxiliary]"
    raw_p, raw_t = sec.get("power_W"), sec.get("ambient_C")
    if raw_p is None:
        raise ConfigError(f"{where} power_W: missing (required: a load in W, or a list with ambient_C)")
    as_list = lambda x: list(x) if isinstance(x, (list, tuple)) else [x]  # noqa: E731
    vals = as_list(raw_p)
    temps = [] if raw_t is None else as_list(raw_t)
    for key, lst in (("power_W", vals), ("ambient_C", temps)):
        for v in lst:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{where} {key}: expected finite numbers, got {v!r}")
    try:
        return AuxiliaryLoad(tuple(vals), tuple(temps))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def vehicle_from_dict(doc: dict, *, source: str = "<dict>", base_dir: Path | None = None) -> VehicleConfig:
    """Build a :class:`VehicleConfig` from the TOML structure (see
    ``cyclerkit/data/vehicles/paper-ev.toml`` for every key and
    :data:`KNOWN_KEYS`).

    Raises
    ------
    ConfigError
        A missing section or field, an unknown key (with the closest valid
        name), or an unphysical value; the message names the file, section
        and field.
    """
    _check_keys(doc, "", source)
    for secname in ("vehicle", "motor", "pack"):
        if not isinstance(doc.get(secname), dict):
            raise ConfigError(f"{source}: missing section [{secname}]")
    v, m, p = doc["vehicle"], doc["motor"], doc["pack"]
    d = doc.get("dcdc", {})
    for secname, sec in (("dcdc", d), ("auxiliary", doc.get("auxiliary", {}))):
        if not isinstance(sec, dict):
            raise ConfigError(f"{source}: [{secname}] must be a table")
    for secname, sec in (("vehicle", v), ("motor", m), ("pack", p), ("dcdc", d)):
        _check_keys(sec, secname, source)
    g = lambda key, **kw: _get(v, "vehicle", key, source, **kw)  # noqa: E731
    body = VehicleBody(
        mass_kg=g("mass_kg", lo=0, lo_open=True, hi=1e5),
        drag_coefficient=g("drag_coefficient", lo=0, hi=3),
        frontal_area_m2=g("frontal_area_m2", lo=0, hi=50),
        rolling_f1=g("rolling_f1", lo=0, hi=0.5),
        rolling_f2_s_per_m=g("rolling_f2_s_per_m", default=0.0, lo=0, hi=0.05),
        wheel_radius_m=g("wheel_radius_m", lo=0, lo_open=True, hi=3),
        gear_ratio=g("gear_ratio", lo=0, lo_open=True, hi=100),
        gear_efficiency=g("gear_efficiency", default=0.95, lo=0, lo_open=True, hi=1),
        accessory_W=g("accessory_W", default=0.0, lo=0, hi=1e6),
        regen_fraction=g("regen_fraction", default=1.0, lo=0, hi=1),
        regen_min_speed_m_s=g("regen_min_speed_m_s", default=0.0, lo=0, hi=50),
        rotating_mass_factor=g("rotating_mass_factor", default=1.0, lo=1, hi=2),
        air_density_kg_m3=g("air_density_kg_m3", default=1.2, lo=0, lo_open=True, hi=2),
        gravity_m_s2=g("gravity_m_s2", default=9.81, lo=0, lo_open=True, hi=30),
    )
    aux = None
    if "auxiliary" in doc:
        if "accessory_W" in v:
            raise ConfigError(f"{source}: give the auxiliary load once: [vehicle] accessory_W or [auxiliary], "
                              "not both")
        aux = _auxiliary(doc["auxiliary"], source)
    motor = _motor(m, source, base_dir)
    gp = lambda key, **kw: _get(p, "pack", key, source, **kw)  # noqa: E731
    soc_max = gp("soc_max", default=1.0, lo=0, hi=1)
    try:
        pack = PackConfig(
            n_series=gp("n_series", lo=1, integer=True, hi=10000),
            n_parallel=gp("n_parallel", default=1, lo=1, integer=True, hi=10000),
            # without an explicit start the range test starts at the top of the window
            soc0=gp("soc0", default=min(0.9, soc_max) if "soc_max" not in p else soc_max, lo=0, hi=1),
            soc_min=gp("soc_min", default=0.0, lo=0, hi=1),
            soc_max=soc_max,
            ambient_C=gp("ambient_C", default=25.0, lo=-60, hi=80),
            current_limit_A=gp("current_limit_A", default=None, lo=0, lo_open=True, optional=True),
            v_min_V=gp("v_min_V", default=None, lo=0, optional=True),
            v_max_V=gp("v_max_V", default=None, lo=0, lo_open=True, optional=True),
            interconnect_resistance_ohm=gp("interconnect_resistance_ohm", default=0.0, lo=0, hi=1.0),
            cell_format=_get_str(p, "pack", "cell_format", source, CELL_FORMATS),
            heat_capacity_J_per_K=gp("heat_capacity_J_per_K", default=None, lo=0, lo_open=True, hi=1e7,
                                     optional=True),
            thermal_resistance_K_per_W=gp("thermal_resistance_K_per_W", default=None, lo=0, lo_open=True, hi=1e4,
                                          optional=True),
        )
    except ConfigError as exc:
        if str(exc).startswith(source):
            raise
        raise ConfigError(f"{source}: [pack] {exc}") from None
    if pack.v_min_V is not None and pack.v_max_V is not None and pack.v_min_V >= pack.v_max_V:
        raise ConfigError(f"{source}: [pack] v_min_V must be below v_max_V")
    dcdc = _get(d, "dcdc", "efficiency", source, default=1.0, lo=0, lo_open=True, hi=1)
    refs = doc.get("references", ())
    refs = (refs,) if isinstance(refs, str) else tuple(str(r) for r in refs) if isinstance(refs, list) else ()
    return VehicleConfig(name=str(doc.get("name", Path(source).stem)), body=body, motor=motor,
                         pack=pack, dcdc_efficiency=dcdc, description=str(doc.get("description", "")),
                         source=source, auxiliary=aux, references=refs)


def _motor(m: dict, source: str, base_dir: Path | None) -> MotorMap:
    gm = lambda key, **kw: _get(m, "motor", key, source, **kw)  # noqa: E731
    mtype = m.get("type", "induction")
    if mtype not in ("induction", "pmsm", "csv"):
        raise ConfigError(f"{source}: [motor] type: expected 'induction', 'pmsm' or 'csv', got {mtype!r}")
    voltage = gm("voltage_V", lo=0, lo_open=True, hi=2000)
    ilim = gm("current_limit_A", default=None, lo=0, lo_open=True, optional=True)
    if mtype == "csv":
        base = base_dir or Path(".")
        for key in ("map_csv", "torque_curve_csv"):
            if not isinstance(m.get(key), str):
                raise ConfigError(f"{source}: [motor] {key}: required for type = 'csv' (path to a CSV)")
        motor = read_map_csv(base / m["map_csv"], base / m["torque_curve_csv"], voltage_V=voltage,
                             current_limit_A=ilim, name=str(m.get("name", "measured map")))
        rp = gm("rated_power_W", default=None, lo=0, lo_open=True, optional=True)
        return replace(motor, rated_power_W=rp) if rp is not None else motor
    defaults = INDUCTION_LOSSES if mtype == "induction" else PMSM_LOSSES
    lsec = m.get("losses", {})
    if not isinstance(lsec, dict):
        raise ConfigError(f"{source}: [motor.losses] must be a table")
    _check_keys(lsec, "motor.losses", source)
    losses = LossCoefficients(**{k: _get(lsec, "motor.losses", k, source, default=getattr(defaults, k),
                                         lo=0, hi=1) for k in ("constant", "copper", "iron", "windage")})
    try:
        return loss_model_map(
            rated_power_W=gm("rated_power_W", lo=0, lo_open=True, hi=1e7),
            base_speed_rpm=gm("base_speed_rpm", lo=0, lo_open=True, hi=1e5),
            max_speed_rpm=gm("max_speed_rpm", lo=0, lo_open=True, hi=1e5),
            peak_torque_Nm=gm("peak_torque_Nm", default=None, lo=0, lo_open=True, optional=True),
            voltage_V=voltage, current_limit_A=ilim, losses=losses,
            generating_torque_fraction=gm("generating_torque_fraction", default=1.0, lo=0, hi=2),
            name=str(m.get("name", f"{mtype} {gm('rated_power_W') / 1000:g} kW")))
    except ConfigError as exc:
        if str(exc).startswith(source):
            raise
        raise ConfigError(f"{source}: {exc}") from None


def load_vehicle(name_or_path: str | Path = "paper-ev") -> VehicleConfig:
    """A preset (:data:`PRESETS`) or a vehicle TOML file.

    Raises
    ------
    ConfigError
        Unknown preset, unreadable, non-UTF-8 or invalid TOML, unknown key,
        missing / unphysical field.
    """
    text = str(name_or_path)
    if text in PRESETS:
        ref = resources.files("cyclerkit").joinpath("data", "vehicles", f"{text}.toml")
        raw = ref.read_text(encoding="utf-8")
        src, base = f"preset:{text}", None
    else:
        path = Path(text)
        if not path.is_file():
            close = difflib.get_close_matches(text, PRESETS, n=1)
            raise ConfigError(f"{path}: no such vehicle file, and not a preset ({', '.join(PRESETS)})"
                              + (f"; did you mean {close[0]!r}?" if close else ""))
        raw = read_config_text(path, "vehicle file")  # UTF-8, else a ConfigError naming the line
        src, base = str(path), path.parent
    try:
        doc = tomllib.loads(raw)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{src}: invalid TOML: {exc}") from None
    return vehicle_from_dict(doc, source=src, base_dir=base)
