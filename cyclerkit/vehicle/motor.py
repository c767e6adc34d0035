"""Traction motor: efficiency maps over speed x torque, torque envelopes,
controller current limit.

Sign convention: motor torque > 0 is MOTORING (electrical power drawn from
the DC bus), < 0 is GENERATING (regenerative braking, power returned).
Electrical power is positive when drawn from the bus:

* motoring:   P_elec = P_mech / eta_m(omega, |T|)
* generating: P_elec = P_mech * eta_g(omega, |T|)   (P_mech < 0)

(METHOD.md section 5).  The default maps come from a simple loss model in
per-unit of the rated point (speed omega_b, torque T_b = P_r / omega_b), with
w = omega/omega_b, tau = |T|/T_b and the flux weakened as 1/w above base
speed (f = min(1, 1/w))::

    P_loss / P_r = c0 f^2 + cc tau^2 / f^2 + ci w^1.5 f^2 + cw w^3

(magnetising + friction, copper, iron, windage).  It gives the island shape
of measured induction and permanent-magnet machines: low efficiency at low
torque (fixed losses dominate) and low speed, a maximum near mid speed and
mid-to-high torque.  Users may supply measured maps as CSV
(:func:`read_map_csv`).

Lookups interpolate the LOSS (W) bilinearly between the grid nodes, not the
efficiency: losses are smooth (near-quadratic) in torque and speed, while
efficiency P/(P + loss) is strongly curved at low load, so interpolating it
overstates the electrical power between nodes (by up to ~2 % of the motoring
energy on a driving cycle with the default 46 x 41 grid).  Efficiency tables
are kept for plots and the CSV layout; a measured map given as efficiencies
is converted to losses at its nodes (:meth:`MotorMap.__post_init__`).

References
----------
Larminie & Lowry, *Electric Vehicle Technology Explained*, ch. 7 (motor
losses k_c T^2 + k_i omega + k_w omega^3 + C); METHOD.md section 5.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, ParseError

RPM = 2.0 * math.pi / 60.0  #: rad/s per rpm


def _bilinear(x_grid: np.ndarray, y_grid: np.ndarray, table: np.ndarray,
              x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear interpolation on a rectilinear grid, clamped at the edges.

    ``table[i, j]`` is the value at ``(x_grid[i], y_grid[j])``.  Vectorised over
    arrays *x*, *y* of any common shape.
    """
    x = np.clip(x, x_grid[0], x_grid[-1])
    y = np.clip(y, y_grid[0], y_grid[-1])
    i = np.clip(np.searchsorted(x_grid, x, side="right") - 1, 0, x_grid.size - 2)
    j = np.clip(np.searchsorted(y_grid, y, side="right") - 1, 0, y_grid.size - 2)
    x0 = x_grid[i]
    y0 = y_grid[j]
    fx = (x - x0) / (x_grid[i + 1] - x0)
    fy = (y - y0) / (y_grid[j + 1] - y0)
    return ((1 - fx) * (1 - fy) * table[i, j] + fx * (1 - fy) * table[i + 1, j]
            + (1 - fx) * fy * table[i, j + 1] + fx * fy * table[i + 1, j + 1])


