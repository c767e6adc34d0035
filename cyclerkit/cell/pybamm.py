"""Export a characterised cell as a PyBaMM ``Thevenin`` parameter set.

Layout follows PyBaMM's ``ECM_Example`` (``ecm_anchors.md`` §3):

* ``pybamm_parameters.json``: ``{"model": ..., "options": {"number of rc elements": n},
  "parameters": {...}, "notes": [...]}``.  Scalars are plain numbers; a
  function-of-state parameter is ``{"lookup_csv": "<file>", "inputs": [...]}``
  naming its CSV and PyBaMM's input variables.  Names are PyBaMM's:
  ``"Cell capacity [A.h]"``, ``"Open-circuit voltage [V]"``, ``"R0 [Ohm]"``,
  ``"R1 [Ohm]"``, ``"C1 [F]"``, ``"R2 [Ohm]"``, ``"C2 [F]"``,
  ``"Element-1 initial overpotential [V]"``, ..., ``"Initial temperature [K]"``,
  ``"Ambient temperature [K]"``, cut-offs and the two-node thermal set.
* ``pybamm_ocv.csv``: 1-D, header ``# SoC,OCV [V]``.
* ``pybamm_r0.csv``, ``pybamm_r1.csv``, ``pybamm_c1.csv``, ...: 3-D, header
  ``Temperature [degC],Current [A],SoC,R0 [Ohm]``; a **full regular grid in C
  order**, temperature slowest, current, SoC fastest (PyBaMM recovers the axes
  with ``np.unique`` and reshapes ``(nT, nI, nSoC)``).

Every value is taken from cyclerkit's own model of the same parameters
(:meth:`cyclerkit.cell.model.CellModel.lookup`), at the model's own nodes, so
that PyBaMM's linear interpolants reproduce it: the OCV (mean curve, at the
reference temperature) at every SOC node of the tables, held constant 0.05
beyond both ends exactly as cyclerkit holds it (no extrapolation past the
measured rests); resistances at the nodes of the tables, at the test
temperatures and 10 K beyond them (where cyclerkit applies the fitted
activation energies), and at the C-rates of the current dependence where
there is one; ``Ck = tauk / Rk`` at each node (cyclerkit keeps the time
constants when a resistance changes with current).  Between the temperature
nodes PyBaMM is linear in degC where cyclerkit is Arrhenius-linear (``ln R``
in ``1/T``), a difference of < 0.3 % of R for 15 K apart at 25 kJ/mol.

Conventions at this boundary:

* **temperature** of the R/C inputs in **degC**; ``Initial temperature [K]``
  and ``Ambient temperature [K]`` in **kelvin** (reference temperature of the fit);
* **current** positive on **discharge** (PyBaMM); the current axis is ``0`` and
  ``+-`` each C-rate class of the current dependence (else ``+-1 C``), padded to
  ``+-10 C`` with the last values (cyclerkit holds its factor there);
* thermal: PyBaMM's cell + jig model is mapped onto cyclerkit's one-node model
  by ``Cell thermal mass = CT``, ``Cell-jig heat transfer coefficient = 1/RT``
  and a jig of 1e9 J/K (held at ambient).  When the thermal parameters were
  not identifiable, ECM_Example's values are written and a note says so;
* PyBaMM's Thevenin model has no hysteresis: the OCV is the mean curve.

Loading it (PyBaMM's own loaders; the file names are relative to the folder)::

    import pybamm, json, pathlib
    d = pathlib.Path("out")
    spec = json.loads((d / "pybamm_parameters.json").read_text())
    ocv = pybamm.parameters.process_1D_data("pybamm_ocv.csv", path=d)
    grids = {n: pybamm.parameters.process_3D_data_csv(v["lookup_csv"], path=d)
             for n, v in spec["parameters"].items() if isinstance(v, dict) and len(v["inputs"]) == 3}
    values = {n: v for n, v in spec["parameters"].items() if not isinstance(v, (dict, str))}
    values["Open-circuit voltage [V]"] = lambda sto: pybamm.Interpolant(*ocv[1], sto, ocv[0])
    for n, (name, (x, y)) in grids.items():
        values[n] = lambda T, I, s, x=x, y=y, name=name: pybamm.Interpolant(x, y, [T, I, s], name)
    model = pybamm.equivalent_circuit.Thevenin(options=spec["options"])
    sim = pybamm.Simulation(model, parameter_values=pybamm.ParameterValues(values))
    sol = sim.solve([0, 3600])

(:func:`load_parameter_values` does the same; :func:`load_thevenin` also gives the model with
its SoC events moved beyond 0 and 1, so that ``"Initial SoC": 1.0`` solves: PyBaMM's plain
Thevenin model refuses to start at SoC 1 exactly.)
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .._io import atomic_path, write_text_atomic
from .temperature import KELVIN_OFFSET as KELVIN
from ..errors import DataError

#: PyBaMM input names of the 3-D functions, in their positional order.
RC_INPUTS = ["Cell temperature [degC]", "Current [A]", "SoC"]
#: Former fixed OCV grid (kept for callers; the export now uses the model's own SOC nodes).
OCV_SOC = np.round(np.arange(-0.05, 1.05 + 1e-9, 0.01), 10)


@dataclass
class PyBaMMExport:
    """The parameter set and its lookup tables (file name -> DataFrame)."""

    parameters: dict
    tables: dict[str, pd.DataFrame]
    n_rc: int
    notes: list[str] = field(default_factory=list)

    def to_json_dict(self) -> dict:
        return {"model": "pybamm.equivalent_circuit.Thevenin",
                "options": {"number of rc elements": self.n_rc},
                "sign_convention": "current positive on discharge (PyBaMM)",
                "parameters": self.parameters, "notes": self.notes}


def grid_frame(temperatures_C, current_A, soc, values: np.ndarray, value_name: str) -> pd.DataFrame:
    """Full regular 3-D grid, C order (T slowest, current, SoC fastest)."""
    T, I, S = np.meshgrid(temperatures_C, current_A, soc, indexing="ij")
    v = np.broadcast_to(values, T.shape)
    return pd.DataFrame({"Temperature [degC]": T.ravel(order="C"), "Current [A]": I.ravel(order="C"),
                         "SoC": S.ravel(order="C"), value_name: v.ravel(order="C")})


def _axes(model, current_C: float, subdivide: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """SoC, temperature (degC), discharge-positive current (A) axes and the C-rate of each current.

    The SoC axis holds the model's nodes, each interval cut into *subdivide* parts: PyBaMM
    interpolates ``Ck`` linearly where cyclerkit interpolates ``tauk`` and ``Rk`` (their ratio
    is not linear between nodes)."""
    soc = np.asarray(model.soc, float)
    fine = [soc[:1]] + [np.linspace(a, b, subdivide + 1)[1:] for a, b in zip(soc[:-1], soc[1:])]
    s_ax = np.unique(np.round(np.concatenate([[soc[0] - 0.05]] + fine + [[soc[-1] + 0.05]]), 10))
    T = np.asarray(model.temperatures_C, float)
    t_ax = np.concatenate([[T[0] - 10.0], T, [T[-1] + 10.0]])
    # without a current dependence R does not change along the current axis: its two ends
    # (and 0) are enough
    classes = np.zeros(0)
    if model.current_dependence:
        classes = np.unique(np.concatenate([ax for ax, _ in model.current_dependence.values()]))
        classes = classes[classes > 0]
    c = np.unique(np.concatenate(([0.0], classes, [max(current_C, 1.5 * classes.max(initial=0.0))])))
    c_ax = np.concatenate((-c[:0:-1], c))
    return s_ax, t_ax, c_ax * model.capacity_Ah, c_ax


def build_pybamm(params: dict, *, current_C: float = 10.0) -> PyBaMMExport:
    """Build the PyBaMM parameter set from a parameters.json dict (module docstring): every value
    from :class:`cyclerkit.cell.model.CellModel` of the same dict, at its own nodes."""
    from .model import CellModel
    try:
        model = CellModel.from_parameters(params)
    except (KeyError, ValueError) as exc:
        raise DataError(f"parameters cannot make a cell model for the PyBaMM export: {exc}") from exc
    n_rc = model.n_rc
    cap = float(model.capacity_Ah)
    notes: list[str] = list(getattr(model, "notes", []) or [])
    s_ax, t_ax, i_ax, c_ax = _axes(model, current_C)
    arrh = params.get("arrhenius") or {}
    T = np.asarray(model.temperatures_C, float)
    t_ref = float(arrh.get("t_ref_C", T[int(np.argmin(np.abs(T - 25.0)))]))
    if not (T[0] <= t_ref <= T[-1]):
        t_ref = float(T[int(np.argmin(np.abs(T - t_ref)))])
    # values on the full grid, looked up exactly as cyclerkit's simulator does
    Tg, Ig, Sg = np.meshgrid(t_ax, i_ax, s_ax, indexing="ij")
    look = model.lookup(Sg, Tg, current_A=-Ig)          # cyclerkit's sign: discharge negative
    tables: dict[str, pd.DataFrame] = {}
    ocv = model.lookup(s_ax, t_ref)["ocv_V"]
    tables["pybamm_ocv.csv"] = pd.DataFrame({"# SoC": s_ax, "OCV [V]": ocv})
    p: dict = {
        "chemistry": "ecm",
        "Initial SoC": 0.5,
        "Initial temperature [K]": t_ref + KELVIN,
        "Ambient temperature [K]": t_ref + KELVIN,
        "Cell capacity [A.h]": cap,
        "Nominal cell capacity [A.h]": cap,
        "Current function [A]": cap,
        "Open-circuit voltage [V]": {"lookup_csv": "pybamm_ocv.csv", "inputs": ["SoC"]},
        "Entropic change [V/K]": 0.0,
    }
    inside = (s_ax >= 0) & (s_ax <= 1)
    o_lo, o_hi = float(np.min(ocv[inside] if inside.any() else ocv)), float(np.max(ocv[inside] if inside.any() else ocv))
    vl = params.get("voltage_limits_V")
    lo_v = float(vl[0]) if vl and vl[0] is not None else o_lo - 0.05
    hi_v = float(vl[1]) if vl and vl[1] is not None else o_hi + 0.05
    if not (vl and vl[0] is not None and vl[1] is not None):
        notes.append("voltage cut-offs not measured: set 50 mV outside the OCV range")
    # PyBaMM refuses to start a simulation whose voltage is at a cut-off: "Initial SoC" 1.0 (or
    # 0.0) must lie strictly inside them
    if hi_v <= o_hi + 1e-3:
        notes.append(f"upper cut-off raised from {hi_v:.4g} V to {o_hi + 0.01:.4g} V so that the highest OCV "
                     "(SOC 1) lies inside it (PyBaMM's events are checked at the initial state)")
        hi_v = o_hi + 0.01
    if lo_v >= o_lo - 1e-3:
        notes.append(f"lower cut-off lowered from {lo_v:.4g} V to {o_lo - 0.01:.4g} V so that the lowest OCV "
                     "(SOC 0) lies inside it")
        lo_v = o_lo - 0.01
    p["Upper voltage cut-off [V]"] = hi_v
    p["Lower voltage cut-off [V]"] = lo_v
    for k in range(n_rc + 1):
        label = "R0 [Ohm]" if k == 0 else f"R{k} [Ohm]"
        fname = f"pybamm_r{k}.csv"
        r = look["r0_ohm"] if k == 0 else look[f"r{k}_ohm"]
        tables[fname] = grid_frame(t_ax, i_ax, s_ax, r, label)
        p[label] = {"lookup_csv": fname, "inputs": RC_INPUTS}
        if k > 0:
            cname = f"pybamm_c{k}.csv"
            tables[cname] = grid_frame(t_ax, i_ax, s_ax, look[f"tau{k}_s"] / r, f"C{k} [F]")
            p[f"C{k} [F]"] = {"lookup_csv": cname, "inputs": RC_INPUTS}
            p[f"Element-{k} initial overpotential [V]"] = 0.0
    if T.size == 1:
        notes.append(f"single test temperature {T[0]:g} degC: R and C tables do not depend on temperature")
    if not model.current_dependence:
        notes.append("no current dependence measured: R and C tables equal at every current")
    notes.append("the OCV is the mean of the charge and discharge branches at the reference temperature "
                 f"{t_ref:g} degC (PyBaMM's Thevenin model has no hysteresis; Entropic change 0)")
    th = params.get("thermal") or {}
    ct, rt = th.get("heat_capacity_J_per_K"), th.get("thermal_resistance_K_per_W")
    if ct and rt:
        p["Cell thermal mass [J/K]"] = float(ct)
        p["Cell-jig heat transfer coefficient [W/K]"] = 1.0 / float(rt)
        p["Jig thermal mass [J/K]"] = 1e9
        p["Jig-air heat transfer coefficient [W/K]"] = 1e3
    else:
        p.update({"Cell thermal mass [J/K]": 1000.0, "Cell-jig heat transfer coefficient [W/K]": 10.0,
                  "Jig thermal mass [J/K]": 500.0, "Jig-air heat transfer coefficient [W/K]": 10.0})
        notes.append("thermal parameters not identified: ECM_Example thermal values written")
    return PyBaMMExport(parameters=p, tables=tables, n_rc=n_rc, notes=notes)


def write_pybamm(params: dict, out_dir: str | Path, **kw) -> list[Path]:
    """Write ``pybamm_parameters.json`` and its lookup CSVs into *out_dir* (atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    exp = build_pybamm(params, **kw)
    paths = []
    for name, frame in exp.tables.items():
        with atomic_path(out / name) as tmp:
            frame.to_csv(tmp, index=False, float_format="%.10g")
        paths.append(out / name)
    paths.append(write_text_atomic(out / "pybamm_parameters.json",
                                   json.dumps(exp.to_json_dict(), indent=2)))
    return paths


def read_grid_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Read a 3-D lookup CSV the way PyBaMM does (``genfromtxt``, skip header,
    ``np.unique`` axes, C-order reshape): returns ``(T, I, SoC, values(nT, nI, nSoC))``."""
    data = np.genfromtxt(path, delimiter=",", skip_header=1)
    x1, x2, x3 = (np.unique(data[:, k]) for k in range(3))
    return x1, x2, x3, data[:, 3].reshape(x1.size, x2.size, x3.size, order="C")


def load_parameter_values(json_path: str | Path):  # pragma: no cover - needs pybamm
    """A ``pybamm.ParameterValues`` from ``pybamm_parameters.json`` and its CSVs, read with
    PyBaMM's own loaders (``pybamm.parameters.process_1D_data`` / ``process_3D_data_csv``;
    requires PyBaMM).  Use with ``pybamm.equivalent_circuit.Thevenin(options=spec["options"])``
    (``spec`` the JSON); the module docstring shows the same in a few lines."""
    import pybamm

    json_path = Path(json_path)
    folder = str(json_path.parent)
    spec = json.loads(json_path.read_text())
    values: dict = {}
    for name, v in spec["parameters"].items():
        if isinstance(v, dict) and "lookup_csv" in v:
            if len(v["inputs"]) == 1:
                label, (x, y) = pybamm.parameters.process_1D_data(v["lookup_csv"], path=folder)
                values[name] = lambda sto, x=x, y=y, label=label: pybamm.Interpolant(x, y, sto, label)
            else:
                label, (x, y) = pybamm.parameters.process_3D_data_csv(v["lookup_csv"], path=folder)
                values[name] = (lambda T, I, s, x=x, y=y, label=label:
                                pybamm.Interpolant(x, y, [T, I, s], label))
        elif not isinstance(v, str):
            values[name] = v
    return pybamm.ParameterValues(values)


def thevenin_model(options: dict | None = None, *, soc_margin: float = 0.05):  # pragma: no cover - needs pybamm
    """``pybamm.equivalent_circuit.Thevenin`` whose SoC events sit *soc_margin* beyond 0 and 1.

    PyBaMM stops a Thevenin simulation when SoC reaches 0 or 1 and refuses to start one at
    exactly 1 (its "Maximum SoC" event, ``1 - SoC``, is zero there), so ``"Initial SoC": 1.0``
    does not solve with the plain model.  cyclerkit's SOC 1 is the end of the test's full
    charge, not a limit of the cell (the tables are held beyond it and the voltage cut-offs
    stop a discharge or charge): the events are moved to ``-soc_margin`` and ``1 + soc_margin``
    (the exported tables' padded ends), and the voltage cut-offs stay as written."""
    import pybamm
    model = pybamm.equivalent_circuit.Thevenin(options=options or {})
    soc = model.variables["SoC"]
    model.events = [e for e in model.events if e.name not in ("Maximum SoC", "Minimum SoC")] + [
        pybamm.Event("Maximum SoC", 1.0 + soc_margin - soc), pybamm.Event("Minimum SoC", soc + soc_margin)]
    return model


def load_thevenin(json_path: str | Path):  # pragma: no cover - needs pybamm
    """``(model, parameter_values)`` for PyBaMM from an exported ``pybamm_parameters.json``:
    :func:`thevenin_model` with the export's options and :func:`load_parameter_values`."""
    spec = json.loads(Path(json_path).read_text())
    return thevenin_model(spec.get("options")), load_parameter_values(json_path)
