"""Make ``report.html`` / ``report.pdf`` from a results folder (see :func:`render_report`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

from .._progress import ProgressCallback, report as _report_progress
from ..errors import DataError, UsageError

#: Output formats, in the order they are written.
FORMATS = ("html", "pdf")


def parse_formats(text: str | Iterable[str] | None) -> tuple[str, ...]:
    """``"html,pdf"`` -> ``("html", "pdf")``; :class:`UsageError` naming an unknown format."""
    if text is None:
        return FORMATS
    parts = [p.strip().lower() for p in (text.split(",") if isinstance(text, str) else text) if p.strip()]
    bad = [p for p in parts if p not in FORMATS]
    if bad or not parts:
        raise UsageError(f"--report: {', '.join(bad) or repr(text)} is not a report format; "
                         f"give html, pdf or html,pdf")
    return tuple(f for f in FORMATS if f in parts)


def build_report(folder: str | Path, *, name: str | None = None):
    """The :class:`.document.Report` of *folder* and the :class:`.load.Results` it was made from.

    *name* is the folder name shown in the report (default: *folder*'s own).
    Raises :class:`DataError` when the folder holds no cyclerkit result at all."""
    from .. import __version__
    from . import char_report, vehicle_report
    from .document import Report
    from .load import load_results
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: no such folder (give the output folder of characterise, simulate or procedure)")
    res = load_results(folder)
    shown = name or folder.name
    if not res.is_characterisation and not res.is_vehicle:
        raise DataError(
            f"{folder}: no cyclerkit results to report (expected parameters.json or table_<T>.csv from "
            "'cyclerkit characterise', stats.json or profile.parquet from 'cyclerkit simulate', procedure.json "
            "from 'cyclerkit procedure')" + (f"; unreadable: {', '.join(m[0] for m in res.missing)}"
                                             if res.missing else ""))
    sections, keys, titles = [], [], []
    if res.is_characterisation:
        ids = [t.get("sources", [{}])[0].get("cell_id") for t in (res.context or {}).get("tests", [])
               if t.get("sources")]
        ids = [str(i) for i in ids if i]
        files = (res.params or {}).get("source_files") or []
        what = ids[0] if ids else (Path(str(files[0])).stem if files else shown)
        titles.append(f"Cell characterisation: {what}")
        keys += char_report.key_figures(res)
        sections += char_report.build(res)
    if res.is_vehicle:
        s = res.stats or {}
        veh = (s.get("vehicle") or {}).get("name") or res.profile_meta.get("vehicle") or \
            ((res.procedure or {}).get("source") or {}).get("vehicle") or "vehicle"
        cyc = (s.get("cycle") or {}).get("name") or res.profile_meta.get("cycle") or \
            ((res.procedure or {}).get("source") or {}).get("cycle") or "cycle"
        titles.append(f"Vehicle cycle: {veh} on {cyc}" if res.stats or res.profile is not None or res.procedure
                      else "Cycler schedules")
        keys += vehicle_report.key_figures(res)
        sections += vehicle_report.build(res)
    rep = Report(title=" · ".join(titles), key_figures=keys, sections=sections, missing=list(res.missing),
                 subtitle=f"Results folder '{shown}', rendered by cyclerkit {__version__} from the saved files. "
                          "Current > 0 charges the cell.")
    return rep, res


@dataclass
class Rendered:
    """What :func:`render_report` wrote and what the report could not show."""

    paths: list[Path]
    missing: list[tuple[str, str, str]] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    #: processes that drew the figures (2: with a forked helper, :mod:`.pool`)
    workers: int = 1


def render_report(folder: str | Path, out_dir: str | Path | None = None, *,
                  formats: Sequence[str] = FORMATS, name: str | None = None, plots: bool = False,
                  progress: ProgressCallback | None = None, workers: int | None = None) -> Rendered:
    """Write ``report.html`` and/or ``report.pdf`` for the results in *folder* into *out_dir*
    (default *folder*), each atomically; returns the paths.

    Parameters
    ----------
    folder : path
        Output folder of ``characterise``, ``simulate`` / ``procedure`` (or several of them).
    out_dir : path, optional
        Where to write (default: *folder*).
    formats : sequence of {"html", "pdf"}
    name : str, optional
        Folder name shown in the report (a command rendering inside its temporary folder gives the
        final one, so the report is the same as one made later by ``cyclerkit report``).
    plots : bool
        Also write each figure as a PNG file (:func:`.pngs.png_name`).
    progress : callable, optional
        ``progress(label, done, total)`` after each figure and each file.
    workers : int, optional
        Processes drawing the figures: 1 = this one only; default 2 where a forked helper can
        draw next to it (:func:`.pool.default_workers`).  The documents are the same either way.
    """
    from .._io import atomic_path, write_text_atomic
    from .html import render_html
    from .pdf import write_pdf
    from .pool import draw_all
    formats = parse_formats(formats)
    rep, _ = build_report(folder, name=name)
    out = Path(out_dir) if out_dir is not None else Path(folder)
    n_fig = len(rep.figures())
    total = n_fig + len(formats)
    done = [0]

    def step(label: str) -> None:
        done[0] += 1
        _report_progress(progress, label, min(done[0], total), total)

    failed: list[tuple[str, str]] = []
    seen: set[str] = set()

    def fail(title: str, why: str) -> None:
        if title not in seen:
            seen.add(title)
            failed.append((title, why))
            import logging
            logging.getLogger("cyclerkit").warning(f"warning: report: figure '{title}' not drawn: {why}")

    figures = rep.figures()
    drawn: dict[int, tuple] = {}

    def arrived(i: int, result: tuple) -> None:
        drawn[i] = result
        step(figures[i].title)

    # the helper sends the PNG only (the PDF decodes it): pixels are ten times its size
    used = draw_all(figures, _draw, arrived, workers=workers, cost=lambda f: f.size_in[0] * f.size_in[1],
             pack=lambda r: (r[0], None))
    images: dict[str, bytes | str] = {}
    pixels: dict = {}      # key -> the PNG's pixels (uint8 RGB) for the PDF, where at hand
    for i, f in enumerate(figures):    # in the report's order, whichever process drew them
        images[f.key], rgb = drawn[i]
        if isinstance(images[f.key], str):
            fail(f.title, images[f.key])
        elif rgb is not None:
            pixels[f.key] = rgb
    rep.failed = failed
    written = []
    if "html" in formats:
        written.append(write_text_atomic(out / "report.html", render_html(rep, images, footer=_footer())))
        step("report.html")
    if "pdf" in formats:
        with atomic_path(out / "report.pdf") as tmp:
            write_pdf(rep, tmp, images, pixels)
        written.append(out / "report.pdf")
        step("report.pdf")
    if plots:
        from .pngs import write_pngs
        written += write_pngs(images, out)
    return Rendered(written, list(rep.missing), list(failed), used)


def _draw(f) -> tuple:
    """``(png, pixels)`` of figure *f*, or ``(why it could not be drawn, None)``."""
    from .html import draw_figure
    try:
        return draw_figure(f)
    except Exception as exc:  # noqa: BLE001 - one bad figure never stops the document
        return f"{type(exc).__name__}: {exc}", None


def _footer() -> str:
    from .. import __version__
    return (f"cyclerkit {__version__}. Figures: hollow markers = extrapolated rows, red x = a fit parameter at a "
            "bound, error bars = standard errors. Sign: current > 0 charges the cell.")