@dataclass(frozen=True)
class MotorMap:
    """Motor loss / efficiency maps and torque envelopes.

    Attributes
    ----------
    speed_rpm
        Ascending speed grid, rpm, starting at 0; its last value is the
        maximum speed.
    torque_Nm
        Ascending torque-magnitude grid, N m, starting at 0.
    efficiency_motoring, efficiency_generating
        Efficiency tables shape (n_speed, n_torque), fractions in [0, 1]
        (plots, CSV layout; the lookups use the loss tables).
    max_torque_Nm
        Motoring torque envelope at ``speed_rpm``, N m.
    max_generating_torque_Nm
        Generating (braking) torque envelope magnitude at ``speed_rpm``, N m.
    voltage_V
        Motor (DC-link) voltage held constant by the DC/DC converter, V.
    current_limit_A
        Controller DC current limit at ``voltage_V``, A (None = no limit).
    name
        Label for reports.
    rated_power_W
        Constant-power level of the envelope, W (None: the tabulated envelope only).
    loss_motoring_W, loss_generating_W
        Electrical-minus-mechanical loss tables, W, shape (n_speed, n_torque),
        the quantity interpolated by :meth:`electrical_power`.  Default:
        derived from the efficiency tables at the nodes where the shaft power
        is positive (loss = P (1/eta - 1) motoring, P (1 - eta) generating),
        the zero-speed / zero-torque nodes extrapolated from their neighbours.
    """

    speed_rpm: np.ndarray
    torque_Nm: np.ndarray
    efficiency_motoring: np.ndarray
    efficiency_generating: np.ndarray
    max_torque_Nm: np.ndarray
    max_generating_torque_Nm: np.ndarray
    voltage_V: float = 0.0
    current_limit_A: float | None = None
    name: str = "motor"
    rated_power_W: float | None = field(default=None)
    loss_motoring_W: np.ndarray | None = field(default=None, repr=False)
    loss_generating_W: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        s = np.asarray(self.speed_rpm, float)
        t = np.asarray(self.torque_Nm, float)
        em = np.asarray(self.efficiency_motoring, float)
        eg = np.asarray(self.efficiency_generating, float)
        for nm, arr in (("speed_rpm", s), ("torque_Nm", t)):
            if arr.ndim != 1 or arr.size < 2 or np.any(np.diff(arr) <= 0) or arr[0] < 0:
                raise ConfigError(f"motor map {nm}: needs >= 2 ascending non-negative values")
        for nm, arr in (("efficiency_motoring", em), ("efficiency_generating", eg)):
            if arr.shape != (s.size, t.size):
                raise ConfigError(f"motor map {nm}: shape {arr.shape}, expected ({s.size}, {t.size})")
            if np.any(~np.isfinite(arr)) or np.any(arr < 0) or np.any(arr > 1):
                raise ConfigError(f"motor map {nm}: efficiencies must be finite fractions in [0, 1]")
        for nm in ("max_torque_Nm", "max_generating_torque_Nm"):
            arr = np.asarray(getattr(self, nm), float)
            if arr.shape != s.shape or np.any(arr < 0) or np.any(~np.isfinite(arr)):
                raise ConfigError(f"motor {nm}: needs one non-negative value per speed_rpm point")
            object.__setattr__(self, nm, arr)
        object.__setattr__(self, "speed_rpm", s)
        object.__setattr__(self, "torque_Nm", t)
        object.__setattr__(self, "efficiency_motoring", em)
        object.__setattr__(self, "efficiency_generating", eg)
        p_node = (s * RPM)[:, None] * t[None, :]
        for nm, eff, motoring in (("loss_motoring_W", em, True), ("loss_generating_W", eg, False)):
            tab = getattr(self, nm)
            if tab is None:
                tab = _losses_from_efficiency(p_node, eff, motoring=motoring,
                                              fallback=None if motoring else self.loss_motoring_W)
            tab = np.asarray(tab, float)
            if tab.shape != (s.size, t.size) or np.any(~np.isfinite(tab)) or np.any(tab < 0):
                raise ConfigError(f"motor map {nm}: needs finite non-negative losses of shape ({s.size}, {t.size})")
            object.__setattr__(self, nm, tab)
        # rad/s grid cached for the vectorised lookups
        object.__setattr__(self, "_speed_rad_s", s * RPM)

    @property
    def max_speed_rad_s(self) -> float:
        return float(self.speed_rpm[-1] * RPM)

    @property
    def electrical_power_limit_W(self) -> float:
        """Controller limit on drawn/returned electrical power, W (inf if none)."""
        if self.current_limit_A is None or not self.voltage_V:
            return math.inf
        return float(self.current_limit_A * self.voltage_V)

    def max_torque(self, speed_rad_s: np.ndarray) -> np.ndarray:
        """Motoring torque envelope at *speed_rad_s*, N m (0 above max speed)."""
        w = np.abs(np.asarray(speed_rad_s, float))
        out = np.interp(w, self._speed_rad_s, self.max_torque_Nm)
        if self.rated_power_W:
            # linear interpolation of P/w between nodes would exceed the rated power
            with np.errstate(divide="ignore"):
                out = np.minimum(out, np.where(w > 0, self.rated_power_W / np.maximum(w, 1e-300), np.inf))
        return np.where(w > self.max_speed_rad_s * (1 + 1e-9), 0.0, out)

    def max_generating_torque(self, speed_rad_s: np.ndarray) -> np.ndarray:
        """Generating torque envelope magnitude at *speed_rad_s*, N m."""
        w = np.abs(np.asarray(speed_rad_s, float))
        out = np.interp(w, self._speed_rad_s, self.max_generating_torque_Nm)
        if self.rated_power_W:
            frac = float(np.max(self.max_generating_torque_Nm) / max(np.max(self.max_torque_Nm), 1e-300))
            with np.errstate(divide="ignore"):
                out = np.minimum(out, np.where(w > 0, frac * self.rated_power_W / np.maximum(w, 1e-300), np.inf))
        return np.where(w > self.max_speed_rad_s * (1 + 1e-9), 0.0, out)

    def loss(self, speed_rad_s: np.ndarray, torque_Nm: np.ndarray) -> np.ndarray:
        """Loss (electrical - mechanical power magnitude), W, at the operating
        points: bilinear in the motoring table for T >= 0, the generating one
        for T < 0; zero where the torque is zero (the motor is switched off)."""
        w = np.abs(np.asarray(speed_rad_s, float))
        tq = np.asarray(torque_Nm, float)
        w, tq = np.broadcast_arrays(w, tq)
        gen = tq < 0
        if not gen.any():
            out = _bilinear(self._speed_rad_s, self.torque_Nm, self.loss_motoring_W, w, tq)
        else:
            out = np.empty(w.shape)
            mot = ~gen
            out[mot] = _bilinear(self._speed_rad_s, self.torque_Nm, self.loss_motoring_W, w[mot], tq[mot])
            out[gen] = _bilinear(self._speed_rad_s, self.torque_Nm, self.loss_generating_W, w[gen], -tq[gen])
        return np.where(tq == 0, 0.0, out)

    def electrical_power(self, speed_rad_s: np.ndarray, torque_Nm: np.ndarray) -> np.ndarray:
        """DC electrical power, W (> 0 drawn when motoring, < 0 returned when
        generating): shaft power plus the interpolated loss.  Zero torque draws
        nothing (the motor is switched off when not needed, METHOD.md section
        5); a generating point whose loss exceeds the shaft power returns
        nothing (never draws)."""
        w = np.abs(np.asarray(speed_rad_s, float))
        tq = np.asarray(torque_Nm, float)
        pe = w * tq + self.loss(w, tq)
        return np.where(tq > 0, pe, np.where(tq < 0, np.minimum(pe, 0.0), 0.0))

    def efficiency(self, speed_rad_s: np.ndarray, torque_Nm: np.ndarray) -> np.ndarray:
        """Efficiency at the operating points, consistent with
        :meth:`electrical_power`: P_mech / P_elec motoring (T > 0), P_elec /
        P_mech generating (T < 0); 0 where the shaft power is zero."""
        w = np.abs(np.asarray(speed_rad_s, float))
        tq = np.asarray(torque_Nm, float)
        p = w * tq
        pe = self.electrical_power(w, tq)
        with np.errstate(invalid="ignore", divide="ignore"):
            eta = np.where(p > 0, p / np.where(pe > 0, pe, 1.0), np.where(p < 0, pe / np.where(p < 0, p, 1.0), 0.0))
        return np.clip(np.nan_to_num(eta), 0.0, 1.0)


