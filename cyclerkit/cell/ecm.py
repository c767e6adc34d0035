"""Former single-module home of the cell model, kept so that ``from
cyclerkit.cell import ecm`` / ``cyclerkit.cell.ecm.X`` keep working.

New code imports from the wing (``from cyclerkit.cell import CellModel,
simulate``) or from the module that defines the name: :mod:`.model`
(:class:`CellModel`), :mod:`.params_io` (``parameters.json``),
:mod:`.simulate` (current driven), :mod:`.driven` (power and voltage driven),
:mod:`.response` (impedance, step response).
"""
from .driven import PowerSimulationResult, VoltageSimulationResult, simulate_power, simulate_voltage
from .model import CellModel
from .response import impedance, step_response
from .simulate import SimulationResult, simulate
from .temperature import KELVIN_OFFSET as KELVIN
from .temperature import R_GAS_J_PER_MOL_K as R_GAS

__all__ = ["CellModel", "simulate", "simulate_power", "simulate_voltage", "impedance", "step_response",
           "SimulationResult", "PowerSimulationResult", "VoltageSimulationResult", "KELVIN", "R_GAS"]
