"""PNG plots of a characterisation, the figures of its report (:mod:`.char_report`).

:func:`write_plots` draws them from the saved results in the output folder (so the PNGs, the
HTML and the PDF report show the same figures):

* ``ocv.png``: OCV branches, measured rests and hysteresis vs SOC;
* ``r0.png``: R0 vs SOC with standard errors, charge and discharge edges;
* ``resistance.png``: R, tau and C of each RC pair vs SOC, standard errors, at-bound marks;
* ``bandwidth.png``: measured and model bandwidth vs SOC;
* ``arrhenius.png``: ln(R / R_ref(SOC)) vs 1000/T per element with Ea +/- its standard error;
* ``spectra.png``: amplitude spectra per temperature, coloured by SOC, threshold and bandwidths;
* ``record_<T>.png``, ``pulses_<T>[_k].png``, ``validation_<T>.png``: per test.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from .pngs import png_name, write_pngs

if TYPE_CHECKING:  # pragma: no cover
    from ..characterisation.result import CharacterisationResult

__all__ = ["png_name", "write_plots", "write_pngs"]

def write_plots(result: "CharacterisationResult", out_dir: str | Path) -> list[Path]:
    """Write every plot the saved results support into *out_dir*; returns the paths.

    The plots are drawn from the files in *out_dir* (``result.write(out_dir)`` first, as the
    command does); where *out_dir* holds no results yet, *result* is written to a temporary
    folder to draw from (its data files are not kept)."""
    from .html import figure_png
    from .render import build_report
    out = Path(out_dir)
    if (out / "parameters.json").exists():
        rep, _ = build_report(out)
        return write_pngs({f.key: _try(figure_png, f) for f in rep.figures()}, out)
    with tempfile.TemporaryDirectory(prefix="cyclerkit-plots-") as tmp:
        result.write(tmp)
        rep, _ = build_report(tmp)
        return write_pngs({f.key: _try(figure_png, f) for f in rep.figures()}, out)


def _try(fn, f):
    try:
        return fn(f, dpi=110)
    except Exception as exc:  # noqa: BLE001 - a plot that cannot be drawn is skipped with a warning
        import logging
        logging.getLogger("cyclerkit").warning(f"warning: plot '{f.title}' not drawn: {exc}")
        return str(exc)
