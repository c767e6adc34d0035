"""Equivalent-circuit cell model: N-RC Thevenin model with SOC/temperature
lookup tables, hysteresis, Arrhenius resistances and a lumped thermal model.

Model (METHOD.md §2, paper eqs. 6-8).  In the paper's sign (``I_d > 0`` on
discharge, ``I_d = -current_A``)::

    V      = Em(SOC, T) + Vh - I_d * R0 - sum_k Vk
    dVk/dt = -Vk / tau_k + I_d / Ck                       (tau_k = Rk * Ck)
    SOC    = SOC0 + 1/(3600 Q) * int(eta_i * current_A) dt, eta_i = eta on charge, 1 on discharge
    CT dT/dt = -(T - Ta) / RT + Ps,   Ps = I^2 R0 + sum_k Vk^2 / Rk

Resistances may also depend on the current magnitude: an optional factor
over |I| in C-rate per element (:attr:`CellModel.current_dependence`,
``R0(SOC, T, |I|) = R0(SOC, T) f0(|I|)``), applied wherever the resistance
is used (terminal voltage, RC states, heat) in every simulation mode.

Everything public in the cell wing takes and returns cyclerkit's sign,
``current_A > 0`` charges the cell; the conversion to ``I_d`` is internal.
This module holds the model and its parameter lookup; the simulators are in
:mod:`.simulate` (current driven) and :mod:`.driven` (power and voltage
driven), the discretisation is described in :mod:`.simulate`, the
``parameters.json`` schema in :mod:`.params_io`.

Hysteresis
----------
The OCV used is the mean curve ``ocv_V`` plus a state ``h`` in ``[-1, 1]``
that moves toward ``+1`` (charge branch ``ocv_charge_V``) while charging and
toward ``-1`` (discharge branch ``ocv_discharge_V``) while discharging:
``dh/dQ = (sign(I) - h) / (Q * hysteresis_soc_scale)``, i.e. the branch
switches exponentially over a charge throughput of
``hysteresis_soc_scale`` x capacity (default 1 % SOC).  After any 10 % SOC
step the state sits on the branch of the last current sign to better than
1e-4 of the hysteresis width.  ``hysteresis_soc_scale = 0`` gives the plain
"last non-zero current sign" switch (with a voltage jump at every reversal).
At rest ``h`` is held.

Temperature interpolation
-------------------------
Between table temperatures ``ln R`` is linear in ``1/T`` (kelvin), which is
exact for Arrhenius-shaped data; outside the table range resistances are
extrapolated with the element's activation energy where one is given, else
clamped.  OCV and time constants are linear in ``T`` between tables and
clamped outside.  SOC: linear, clamped at the ends of the grid.

References
----------
METHOD.md §2; G. L. Plett, *Battery Management Systems Vol. 1* (2015), ch. 2
(ESC hysteresis state); the paper's eqs. 6-8.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from . import params_io
from .temperature import KELVIN_OFFSET as KELVIN
from .temperature import R_GAS_J_PER_MOL_K as R_GAS


# ---------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------

def _fill_along_soc(tab: np.ndarray, soc: np.ndarray, name: str) -> np.ndarray:
    """Fill NaN entries of a (nT, nSOC) table by linear interpolation along
    SOC (constant beyond the last finite value); rows with no finite value
    are copied from the nearest temperature row that has data."""
    out = np.array(tab, dtype=float, copy=True)
    good_rows = []
    for r in range(out.shape[0]):
        row = out[r]
        ok = np.isfinite(row)
        if ok.all():
            good_rows.append(r)
            continue
        if not ok.any():
            continue
        out[r] = np.interp(soc, soc[ok], row[ok])
        good_rows.append(r)
    if not good_rows:
        raise ConfigError(f"table {name!r} has no finite value at any SOC or temperature")
    for r in range(out.shape[0]):
        if r not in good_rows:
            nearest = min(good_rows, key=lambda g: abs(g - r))
            out[r] = out[nearest]
    return out


def _lerp_take(col: np.ndarray, i0: np.ndarray, i1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``col[i0] + (col[i1] - col[i0]) * w``, computed in place on the
    gathered arrays (hot path of every table lookup)."""
    a = col.take(i0)
    v = col.take(i1)
    v -= a
    v *= w
    v += a
    return v