def _losses_from_efficiency(p_node: np.ndarray, eff: np.ndarray, *, motoring: bool,
                            fallback: np.ndarray | None) -> np.ndarray:
    """Loss table (W) from an efficiency table at nodes of shaft power
    *p_node*: P (1/eta - 1) motoring, P (1 - eta) generating.  Nodes without a
    loss (zero power, zero efficiency) take the motoring loss (*fallback*)
    when there is one, else the value extrapolated linearly from the next two
    torque nodes of their speed row (clamped at 0); a row with none copies
    the nearest speed row that has losses."""
    with np.errstate(divide="ignore", invalid="ignore"):
        loss = np.where((p_node > 0) & (eff > 0), p_node * (1.0 / eff - 1.0) if motoring else p_node * (1.0 - eff),
                        np.nan)
    if fallback is not None:
        loss = np.where(np.isnan(loss) & (p_node > 0), fallback, loss)
    out = loss.copy()
    for i in range(out.shape[0]):
        row = out[i]
        ok = np.flatnonzero(np.isfinite(row))
        if ok.size == 0:
            continue
        if ok.size == 1:
            row[~np.isfinite(row)] = row[ok[0]]
            continue
        bad = np.flatnonzero(~np.isfinite(row))
        j0, j1 = ok[0], ok[1]
        for j in bad:
            # nearest finite neighbours along torque: interpolate inside, extrapolate at the ends
            lo, hi = ok[ok < j], ok[ok > j]
            if lo.size and hi.size:
                a, b = lo[-1], hi[0]
            elif hi.size:
                a, b = (hi[0], hi[1]) if hi.size > 1 else (j0, j1)
            else:
                a, b = (lo[-2], lo[-1]) if lo.size > 1 else (j0, j1)
            row[j] = max(row[a] + (row[b] - row[a]) * (j - a) / (b - a), 0.0)
    good = [i for i in range(out.shape[0]) if np.isfinite(out[i]).all()]
    if not good:
        return np.zeros_like(out)
    for i in range(out.shape[0]):
        if i not in good:
            out[i] = out[min(good, key=lambda g: abs(g - i))]
    return out


