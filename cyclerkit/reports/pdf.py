"""The report as a paginated A4 PDF (matplotlib's PDF backend: embedded TrueType text that
pdftotext / pypdf extract, the figures as the same 150 dpi images as the HTML's, nothing to
install beyond matplotlib).

A simple flow layout: headings, paragraphs, key-value lists, tables (split over pages, the
header repeated) and figures (each drawn into a region of the page) go down the page; an item
that does not fit starts a new page.  Page numbers and the title are in the footer.
"""
from __future__ import annotations

import re
import textwrap
from pathlib import Path

import numpy as np
from matplotlib.artist import Artist

from .document import Figure, KeyValues, Notes, Paragraph, Report, Table
from .style import plt, rc

PAGE_W, PAGE_H = 8.27, 11.69     # A4, inches
MARGIN_X, MARGIN_TOP, MARGIN_BOTTOM = 0.6, 0.6, 0.7
WIDTH = PAGE_W - 2 * MARGIN_X
PT = 1 / 72.0                    # inch per point
CHAR_W = 0.52                    # mean glyph width of DejaVu Sans, em
MONO_W = 0.602                   # glyph width of DejaVu Sans Mono, em
#: a run of text within a table row: words joined by single spaces (cells are two spaces apart)
_RUN = re.compile(r"\S+(?: \S+)*")


class _MonoRow(Artist):
    """One row of a table in the monospaced font, drawn as its runs of text at their character
    columns (*runs*: (column, text), from :func:`_runs`).

    The PDF backend lays out and embeds text glyph by glyph, blanks included; the padding of
    the columns was half the glyphs of a report's tables.  The runs are placed where the whole
    padded line would put them (a monospaced font: column x glyph width), and they are drawn
    with the renderer directly: a Text per row also measured every line before drawing it."""

    def __init__(self, x_in: float, y_in: float, runs: list[tuple[int, str]], fontsize: float, colour: str):
        super().__init__()
        from matplotlib.font_manager import FontProperties
        self._x, self._y, self._runs, self._colour = x_in, y_in, runs, colour
        self._prop = FontProperties(family="monospace", size=fontsize)
        self._advance_in = fontsize * PT * MONO_W

    def draw(self, renderer) -> None:
        dpi = self.figure.dpi
        gc = renderer.new_gc()
        gc.set_foreground(self._colour)
        for column, text in self._runs:
            renderer.draw_text(gc, (self._x + column * self._advance_in) * dpi, self._y * dpi, text, self._prop, 0.0)
        gc.restore()


class _Picture(Artist):
    """A figure's pixels (``(height, width, 3)`` uint8, first row at the top) placed in a box of
    the page (inches): one image object, no axes around it."""

    def __init__(self, rgb: np.ndarray, box_in: tuple[float, float, float, float]):
        super().__init__()
        self._pixels = np.ascontiguousarray(rgb[::-1])   # the backends take the bottom row first
        self._box = box_in

    def draw(self, renderer) -> None:
        from matplotlib.transforms import Affine2D
        dpi = self.figure.dpi
        x0, y0, w, h = (v * dpi for v in self._box)
        gc = renderer.new_gc()
        if renderer.option_scale_image():     # the PDF backend: the image is mapped onto the box
            renderer.draw_image(gc, x0, y0, self._pixels, Affine2D().scale(w, h))
        gc.restore()