@dataclass(eq=False)
class CellModel:
    """Lookup-table N-RC equivalent-circuit model of one cell.

    Attributes
    ----------
    capacity_Ah : float
        Capacity used for coulomb counting, Ah.
    soc : ndarray, shape (nSOC,)
        Ascending SOC grid, fraction 0-1.
    temperatures_C : ndarray, shape (nT,)
        Ascending table temperatures, degC (length >= 1).
    ocv_V : ndarray, shape (nT, nSOC)
        Mean open-circuit voltage Em, V.
    r0_ohm : ndarray, shape (nT, nSOC)
        Series resistance, ohm.
    r_ohm, tau_s : list of ndarray, each (nT, nSOC)
        Resistance (ohm) and time constant (s) of RC pair k (1 to 3 pairs).
    coulombic_efficiency : float
        eta, applied to charge current.
    ocv_charge_V, ocv_discharge_V : ndarray or None
        Hysteresis branches; ``None`` means "same as ``ocv_V``".
    ea_J_per_mol : dict
        Activation energy per element (``"r0"``, ``"r1"``, ...), J/mol, used to
        extrapolate resistance beyond the table temperatures.
    t_ref_C : float
        Arrhenius reference temperature (informational; tables are absolute).
    heat_capacity_J_per_K, thermal_resistance_K_per_W : float or None
        Lumped thermal CT and RT; either ``None`` makes the model isothermal.
    v_min_V, v_max_V : float or None
        Cell voltage limits.
    hysteresis_soc_scale : float
        Charge throughput (fraction of capacity) over which the hysteresis
        state switches branch (e-folding); 0 = instant switch.
    current_dependence : dict
        Optional current dependence of resistances and time constants:
        element name (``"r0"``, ``"r1"``, ..., ``"tau1"``, ...) ->
        ``(c_rate, factor)``, the C-rate axis (|I| /
        capacity, 1/h, ascending, >= 2 points) and the factor applied to the
        table value, shape ``(n_c_rate,)`` or ``(nT, nSOC, n_c_rate)``
        (then linear in SOC and T like the tables), 1.0 at the lowest
        C-rate.  Linear in C-rate, clamped at both ends of the axis; applied
        in every simulation mode and in the heat term.  A time constant's
        factor follows the fact that a pair's dynamics change with the
        current (charge transfer and diffusion are non-linear), which a
        resistance factor alone cannot express.
    name : str
        Free label.
    notes : list of str
        What :meth:`from_parameters` had to repair (e.g. non-positive fitted
        values treated as not measurable).

    NaN table entries are filled along SOC at construction, and the lookup
    tables are precomputed then: treat an instance as immutable and derive
    variants with :func:`dataclasses.replace` (which re-validates).
    """

    capacity_Ah: float
    soc: np.ndarray
    temperatures_C: np.ndarray
    ocv_V: np.ndarray
    r0_ohm: np.ndarray
    r_ohm: list = field(default_factory=list)
    tau_s: list = field(default_factory=list)
    coulombic_efficiency: float = 1.0
    ocv_charge_V: np.ndarray | None = None
    ocv_discharge_V: np.ndarray | None = None
    ea_J_per_mol: dict = field(default_factory=dict)
    t_ref_C: float = 25.0
    heat_capacity_J_per_K: float | None = None
    thermal_resistance_K_per_W: float | None = None
    v_min_V: float | None = None
    v_max_V: float | None = None
    hysteresis_soc_scale: float = 0.01
    current_dependence: dict = field(default_factory=dict)
    name: str = ""
    notes: list = field(default_factory=list)

    # ------------------------------------------------------------------ init
    def __post_init__(self) -> None:
        self.capacity_Ah = float(self.capacity_Ah)
        if not self.capacity_Ah > 0:
            raise ConfigError(f"capacity_Ah must be > 0, got {self.capacity_Ah}")
        self.coulombic_efficiency = float(self.coulombic_efficiency)
        if not 0 < self.coulombic_efficiency <= 1.0 + 1e-12:
            raise ConfigError(f"coulombic_efficiency must be in (0, 1], got {self.coulombic_efficiency}")
        soc = np.atleast_1d(np.asarray(self.soc, dtype=float))
        temps = np.atleast_1d(np.asarray(self.temperatures_C, dtype=float))
        if soc.ndim != 1 or soc.size < 1 or not np.all(np.isfinite(soc)):
            raise ConfigError("soc grid must be a 1-D array of finite fractions")
        if np.any(np.diff(soc) <= 0):
            raise ConfigError("soc grid must be strictly ascending")
        if soc[0] < -0.5 or soc[-1] > 1.5:
            raise ConfigError(f"soc grid must be fractions 0-1 (got {soc[0]}..{soc[-1]}; percent?)")
        if temps.ndim != 1 or temps.size < 1 or np.any(np.diff(temps) <= 0):
            raise ConfigError("temperatures_C must be a strictly ascending 1-D array")
        self.soc, self.temperatures_C = soc, temps
        shape = (temps.size, soc.size)

        def table(x, name):
            a = np.asarray(x, dtype=float)
            if a.ndim == 1 and temps.size == 1:
                a = a[None, :]
            if a.ndim == 0:
                a = np.full(shape, float(a))
            if a.shape != shape:
                raise ConfigError(f"table {name!r} has shape {a.shape}, expected (n_temperatures, n_soc) = {shape}")
            return _fill_along_soc(a, soc, name)

        self.ocv_V = table(self.ocv_V, "ocv_V")
        self.r0_ohm = table(self.r0_ohm, "r0_ohm")
        if len(self.r_ohm) != len(self.tau_s):
            raise ConfigError(f"r_ohm has {len(self.r_ohm)} RC pairs but tau_s has {len(self.tau_s)}")
        if len(self.r_ohm) > 3:
            raise ConfigError(f"at most 3 RC pairs are supported, got {len(self.r_ohm)}")
        self.r_ohm = [table(r, f"r{k + 1}_ohm") for k, r in enumerate(self.r_ohm)]
        self.tau_s = [table(t, f"tau{k + 1}_s") for k, t in enumerate(self.tau_s)]
        for name, a in [("r0_ohm", self.r0_ohm)] + [(f"r{k + 1}_ohm", r) for k, r in enumerate(self.r_ohm)] \
                + [(f"tau{k + 1}_s", t) for k, t in enumerate(self.tau_s)]:
            if np.any(a <= 0):
                raise ConfigError(f"table {name!r} must be > 0 everywhere (min {a.min():.4g})")
        for attr in ("ocv_charge_V", "ocv_discharge_V"):
            v = getattr(self, attr)
            if v is not None:
                a = np.asarray(v, dtype=float)
                if a.size and not np.isfinite(a).any():
                    setattr(self, attr, None)
                else:
                    setattr(self, attr, table(a, attr))
        self.ea_J_per_mol = {str(k).lower(): float(v) for k, v in (self.ea_J_per_mol or {}).items()
                             if v is not None and np.isfinite(v)}
        for k in self.ea_J_per_mol:
            if k != "r0" and not (k.startswith("r") and k[1:].isdigit() and 1 <= int(k[1:]) <= self.n_rc):
                raise ConfigError(f"ea_J_per_mol key {k!r} is not an element of this model (r0..r{self.n_rc})")
        for attr in ("heat_capacity_J_per_K", "thermal_resistance_K_per_W"):
            v = getattr(self, attr)
            if v is not None:
                v = float(v)
                if not (np.isfinite(v) and v > 0):
                    raise ConfigError(f"{attr} must be > 0 or None, got {v}")
                setattr(self, attr, v)
        self.hysteresis_soc_scale = float(self.hysteresis_soc_scale)
        if self.hysteresis_soc_scale < 0:
            raise ConfigError("hysteresis_soc_scale must be >= 0")
        self.current_dependence = self._checked_current_dependence(self.current_dependence or {})
        self._build_tables()

    def _checked_current_dependence(self, cd: Mapping[str, Any]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        out = {}
        shape = (self.temperatures_C.size, self.soc.size)
        for key, value in cd.items():
            name = str(key).lower()
            if _cd_element(name, self.n_rc) is None:
                raise ConfigError(f"current_dependence key {key!r} is not a resistance or time constant of "
                                  f"this model (r0..r{self.n_rc}" + (f", tau1..tau{self.n_rc})" if self.n_rc else ")"))
            try:
                axis, factor = value
            except (TypeError, ValueError):
                raise ConfigError(f"current_dependence[{name!r}] must be a pair (c_rate, factor)") from None
            axis = np.asarray(axis, dtype=float)
            factor = np.asarray(factor, dtype=float)
            if axis.ndim != 1 or axis.size < 2 or not np.all(np.isfinite(axis)) or axis[0] < 0 \
                    or np.any(np.diff(axis) <= 0):
                raise ConfigError(f"current_dependence[{name!r}] c_rate must be >= 2 ascending C-rates >= 0")
            if factor.shape not in ((axis.size,), (*shape, axis.size)):
                raise ConfigError(f"current_dependence[{name!r}] factor has shape {factor.shape}, expected "
                                  f"({axis.size},) or (n_temperatures, n_soc, n_c_rate) = {(*shape, axis.size)}")
            if not (np.all(np.isfinite(factor)) and np.all(factor > 0)):
                raise ConfigError(f"current_dependence[{name!r}] factor must be finite and > 0")
            if np.any(np.abs(factor[..., 0] - 1.0) > 1e-9):
                raise ConfigError(f"current_dependence[{name!r}] factor must be 1.0 at the lowest C-rate "
                                  f"({axis[0]:g} C): the tables hold the value there")
            out[name] = (axis, factor)
        return out

    def _build_tables(self) -> None:
        """Precompute padded, flattened tables for fast vectorised lookup."""
        soc, temps = self.soc, self.temperatures_C
        self._soc_range = (float(soc[0]), float(soc[-1]))
        self._t_range = (float(temps[0]), float(temps[-1]))
        soc_p = soc if soc.size >= 2 else np.array([soc[0], soc[0] + 1.0])
        t_p = temps if temps.size >= 2 else np.array([temps[0], temps[0] + 1.0])
        self._soc_p, self._t_p = soc_p, t_p
        self._x_p = 1.0 / (t_p + KELVIN)
        self._nsp, self._ntp = soc_p.size, t_p.size

        def pad(a):
            if soc.size < 2:
                a = np.repeat(a, 2, axis=1)
            if temps.size < 2:
                a = np.repeat(a, 2, axis=0)
            return a

        ocv_c = self.ocv_charge_V if self.ocv_charge_V is not None else self.ocv_V
        ocv_d = self.ocv_discharge_V if self.ocv_discharge_V is not None else self.ocv_V
        n = self.n_rc
        # column-major (k, nT*nSOC) tables (tau1..n; r0, r1..n; OCV mean,
        # charge, discharge): 1-D takes per column are much faster than row
        # gathers on strided views
        self._tau_tab = np.ascontiguousarray(np.stack([pad(t).ravel() for t in self.tau_s])
                                             if n else np.empty((0, self._ntp * self._nsp)))
        self._r_tab = np.ascontiguousarray(np.stack([pad(self.r0_ohm).ravel()]
                                                    + [pad(r).ravel() for r in self.r_ohm]))
        self._ocv_tab = np.ascontiguousarray(np.stack([pad(self.ocv_V).ravel(), pad(ocv_c).ravel(),
                                                       pad(ocv_d).ravel()]))
        self._ea = np.array([self.ea_J_per_mol.get("r0", 0.0)]
                            + [self.ea_J_per_mol.get(f"r{k + 1}", 0.0) for k in range(n)])
        # current dependence per element (r0, r1..rn, tau1..taun), (n_el, n_c_rate, nT*nSOC) like
        # the tables
        m = max([ax.size for ax, _ in self.current_dependence.values()], default=2)
        self._cd_n = np.zeros(2 * n + 1, dtype=np.int64)
        self._cd_axis = np.zeros((2 * n + 1, m))
        self._cd_tab = np.ones((2 * n + 1, m, self._ntp * self._nsp))
        for name, (axis, factor) in self.current_dependence.items():
            e = _cd_element(name, n)
            self._cd_n[e] = axis.size
            self._cd_axis[e, : axis.size] = axis
            grid = np.broadcast_to(factor, (*self.ocv_V.shape, axis.size))
            self._cd_tab[e, : axis.size] = np.stack([pad(grid[..., c]).ravel() for c in range(axis.size)])
        multi_t = temps.size > 1
        #: positional arguments of cyclerkit.cell._kernel's loop describing this model
        c = np.ascontiguousarray
        self._kernel_tables = (c(soc_p), self._soc_range[0], self._soc_range[1], c(t_p), self._t_range[0],
                               self._t_range[1], c(self._x_p), KELVIN, self._tau_tab, self._r_tab,
                               self._ocv_tab, c(self._ea / R_GAS), self._cd_n,
                               self._cd_axis, self._cd_tab, 1.0 / self.capacity_Ah)
        #: the model's part of the kernel's configuration (compile-time constants there): more than one
        #: table temperature, an activation energy, current dependence
        self._kernel_flags = (multi_t, bool(np.any(self._ea != 0)), bool(np.any(self._cd_n > 0)))

    # ------------------------------------------------------------ properties
    @property
    def n_rc(self) -> int:
        """Number of RC pairs."""
        return len(self.r_ohm)

    @property
    def has_hysteresis(self) -> bool:
        """True when distinct charge/discharge OCV branches are present."""
        return self.ocv_charge_V is not None or self.ocv_discharge_V is not None

    @property
    def isothermal(self) -> bool:
        """True when the model has no thermal parameters."""
        return self.heat_capacity_J_per_K is None or self.thermal_resistance_K_per_W is None

    @property
    def c_F(self) -> list[np.ndarray]:
        """RC capacitances ``tau_k / R_k``, F."""
        return [t / r for r, t in zip(self.r_ohm, self.tau_s)]

    # ------------------------------------------------------------ indexing
    def _soc_index(self, soc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sp = self._soc_p
        s = np.clip(soc, self._soc_range[0], self._soc_range[1])
        i = np.searchsorted(sp, s, side="right") - 1
        np.clip(i, 0, self._nsp - 2, out=i)
        w = (s - sp[i]) / (sp[i + 1] - sp[i])
        return i, w

    def _temp_index(self, temperature_C: np.ndarray):
        """Bracket index, linear weight in T, weight in 1/T and the 1/T
        distance beyond the table range (for Arrhenius extrapolation)."""
        T = np.asarray(temperature_C, dtype=float)
        if self.temperatures_C.size == 1:
            x = 1.0 / (T + KELVIN)
            return np.intp(0), 0.0, 0.0, x - self._x_p[0]
        tp, xp = self._t_p, self._x_p
        Tc = np.clip(T, *self._t_range)
        j = np.searchsorted(tp, Tc, side="right") - 1
        np.clip(j, 0, self._ntp - 2, out=j)
        wl = (Tc - tp[j]) / (tp[j + 1] - tp[j])
        xc = 1.0 / (Tc + KELVIN)
        wg = (xc - xp[j]) / (xp[j + 1] - xp[j])
        extra = 1.0 / (T + KELVIN) - xc
        return j, wl, wg, extra

    def _soc_rows(self, tab: np.ndarray, i, ws, j):
        """SOC-interpolate every column of a (k, nT*nSOC) column-major table
        on the two temperature rows bracketing each sample: returns
        ``(lo, hi)``, each (k, N); ``hi`` is None for a single-temperature
        model."""
        nsp = self._nsp
        multi_t = self.temperatures_C.size > 1
        base = j * nsp + i if multi_t else i
        lo = np.stack([_lerp_take(col, base, base + 1, ws) for col in tab]) if tab.shape[0] \
            else np.empty((0, i.size))
        if not multi_t:
            return lo, None
        hi = np.stack([_lerp_take(col, base + nsp, base + nsp + 1, ws) for col in tab]) if tab.shape[0] \
            else np.empty((0, i.size))
        return lo, hi

    def _linear_in_t(self, tab, i, ws, tidx) -> np.ndarray:
        """Columns interpolated linearly in SOC and in T, (k, N)."""
        lo, hi = self._soc_rows(tab, i, ws, tidx[0])
        return lo if hi is None else lo + (hi - lo) * tidx[1]

    def _dynamic(self, i, ws, tidx):
        """(tau (n_rc, N), R (1 + n_rc, N)) at the SOC bracket (i, ws) and the
        temperature bracket *tidx*: R linear in SOC on each table row and
        ln R linear in 1/T between rows (Arrhenius beyond the range where an
        Ea is given)."""
        j, _, wg, extra = tidx
        tau = self._linear_in_t(self._tau_tab, i, ws, tidx)
        lo, hi = self._soc_rows(self._r_tab, i, ws, j)
        ea = (self._ea / R_GAS)[:, None]
        has_ea = bool(np.any(self._ea != 0))
        if hi is not None:
            expo = np.log(hi / lo) * wg
            if has_ea:
                expo += ea * extra
            return tau, lo * np.exp(expo)
        return tau, lo * np.exp(ea * extra) if has_ea else lo

    def _current_factor(self, element: int, current_A: np.ndarray, i, ws, tidx) -> np.ndarray:
        """Current-dependence factor of *element* (0 = R0, k = Rk, n_rc + k = tauk) at
        |current_A| (linear in C-rate, clamped; linear in SOC and T)."""
        axis = self._cd_axis[element, : self._cd_n[element]]
        c = np.clip(np.abs(current_A) / self.capacity_Ah, axis[0], axis[-1])
        kk = np.clip(np.searchsorted(axis, c, side="right") - 1, 0, axis.size - 2)
        w = (c - axis[kk]) / (axis[kk + 1] - axis[kk])
        f = self._linear_in_t(self._cd_tab[element, : axis.size], i, ws, tidx)   # (n_crate, N)
        n = np.arange(c.size)
        return f[kk, n] + (f[kk + 1, n] - f[kk, n]) * w

    def _ocv_cols(self, i, ws, tidx) -> np.ndarray:
        """(3, N): mean, charge and discharge OCV."""
        return self._linear_in_t(self._ocv_tab, i, ws, tidx)

    # --------------------------------------------------------------- lookup
    def lookup(self, soc, temperature_C=25.0, current_A=None) -> dict[str, np.ndarray]:
        """Parameters at the given SOC (fraction), temperature (degC) and,
        for a model with :attr:`current_dependence`, cell current (A).

        Vectorised; *soc*, *temperature_C* and *current_A* broadcast against
        each other.  Without *current_A* the resistances and time constants
        are those of the tables (the lowest C-rate, factor 1).

        Returns
        -------
        dict
            ``ocv_V`` (mean), ``ocv_charge_V``, ``ocv_discharge_V``,
            ``hysteresis_V`` (charge - discharge), ``r0_ohm``, ``rk_ohm``,
            ``tauk_s``, ``ck_F`` for k = 1..n_rc.  Short aliases ``ocv``,
            ``r0``, ``rk``, ``tauk`` are included.  Arrays have the broadcast
            shape (0-d for scalar inputs).
        """
        s, T, cur = np.broadcast_arrays(np.asarray(soc, dtype=float), np.asarray(temperature_C, dtype=float),
                                        np.asarray(0.0 if current_A is None else current_A, dtype=float))
        shape = s.shape
        s, T, cur = s.ravel(), T.ravel(), cur.ravel()
        i, ws = self._soc_index(s)
        tidx = self._temp_index(T)
        tau, R = self._dynamic(i, ws, tidx)
        if current_A is not None and self.current_dependence:
            R, tau = R.copy(), tau.copy()
            for e in np.flatnonzero(self._cd_n):
                f = self._current_factor(int(e), cur, i, ws, tidx)
                if e <= self.n_rc:
                    R[e] *= f
                else:
                    tau[e - self.n_rc - 1] *= f
        ocv = self._ocv_cols(i, ws, tidx)
        out: dict[str, np.ndarray] = {
            "ocv_V": ocv[0].reshape(shape),
            "ocv_charge_V": ocv[1].reshape(shape),
            "ocv_discharge_V": ocv[2].reshape(shape),
            "hysteresis_V": (ocv[1] - ocv[2]).reshape(shape),
            "r0_ohm": R[0].reshape(shape),
        }
        for k in range(self.n_rc):
            out[f"r{k + 1}_ohm"] = R[k + 1].reshape(shape)
            out[f"tau{k + 1}_s"] = tau[k].reshape(shape)
            out[f"c{k + 1}_F"] = (tau[k] / R[k + 1]).reshape(shape)
        aliases = {"ocv": out["ocv_V"], "r0": out["r0_ohm"]}
        for k in range(self.n_rc):
            aliases[f"r{k + 1}"] = out[f"r{k + 1}_ohm"]
            aliases[f"tau{k + 1}"] = out[f"tau{k + 1}_s"]
        out.update(aliases)
        return out

    # ---------------------------------------------------------- construction
    @classmethod
    def constant(cls, capacity_Ah: float = 3.0, *, r0_ohm: float = 0.02,
                 r_ohm: Sequence[float] = (0.01, 0.015), tau_s: Sequence[float] = (20.0, 400.0),
                 ocv_V: float | Sequence[float] = 3.7, soc: Sequence[float] | None = None,
                 hysteresis_V: float = 0.0, coulombic_efficiency: float = 1.0,
                 ea_J_per_mol: Mapping[str, float] | None = None, t_ref_C: float = 25.0,
                 heat_capacity_J_per_K: float | None = None,
                 thermal_resistance_K_per_W: float | None = None,
                 v_min_V: float | None = None, v_max_V: float | None = None,
                 hysteresis_soc_scale: float = 0.01) -> CellModel:
        """Model with SOC-independent R/tau at one temperature (``t_ref_C``).

        Parameters
        ----------
        ocv_V
            Scalar (flat OCV) or values on *soc* (default grid: 0..1,
            ``len(ocv_V)`` points).
        hysteresis_V
            Full charge-minus-discharge branch width, V (branches at
            ``ocv_V +- hysteresis_V/2``).
        ea_J_per_mol
            Activation energies per element for Arrhenius scaling away from
            ``t_ref_C``.
        """
        ocv = np.atleast_1d(np.asarray(ocv_V, dtype=float))
        if soc is None:
            soc_arr = np.array([0.0, 1.0]) if ocv.size == 1 else np.linspace(0.0, 1.0, ocv.size)
        else:
            soc_arr = np.asarray(soc, dtype=float)
        if ocv.size == 1:
            ocv = np.full(soc_arr.size, ocv[0])
        if ocv.size != soc_arr.size:
            raise ConfigError(f"ocv_V has {ocv.size} values but soc has {soc_arr.size}")
        full = lambda v: np.full((1, soc_arr.size), float(v))
        ocv2 = ocv[None, :]
        kw = {}
        if hysteresis_V:
            kw = dict(ocv_charge_V=ocv2 + hysteresis_V / 2, ocv_discharge_V=ocv2 - hysteresis_V / 2)
        return cls(capacity_Ah=capacity_Ah, soc=soc_arr, temperatures_C=np.array([t_ref_C], dtype=float),
                   ocv_V=ocv2, r0_ohm=full(r0_ohm), r_ohm=[full(r) for r in r_ohm],
                   tau_s=[full(t) for t in tau_s], coulombic_efficiency=coulombic_efficiency,
                   ea_J_per_mol=dict(ea_J_per_mol or {}), t_ref_C=t_ref_C,
                   heat_capacity_J_per_K=heat_capacity_J_per_K,
                   thermal_resistance_K_per_W=thermal_resistance_K_per_W,
                   v_min_V=v_min_V, v_max_V=v_max_V, hysteresis_soc_scale=hysteresis_soc_scale, **kw)


    @classmethod
    def from_parameters(cls, source: str | Path | Mapping[str, Any]) -> CellModel:
        """Build a model from a ``parameters.json`` path or an equivalent dict
        (schema in :mod:`cyclerkit.cell.params_io`).

        Raises
        ------
        ConfigError
            Naming the file / table / key that is missing or inconsistent.
        """
        d, where = params_io.read_parameters(source)
        kwargs = params_io.model_kwargs(d, where)
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    def to_parameters(self) -> dict[str, Any]:
        """The model as a ``parameters.json`` dict (schema in :mod:`cyclerkit.cell.params_io`)."""
        return params_io.model_to_parameters(self)


def _cd_element(name: str, n_rc: int) -> int | None:
    """Index of a current-dependence element in the kernel's tables: ``r0`` 0, ``rk`` k,
    ``tauk`` n_rc + k (k = 1..n_rc); None for a name that is not one of them."""
    for prefix, offset in (("tau", n_rc), ("r", 0)):
        if name.startswith(prefix) and name[len(prefix):].isdigit():
            k = int(name[len(prefix):])
            ok = 1 <= k <= n_rc or (prefix == "r" and k == 0)
            return offset + k if ok else None
    return None