def torque_envelope(speed_rpm: np.ndarray, peak_torque_Nm: float, max_power_W: float) -> np.ndarray:
    """Constant torque up to the base speed, then constant power:
    T_max(w) = min(T_peak, P_max / w)."""
    w = np.asarray(speed_rpm, float) * RPM
    with np.errstate(divide="ignore"):
        return np.minimum(peak_torque_Nm, np.where(w > 0, max_power_W / np.maximum(w, 1e-12), np.inf))


@dataclass(frozen=True)
class LossCoefficients:
    """Per-unit loss model coefficients (see module docstring)."""

    constant: float = 0.03
    copper: float = 0.07
    iron: float = 0.03
    windage: float = 0.005


#: Induction-machine-like defaults: peak efficiency ~0.87, ~0.8 over most of the map.
INDUCTION_LOSSES = LossCoefficients(constant=0.03, copper=0.07, iron=0.03, windage=0.005)
#: Permanent-magnet defaults (Leaf-class motor + inverter, DC to shaft): peak ~0.96, >= 0.90 over most of
#: the envelope above ~15 % torque, ~0.75 at 3 % torque; 0.89 / 0.92 average motoring efficiency on
#: UDDS / HWFET in the ``leaf`` preset (the shape of ORNL's 2012 Leaf benchmark, an estimate, not a
#: measured map).
PMSM_LOSSES = LossCoefficients(constant=0.004, copper=0.04, iron=0.008, windage=0.0004)


