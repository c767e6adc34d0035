"""The cell model: an N-RC equivalent circuit with SOC/temperature lookup
tables, hysteresis and a lumped thermal model (METHOD.md §2).

:mod:`.model` holds :class:`CellModel` (tables, validation, lookup),
:mod:`.params_io` the ``parameters.json`` file, :mod:`.simulate` the
current-driven simulator, :mod:`.driven` the power- and voltage-driven ones,
:mod:`.response` impedance and step response, :mod:`.temperature` the
Arrhenius law; :mod:`.reference` and :mod:`.synthetic` known-truth cells and
cycler records generated from them; :mod:`.pybamm` the PyBaMM ``Thevenin``
parameter export.  The cell wing knows nothing of how its parameters were
fitted or where its current comes from.
"""
from .driven import PowerSimulationResult, VoltageSimulationResult, simulate_power, simulate_voltage
from .model import CellModel
from .response import impedance, step_response
from .simulate import SimulationResult, simulate
from .temperature import arrhenius_factor

__all__ = ["CellModel", "simulate", "simulate_power", "simulate_voltage", "impedance", "step_response",
           "SimulationResult", "PowerSimulationResult", "VoltageSimulationResult", "arrhenius_factor"]
