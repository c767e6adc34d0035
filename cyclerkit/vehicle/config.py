"""Vehicle configuration: body (road load and driveline), motor, DC/DC and
pack, read from a vehicle TOML file or a built-in preset.

Every field is SI with its unit in the name; :func:`vehicle_from_dict` checks
each value against a physical range and names the file, section and field of
anything missing or unphysical (``cyclerkit/data/vehicles/paper-ev.toml``
shows every key).
"""
from __future__ import annotations

import math
import sys
from dataclasses import asdict, dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .motor import INDUCTION_LOSSES, PMSM_LOSSES, LossCoefficients, MotorMap, loss_model_map, read_map_csv

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Built-in vehicle presets (files in ``cyclerkit/data/vehicles``).
PRESETS = ("paper-ev", "leaf")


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


@dataclass(frozen=True)
class PackConfig:
    """Battery pack built from ``n_series`` x ``n_parallel`` identical cells.

    ``current_limit_A`` is a pack current limit (both directions, A);
    ``v_min_V`` / ``v_max_V`` pack voltage limits (default: the cell limits
    of the parameters file x ``n_series``).  ``soc_min`` is the usable
    bottom of the SOC window: once the pack reaches it the battery is
    "empty", the rest of the cycle is not driven (zero current, the whole
    demand unmet, flag ``limit_battery_empty``).  The ECM's tables are
    clamped at their SOC ends, so without this cut-off the coulomb counter
    would run below 0.
    """

    n_series: int
    n_parallel: int = 1
    soc0: float = 0.9
    ambient_C: float = 25.0
    current_limit_A: float | None = None
    v_min_V: float | None = None
    v_max_V: float | None = None
    soc_min: float = 0.0


@dataclass(frozen=True)
class VehicleConfig:
    """Vehicle body, motor, DC/DC and pack."""

    name: str
    body: VehicleBody
    motor: MotorMap
    pack: PackConfig
    dcdc_efficiency: float = 1.0
    description: str = ""
    source: str = ""

    def summary(self) -> dict[str, Any]:
        """JSON-friendly description (without the map tables)."""
        m = self.motor
        return {
            "name": self.name, "description": self.description, "source": self.source,
            "vehicle": asdict(self.body),
            "motor": {"name": m.name, "rated_power_W": m.rated_power_W,
                      "peak_torque_Nm": float(m.max_torque_Nm.max()),
                      "max_speed_rpm": float(m.speed_rpm[-1]), "voltage_V": m.voltage_V,
                      "current_limit_A": m.current_limit_A},
            "dcdc_efficiency": self.dcdc_efficiency,
            "pack": asdict(self.pack),
        }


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


def vehicle_from_dict(doc: dict, *, source: str = "<dict>", base_dir: Path | None = None) -> VehicleConfig:
    """Build a :class:`VehicleConfig` from the TOML structure (see
    ``cyclerkit/data/vehicles/paper-ev.toml`` for every key).

    Raises
    ------
    ConfigError
        A missing section or field, or an unphysical value; the message names
        the file, section and field.
    """
    for secname in ("vehicle", "motor", "pack"):
        if not isinstance(doc.get(secname), dict):
            raise ConfigError(f"{source}: missing section [{secname}]")
    v, m, p = doc["vehicle"], doc["motor"], doc["pack"]
    d = doc.get("dcdc", {})
    if not isinstance(d, dict):
        raise ConfigError(f"{source}: [dcdc] must be a table")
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
        if rp is not None:
            motor = replace(motor, rated_power_W=rp)
    else:
        defaults = INDUCTION_LOSSES if mtype == "induction" else PMSM_LOSSES
        lsec = m.get("losses", {})
        if not isinstance(lsec, dict):
            raise ConfigError(f"{source}: [motor.losses] must be a table")
        losses = LossCoefficients(**{k: _get(lsec, "motor.losses", k, source, default=getattr(defaults, k),
                                             lo=0, hi=1) for k in ("constant", "copper", "iron", "windage")})
        try:
            motor = loss_model_map(
                rated_power_W=gm("rated_power_W", lo=0, lo_open=True, hi=1e7),
                base_speed_rpm=gm("base_speed_rpm", lo=0, lo_open=True, hi=1e5),
                max_speed_rpm=gm("max_speed_rpm", lo=0, lo_open=True, hi=1e5),
                peak_torque_Nm=gm("peak_torque_Nm", default=None, lo=0, lo_open=True, optional=True),
                voltage_V=voltage, current_limit_A=ilim, losses=losses,
                generating_torque_fraction=gm("generating_torque_fraction", default=1.0, lo=0, hi=2),
                name=f"{mtype} {gm('rated_power_W') / 1000:g} kW")
        except ConfigError as exc:
            if str(exc).startswith(source):
                raise
            raise ConfigError(f"{source}: {exc}") from None
    gp = lambda key, **kw: _get(p, "pack", key, source, **kw)  # noqa: E731
    pack = PackConfig(
        n_series=gp("n_series", lo=1, integer=True, hi=10000),
        n_parallel=gp("n_parallel", default=1, lo=1, integer=True, hi=10000),
        soc0=gp("soc0", default=0.9, lo=0, hi=1),
        soc_min=gp("soc_min", default=0.0, lo=0, hi=1),
        ambient_C=gp("ambient_C", default=25.0, lo=-60, hi=80),
        current_limit_A=gp("current_limit_A", default=None, lo=0, lo_open=True, optional=True),
        v_min_V=gp("v_min_V", default=None, lo=0, optional=True),
        v_max_V=gp("v_max_V", default=None, lo=0, lo_open=True, optional=True),
    )
    if pack.soc_min >= pack.soc0:
        raise ConfigError(f"{source}: [pack] soc_min ({pack.soc_min:g}) must be below soc0 ({pack.soc0:g})")
    if pack.v_min_V is not None and pack.v_max_V is not None and pack.v_min_V >= pack.v_max_V:
        raise ConfigError(f"{source}: [pack] v_min_V must be below v_max_V")
    dcdc = _get(d, "dcdc", "efficiency", source, default=1.0, lo=0, lo_open=True, hi=1)
    return VehicleConfig(name=str(doc.get("name", Path(source).stem)), body=body, motor=motor,
                         pack=pack, dcdc_efficiency=dcdc, description=str(doc.get("description", "")),
                         source=source)


def load_vehicle(name_or_path: str | Path = "paper-ev") -> VehicleConfig:
    """A preset (``paper-ev``, ``leaf``) or a vehicle TOML file.

    Raises
    ------
    ConfigError
        Unknown preset, unreadable TOML, missing / unphysical field.
    """
    text = str(name_or_path)
    if text in PRESETS:
        ref = resources.files("cyclerkit").joinpath("data", "vehicles", f"{text}.toml")
        raw = ref.read_text(encoding="utf-8")
        src, base = f"preset:{text}", None
    else:
        path = Path(text)
        if not path.is_file():
            raise ConfigError(f"{path}: no such vehicle file, and not a preset ({', '.join(PRESETS)})")
        raw = path.read_text(encoding="utf-8")
        src, base = str(path), path.parent
    try:
        doc = tomllib.loads(raw)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{src}: invalid TOML: {exc}") from exc
    return vehicle_from_dict(doc, source=src, base_dir=base)
