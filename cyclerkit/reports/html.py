"""The report as one self-contained HTML file: styles inline, figures inline as PNG data URIs, no
script and no network request (a Content-Security-Policy forbids any), every string escaped by
Jinja2's autoescape (a file name or cell id holding ``<script>`` comes out as text)."""
from __future__ import annotations

import base64
from pathlib import Path

from .document import Figure, KeyValues, Notes, Paragraph, Report, Table
from .style import plt, rc, render_png

TEMPLATES = Path(__file__).resolve().parent / "templates"


def figure_png(f: Figure, dpi: int = 150) -> bytes:
    """Draw *f* at its size and return it as PNG bytes, 150 dpi (sharp on screen and in print)."""
    return draw_figure(f, dpi)[0]


def draw_figure(f: Figure, dpi: int = 150):
    """Draw *f* at its size, *dpi* dots per inch: ``(png_bytes, rgb)``, *rgb* the same pixels as an
    ``(height, width, 3)`` uint8 array.

    Drawn once and used by the HTML (the PNG) and the PDF (the pixels): a vector PDF of every
    figure cost three times the drawing time."""
    import matplotlib
    with matplotlib.rc_context(rc()):
        fig = plt().figure(figsize=f.size_in)
        try:
            f.draw(fig)
            return render_png(fig, dpi=dpi)
        finally:
            plt().close(fig)


def data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _table(t: Table) -> dict:
    text = {j for j, c in enumerate(t.columns) if any(len(str(r[j])) > 40 for r in t.rows if j < len(r))}
    return {"kind_": "table", "title": t.title, "columns": t.columns, "rows": t.rows, "row_classes": t.row_classes,
            "note": t.note, "full": _table(t.full) if t.full is not None else None, "text_cols": sorted(text)}


def _block(b, images: dict[str, bytes | str]) -> dict:
    if isinstance(b, Paragraph):
        return {"kind_": "paragraph", "text": b.text, "kind": b.kind}
    if isinstance(b, KeyValues):
        return {"kind_": "keyvalues", "entries": b.items}
    if isinstance(b, Table):
        return _table(b)
    if isinstance(b, Notes):
        return {"kind_": "notes", "entries": b.items}
    if isinstance(b, Figure):
        img = images.get(b.key, "not drawn")
        ok = isinstance(img, bytes)
        return {"kind_": "figure", "key": b.key, "title": b.title, "caption": b.caption,
                "uri": data_uri(img) if ok else "", "error": "" if ok else str(img)}
    raise TypeError(f"unknown block {type(b).__name__}")


def render_html(report: Report, images: dict[str, bytes | str], *, footer: str = "") -> str:
    """The HTML text of *report*; *images* maps each figure's key to its PNG (or to the reason it
    could not be drawn)."""
    import jinja2
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    sections = [{"id": s.id, "title": s.title, "blocks": [_block(b, images) for b in s.blocks]}
                for s in report.sections]
    view = {"title": report.title, "subtitle": report.subtitle, "key_figures": report.key_figures,
            "missing": report.missing, "sections": sections, "failed": list(report.failed)}
    return env.get_template("report.html.j2").render(report=view, footer=footer)