class _Pages:
    def __init__(self, pdf, title: str):
        self.pdf, self.title = pdf, title
        #: digest of a figure's pixels -> its PNG (see :func:`_reuse_pngs`)
        self.encoded: dict[bytes, bytes] = {}
        self.fig = None
        self.n = 0
        self.y = 0.0

    def new(self) -> None:
        self.close()
        self.fig = plt().figure(figsize=(PAGE_W, PAGE_H))
        self.n += 1
        self.y = PAGE_H - MARGIN_TOP
        self.fig.text(MARGIN_X / PAGE_W, 0.35 / PAGE_H, self.title, fontsize=7, color="0.4")
        self.fig.text(1 - MARGIN_X / PAGE_W, 0.35 / PAGE_H, f"page {self.n}", fontsize=7, color="0.4", ha="right")

    def close(self) -> None:
        if self.fig is not None:
            self.pdf.savefig(self.fig)
            plt().close(self.fig)
            self.fig = None

    def need(self, h: float) -> None:
        if self.fig is None or self.y - h < MARGIN_BOTTOM:
            self.new()

    def text(self, s: str, fs: float = 8.5, *, weight: str = "normal", color: str = "k", x: float = 0.0,
             family: str = "sans-serif", gap: float = 0.3) -> None:
        lines = []
        per = max(20, int((WIDTH - x) / (fs * PT * (CHAR_W + (0.08 if weight == "bold" else 0.0)))))
        for para in str(s).splitlines() or [""]:
            lines += textwrap.wrap(para, per) or [""]
        lh = fs * PT * 1.35
        for ln in lines:
            self.need(lh)
            self.fig.text((MARGIN_X + x) / PAGE_W, (self.y - fs * PT) / PAGE_H, ln, fontsize=fs, weight=weight,
                          color=color, family=family)
            self.y -= lh
        self.y -= gap * fs * PT

    def table(self, t: Table) -> None:
        """A table in a monospaced font, one text per row (matplotlib lays out each text
        separately, and a text per cell made the PDF of a report most of its time)."""
        cols = len(t.columns)
        if not cols:
            return
        width = [max([len(str(c)) for c in [t.columns[j]] + [r[j] if j < len(r) else "" for r in t.rows]] + [2])
                 for j in range(cols)]
        width = [min(w, 30) for w in width]   # longer cells are cut (…); the HTML has them whole
        total = sum(width) + 2 * (cols - 1)
        fs = max(4.2, min(7.5, WIDTH / (total * MONO_W * PT)))
        lh = fs * PT * 1.45
        if t.title:
            self.text(t.title, 8.5, weight="bold", gap=0.2)

        def cell(s: str, j: int) -> str:
            s = str(s) if j < cols else ""
            s = s if len(s) <= width[j] else s[:width[j] - 1] + "…"
            return s.ljust(width[j]) if j == 0 or not _numeric(s) else s.rjust(width[j])

        def row(cells, colour="k"):
            self.need(lh)
            line = "  ".join(cell(cells[j] if j < len(cells) else "", j) for j in range(cols))
            runs = _runs(line)
            self.fig.add_artist(_MonoRow(MARGIN_X, self.y - fs * PT, runs, fs, colour))
            self.y -= lh

        row(t.columns, colour="#0b3d6b")
        for k, r in enumerate(t.rows):
            if self.y - lh < MARGIN_BOTTOM:
                self.new()
                row(t.columns, colour="#0b3d6b")
            cls = t.row_classes[k] if k < len(t.row_classes) else ""
            row(r, colour="#B00000" if cls == "flagged" else "0.45" if cls == "extrapolated" else "k")
        if t.note:
            self.text(t.note, 7, color="0.35", gap=0.6)
        else:
            self.y -= 0.1

    def figure(self, f: Figure, image: bytes | str, rgb: np.ndarray | None = None) -> None:
        w, h = f.size_in
        if isinstance(image, bytes) and rgb is None:
            import io

            from PIL import Image
            with Image.open(io.BytesIO(image)) as im:
                rgb = np.asarray(im.convert("RGB"))    # no alpha: one image stream, not two
        if not isinstance(image, bytes):
            rgb = None
        if rgb is not None:
            h = w * rgb.shape[0] / rgb.shape[1]   # the drawn aspect
        scale = min(1.0, WIDTH / w, (PAGE_H - MARGIN_TOP - MARGIN_BOTTOM - 0.6) / h)
        w, h = w * scale, h * scale
        self.need(h + 0.45)
        self.text(f.title, 9, weight="bold", gap=0.1)
        if rgb is not None:
            x0 = MARGIN_X + (WIDTH - w) / 2
            self.fig.add_artist(_Picture(rgb, (x0, self.y - h, w, h)))
            if isinstance(image, bytes):
                self.encoded[_digest(np.ascontiguousarray(rgb).tobytes())] = image
            self.y -= h + 0.05
        else:
            self.text(f"This figure could not be drawn: {image}", 8, color="#B00000", gap=0.5)
        if f.caption:
            self.text(f.caption, 7, color="0.3", gap=0.8)


def _digest(data: bytes) -> bytes:
    import hashlib
    return hashlib.blake2b(data, digest_size=16).digest()


def _png_rgb_stream(png: bytes) -> bytes | None:
    """The compressed image data (the IDAT chunks, zlib with PNG row filters) of an 8-bit RGB,
    non-interlaced PNG; None for any other PNG."""
    import struct
    import zlib
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    pos, data, ok = 8, [], False
    while pos + 8 <= len(png):
        length, kind = struct.unpack(">I4s", png[pos:pos + 8])
        body = png[pos + 8:pos + 8 + length]
        if len(body) != length or struct.unpack(">I", png[pos + 8 + length:pos + 12 + length] or b"\0" * 4)[0] != \
                zlib.crc32(kind + body):
            return None
        if kind == b"IHDR":
            ok = body[8:10] == b"\x08\x02" and body[12] == 0    # depth 8, RGB; not interlaced
        elif kind == b"IDAT":
            data.append(body)
        elif kind == b"IEND":
            break
        pos += 12 + length
    return b"".join(data) if ok and data else None


