"""Characterisation: from a canonical record to the fitted cell (METHOD.md §3-4).

Per test (one temperature): :mod:`.inputs` (read, group, concatenate),
:mod:`.segment` (steps), :mod:`.soc` (capacity, SOC), :mod:`.ends` (SOC anchored
at the voltage limits), :mod:`.ocv` (OCV-SOC per branch), :mod:`.resistance`
(R0 at current edges), :mod:`.rc_fit` (lmfit RC fits: :mod:`.rc_relaxation`,
:mod:`.rc_pulse_rest`, :mod:`.rc_windows`, :mod:`.rc_result`), :mod:`.arx`
(ARX / least squares), :mod:`.spectrum` (step-response spectra, bandwidth),
:mod:`.table` on the SOC grid of :mod:`.grid` (with :mod:`.pseudo_ocv` at the ends).
Across temperatures: :mod:`.temperatures` (:mod:`.arrhenius` Ea, :mod:`.thermal`
CT / RT), then :mod:`.validation`.  :mod:`.pipeline` runs them all:
:func:`characterise` returns a :class:`CharacterisationResult` (:mod:`.result`),
written by :mod:`.outputs`.
"""
from __future__ import annotations

import importlib
from typing import Any

#: public name -> module; imported on first use, so that a light analysis
#: (:func:`.cycles.cycles`) does not pay for lmfit and scipy
_PUBLIC = {
    "characterise": ".pipeline",
    "CharacterisationResult": ".result",
    "parameters_dict": ".result",
    "TestAnalysis": ".analysis",
    "RelaxationFit": ".rc_result",
    "RCFit": ".rc_result",
}

__all__ = list(_PUBLIC)


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