def loss_model_map(*, rated_power_W: float, base_speed_rpm: float, max_speed_rpm: float,
                   peak_torque_Nm: float | None = None, voltage_V: float = 0.0,
                   current_limit_A: float | None = None,
                   losses: LossCoefficients = INDUCTION_LOSSES,
                   generating_torque_fraction: float = 1.0,
                   n_speed: int = 46, n_torque: int = 41, name: str = "motor") -> MotorMap:
    """Build a :class:`MotorMap` from the per-unit loss model.

    Parameters
    ----------
    rated_power_W
        Maximum (constant-power region) mechanical power, W; the envelope is
        min(peak torque, rated_power_W / w) exactly, not only at the nodes.
    base_speed_rpm
        End of the constant-torque region, rpm.
    max_speed_rpm
        Maximum motor speed, rpm.
    peak_torque_Nm
        Constant-torque level; default P_r / omega_base.
    losses
        Loss coefficients, per unit of ``rated_power_W`` at the base point.
    generating_torque_fraction
        Generating envelope as a fraction of the motoring one.
    """
    for nm, val in (("rated_power_W", rated_power_W), ("base_speed_rpm", base_speed_rpm),
                    ("max_speed_rpm", max_speed_rpm)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ConfigError(f"[motor] {nm}: must be a positive number, got {val!r}")
    if max_speed_rpm <= base_speed_rpm:
        raise ConfigError(f"[motor] max_speed_rpm ({max_speed_rpm:g}) must exceed "
                          f"base_speed_rpm ({base_speed_rpm:g})")
    if not 0 <= generating_torque_fraction <= 2:
        raise ConfigError("[motor] generating_torque_fraction: expected a value in [0, 2]")
    w_b = base_speed_rpm * RPM
    t_b = rated_power_W / w_b
    t_pk = t_b if peak_torque_Nm is None else float(peak_torque_Nm)
    if not t_pk > 0:
        raise ConfigError(f"[motor] peak_torque_Nm: must be positive, got {peak_torque_Nm!r}")
    # the corner of the envelope (end of constant torque) is a grid node
    corner_rpm = rated_power_W / t_pk / RPM
    speed = np.linspace(0.0, max_speed_rpm, n_speed)
    if 0 < corner_rpm < max_speed_rpm and np.min(np.abs(speed - corner_rpm)) > 1e-6 * max_speed_rpm:
        speed = np.union1d(speed, [corner_rpm])
    torque = np.linspace(0.0, t_pk, n_torque)
    loss = loss_model_W((speed * RPM)[:, None], torque[None, :], rated_power_W=rated_power_W,
                        base_speed_rpm=base_speed_rpm, losses=losses)
    p = (speed * RPM)[:, None] * torque[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        eta_m = np.where(p > 0, p / (p + loss), 0.0)
        eta_g = np.where(p > 0, np.clip((p - loss) / np.where(p > 0, p, 1.0), 0.0, 1.0), 0.0)
    env = torque_envelope(speed, t_pk, rated_power_W)
    return MotorMap(speed, torque, eta_m, eta_g, env, env * generating_torque_fraction,
                    voltage_V=float(voltage_V), current_limit_A=current_limit_A, name=name,
                    rated_power_W=float(rated_power_W), loss_motoring_W=loss, loss_generating_W=loss.copy())


def loss_model_W(speed_rad_s: np.ndarray, torque_Nm: np.ndarray, *, rated_power_W: float,
                 base_speed_rpm: float, losses: LossCoefficients = INDUCTION_LOSSES) -> np.ndarray:
    """The per-unit loss model of the module docstring evaluated exactly, W
    (same for motoring and generating), at any speed (rad/s) and torque
    magnitude (N m); the reference the map tables are built from."""
    w_b = base_speed_rpm * RPM
    t_b = rated_power_W / w_b
    w = np.abs(np.asarray(speed_rad_s, float)) / w_b
    tau = np.abs(np.asarray(torque_Nm, float)) / t_b
    f = np.minimum(1.0, 1.0 / np.maximum(w, 1e-12))
    pu = (losses.constant * f**2 + losses.copper * tau**2 / f**2
          + losses.iron * w**1.5 * f**2 + losses.windage * w**3)
    return pu * rated_power_W


def _read_rows(path: Path, required: tuple[str, ...]) -> tuple[list[str], list[tuple[int, list[float]]]]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ParseError(path, f"cannot read: {exc}") from exc
    lines = [(i, ln) for i, ln in enumerate(text.splitlines(), 1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ParseError(path, "empty file; expected header " + ",".join(required))
    hline, htext = lines[0]
    cols = [c.strip() for c in next(csv.reader([htext]))]
    for r in required:
        if r not in cols:
            raise ParseError(path, f"missing column {r!r}; header must contain " + ", ".join(required),
                             line=hline)
    rows = []
    for i, ln in lines[1:]:
        fields = next(csv.reader([ln]))
        vals = []
        for c, v in zip(cols, fields):
            try:
                x = float(v)
            except ValueError:
                raise ParseError(path, f"not a number: {v!r}", line=i, column=c) from None
            if not math.isfinite(x):
                raise ParseError(path, "NaN/inf not allowed", line=i, column=c)
            vals.append(x)
        if len(vals) < len(cols):
            raise ParseError(path, "missing value", line=i, column=cols[len(vals)])
        rows.append((i, vals))
    return cols, rows


def read_map_csv(map_path: str | Path, torque_curve_path: str | Path, *, voltage_V: float = 0.0,
                 current_limit_A: float | None = None, name: str | None = None) -> MotorMap:
    """Read a measured motor map from two CSV files.

    ``map_path``: long format, one row per grid point of a full speed x torque
    grid, columns ``speed_rpm,torque_Nm,efficiency_motoring`` and optionally
    ``efficiency_generating`` (fractions 0-1; generating defaults to motoring).
    ``torque_curve_path``: columns ``speed_rpm,max_torque_Nm`` and optionally
    ``max_generating_torque_Nm`` (default = motoring), interpolated onto the
    map's speed grid.
    """
    map_path, torque_curve_path = Path(map_path), Path(torque_curve_path)
    cols, rows = _read_rows(map_path, ("speed_rpm", "torque_Nm", "efficiency_motoring"))
    ix = {c: k for k, c in enumerate(cols)}
    arr = np.array([r for _, r in rows], float)
    for key in ("efficiency_motoring", "efficiency_generating"):
        if key in ix:
            bad = np.flatnonzero((arr[:, ix[key]] < 0) | (arr[:, ix[key]] > 1))
            if bad.size:
                raise ParseError(map_path, "efficiency must be a fraction in [0, 1]",
                                 line=rows[int(bad[0])][0], column=key)
    speeds = np.unique(arr[:, ix["speed_rpm"]])
    torques = np.unique(arr[:, ix["torque_Nm"]])
    if speeds.size * torques.size != len(rows):
        raise ParseError(map_path, f"not a full grid: {speeds.size} speeds x {torques.size} torques "
                         f"needs {speeds.size * torques.size} rows, found {len(rows)}")
    si = np.searchsorted(speeds, arr[:, ix["speed_rpm"]])
    ti = np.searchsorted(torques, arr[:, ix["torque_Nm"]])
    em = np.full((speeds.size, torques.size), np.nan)
    em[si, ti] = arr[:, ix["efficiency_motoring"]]
    eg = em.copy()
    if "efficiency_generating" in ix:
        eg[si, ti] = arr[:, ix["efficiency_generating"]]
    if np.isnan(em).any():
        raise ParseError(map_path, "duplicate (speed_rpm, torque_Nm) rows leave grid points empty")
    ccols, crows = _read_rows(torque_curve_path, ("speed_rpm", "max_torque_Nm"))
    cx = {c: k for k, c in enumerate(ccols)}
    carr = np.array([r for _, r in crows], float)
    order = np.argsort(carr[:, cx["speed_rpm"]])
    cs = carr[order, cx["speed_rpm"]]
    if np.any(np.diff(cs) <= 0):
        raise ParseError(torque_curve_path, "speed_rpm must be strictly increasing", column="speed_rpm")
    tmax = np.interp(speeds, cs, carr[order, cx["max_torque_Nm"]])
    gcol = cx.get("max_generating_torque_Nm")
    tgen = np.interp(speeds, cs, carr[order, gcol]) if gcol is not None else tmax.copy()
    return MotorMap(speeds, torques, em, eg, tmax, tgen, voltage_V=voltage_V,
                    current_limit_A=current_limit_A, name=name or map_path.stem)


def write_map_csv(motor: MotorMap, map_path: str | Path, torque_curve_path: str | Path) -> None:
    """Write *motor* in the layout :func:`read_map_csv` reads (a template for users)."""
    from .._io import atomic_path

    with atomic_path(map_path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["speed_rpm", "torque_Nm", "efficiency_motoring", "efficiency_generating"])
            for i, s in enumerate(motor.speed_rpm):
                for j, t in enumerate(motor.torque_Nm):
                    w.writerow([f"{s:.6g}", f"{t:.6g}", f"{motor.efficiency_motoring[i, j]:.5f}",
                                f"{motor.efficiency_generating[i, j]:.5f}"])
    with atomic_path(torque_curve_path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["speed_rpm", "max_torque_Nm", "max_generating_torque_Nm"])
            for s, a, b in zip(motor.speed_rpm, motor.max_torque_Nm, motor.max_generating_torque_Nm):
                w.writerow([f"{s:.6g}", f"{a:.6g}", f"{b:.6g}"])