def _reuse_pngs(pdf, encoded: dict[bytes, bytes]) -> None:
    """Let *pdf* (a PdfPages) take each figure's image data from the figure's PNG instead of
    compressing the same pixels again: a PDF image with PNG predictors holds exactly a PNG's
    IDAT stream, and the PNG is already made for the HTML (re-compressing the figures was a
    sixth of the PDF's time).

    It replaces, on this PdfPages' file object only, matplotlib's ``_writePng(img) -> (data,
    bit_depth, palette)`` (matplotlib 3.x); for an image that is not one of *encoded*, or if
    that method is not there, matplotlib does what it always does."""
    ensure = getattr(pdf, "_ensure_file", None)      # the file is made at the first page
    file = ensure() if callable(ensure) else getattr(pdf, "_file", None)
    original = getattr(file, "_writePng", None)
    if original is None:
        return

    def write_png(img):
        if getattr(img, "mode", None) == "RGB" and encoded:
            png = encoded.get(_digest(img.tobytes()))
            stream = _png_rgb_stream(png) if png is not None else None
            if stream is not None:
                return stream, 8, None
        return original(img)

    file._writePng = write_png


def _runs(line: str, gap: int = 8) -> list[tuple[int, str]]:
    """(column, text) of the runs of *line*, blanks shorter than *gap* kept inside a run (a
    text drawn costs the PDF backend about as much as eight glyphs)."""
    out: list[tuple[int, str]] = []
    for m in _RUN.finditer(line):
        if out and m.start() - (out[-1][0] + len(out[-1][1])) < gap:
            out[-1] = (out[-1][0], line[out[-1][0]:m.end()])
        else:
            out.append((m.start(), m.group()))
    return out


def _numeric(s: str) -> bool:
    return bool(s) and (s[0].isdigit() or s[0] in "-−+.–") and not any(c.isalpha() for c in s.replace("e", ""))


def write_pdf(report: Report, path: Path, images: dict[str, bytes | str],
              pixels: dict[str, np.ndarray] | None = None) -> Path:
    """Write *report* as an A4 PDF to *path* (a temporary name of the caller's atomic write);
    *images* maps each figure's key to its PNG (or to why it could not be drawn), *pixels*
    (optional) to the same image as a uint8 RGB array (else the PNG is decoded)."""
    import matplotlib
    from matplotlib.backends.backend_pdf import PdfPages
    with matplotlib.rc_context(rc()), PdfPages(path, metadata={"Title": report.title, "Creator": "cyclerkit",
                                                                "CreationDate": None}) as pdf:
        pg = _Pages(pdf, report.title)
        _reuse_pngs(pdf, pg.encoded)
        pg.new()
        pg.text(report.title, 16, weight="bold", gap=0.2)
        if report.subtitle:
            pg.text(report.subtitle, 9, color="0.3", gap=0.8)
        if report.key_figures:
            pg.table(Table(["key figure", "value"], [[k, v] for k, v in report.key_figures]))
        if report.missing:
            pg.text("Missing or unreadable in the results folder (the report shows the rest):", 9,
                    weight="bold", color="#B00000", gap=0.2)
            pg.table(Table(["file", "would give", "why"], [list(m) for m in report.missing]))
        for sec in report.sections:
            # keep a heading with the start of its section (no heading alone at a page's foot)
            first = sec.blocks[0] if sec.blocks else None
            pg.need(min(WIDTH / first.size_in[0], 1.0) * first.size_in[1] + 0.95 if isinstance(first, Figure) else 1.3)
            pg.text(sec.title, 12, weight="bold", gap=0.4)
            for b in sec.blocks:
                if isinstance(b, Paragraph):
                    pg.text(b.text, 8, color={"warning": "#B00000", "muted": "0.35"}.get(b.kind, "k"), gap=0.7)
                elif isinstance(b, KeyValues):
                    pg.table(Table(["", ""], [[k, v] for k, v in b.items]))
                elif isinstance(b, Table):
                    pg.table(b)
                elif isinstance(b, Figure):
                    pg.figure(b, images.get(b.key, "not drawn"), (pixels or {}).get(b.key))
                elif isinstance(b, Notes):
                    for head, meaning, todo in b.items:
                        pg.text("• " + head, 8, weight="bold", gap=0.1)
                        if meaning:
                            pg.text(meaning, 7.5, x=0.15, gap=0.1)
                        if todo:
                            pg.text("What to do: " + todo, 7.5, x=0.15, color="0.25", gap=0.6)
        if report.failed:
            pg.text("Figures that could not be drawn", 11, weight="bold", gap=0.3)
            pg.table(Table(["figure", "reason"], [list(f) for f in report.failed]))
        pg.close()
    return path
