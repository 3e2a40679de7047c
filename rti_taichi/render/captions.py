"""The renderer's captions and layout: the margin's text, legend, colour bar, scale bar.

Drawn with Pillow on the NumPy image after the Taichi kernels: the static part (frame,
half labels, case lines, phase legend, colour bar, length scale) once per renderer, the
dynamic part (t* and the colour-bar tick labels) on a crop of the panel every frame.
:class:`CaptionsMixin` holds the drawing methods of :class:`~.renderer.Renderer`.

Thresholds (formatting, relative):

* ``NICE_SLACK = 1e-12`` of the limit: a scale bar's 1-2-5 length computed in floating
  point may exceed an exactly representable limit by a rounding error and still fit.
* ``TICK_ZERO = 1e-12`` of the largest tick's mantissa: a tick that is zero up to the
  rounding of ``lo + (hi - lo) k / n`` is labelled "0", not "1e-17".
* ``SCI_ABOVE = 1e4``, ``SCI_BELOW = 1e-2`` (field units): outside [1e-2, 1e4) the ticks
  share a power of ten, so that the labels stay short on a narrow bar.
"""
import math
from typing import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .colours import FRAME, ISO_DARKEN, MARGIN, PHASE_COLOURS, TEXT

NICE_SLACK = 1e-12
TICK_ZERO = 1e-12
SCI_ABOVE = 1e4
SCI_BELOW = 1e-2

FIELD_LABELS = {
    # (unicode label, ascii fallback)
    "pressure": ("pressure p", "pressure p"),
    "speed": ("speed |u|", "speed |u|"),
    "vorticity": ("vorticity \u03c9", "vorticity w"),
}


def nice_length(limit: float) -> float:
    """Largest 1, 2 or 5 x 10^k not above ``limit``."""
    if limit <= 0:
        return 0.0
    k = math.floor(math.log10(limit))
    best = 10.0 ** k
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0 ** k <= limit * (1 + NICE_SLACK):
            best = m * 10.0 ** k
    return best


def fmt_length(v: float) -> str:
    if v >= 1:
        return f"{v:g} m"
    if v >= 0.01:
        return f"{v * 100:g} cm"
    return f"{v * 1000:g} mm"


_SUPERSCRIPT = str.maketrans(
    "-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079")


def tick_labels(values: Sequence[float], unicode: bool = True) -> tuple[list[str], str]:
    """Labels for colour-bar ticks and a common multiplier ('' or e.g. '\u00d710\u2074').

    Values of magnitude >= 1e4 or < 1e-2 are shown as mantissas of a shared power of ten,
    so the labels stay short (the bar is narrow)."""
    vals = [float(v) for v in values]
    top = max((abs(v) for v in vals), default=0.0)
    e = 0
    if top > 0 and (top >= SCI_ABOVE or top < SCI_BELOW):
        e = int(math.floor(math.log10(top)))
    out = []
    for v in vals:
        m = v / 10.0 ** e
        if abs(m) < TICK_ZERO * max(top / 10.0 ** e, 1e-300):
            t = "0"
        elif abs(m) >= 1000:
            t = f"{m:.0f}"
        else:
            t = f"{m:.3g}"
        out.append(t.replace("-", "\u2212") if unicode else t)
    if e == 0:
        return out, ""
    mult = ("\u00d710" + str(e).translate(_SUPERSCRIPT)) if unicode else f"x 1e{e}"
    return out, mult


def load_font(size: int):
    """(font, unicode_ok).  DejaVu Sans if the system has it, else Pillow's default."""
    for name in ("DejaVuSans.ttf", "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"):
        try:
            return ImageFont.truetype(name, size), True
        except OSError:
            pass
    try:
        return ImageFont.load_default(size=size), False   # Pillow >= 10.1 (FreeType)
    except TypeError:
        return ImageFont.load_default(), False            # old bitmap font


class CaptionsMixin:
    """The margin's drawing, for :class:`~.renderer.Renderer` (which sets the layout:
    ``box_origin``, ``box_shape``, ``font_px``, ``_panel_x``, ``_panel_w``, the fonts, ``lut``,
    ``n_levels``, ``meta``, ``right_field``, ``line_px``, ``width``, ``_scale_x``)."""

    def _set_style(self, right_field: str, meta, n_levels: int, draw_isolines: bool,
                   draw_interface: bool, disc_aa: float) -> None:
        """What both renderers take alike: the field shown, the case's numbers for the
        caption, the colour bands, the iso-lines, the interface line, the discs' edge."""
        self.right_field = right_field
        self.meta = dict(meta or {})
        self.n_levels = int(n_levels)
        self.draw_isolines = bool(draw_isolines)
        self.draw_interface = bool(draw_interface)
        self.disc_aa = float(disc_aa)

    def _load_fonts(self) -> None:
        """The caption's fonts at the layout's ``font_px``: text, t* (1.35x), small."""
        fs = self.font_px
        self._font, self._unicode = load_font(fs)
        self._font_big, _ = load_font(int(round(fs * 1.35)))
        self._font_small, _ = load_font(max(9, int(round(fs * 0.85))))

    # ---------------------------------------------------------------- labels
    def _label(self, key: str) -> str:
        uni, asc = FIELD_LABELS[key]
        s = uni if self._unicode else asc
        unit = self.meta.get("unit")
        return f"{s} [{unit}]" if unit else s

    def _case_lines(self) -> list[str]:
        m = self.meta
        u = self._unicode
        out = []
        if m.get("title"):
            out.append(str(m["title"]))
        if m.get("density_ratio") is not None:
            out.append(("\u03c1\u2082/\u03c1\u2081" if u else "rho2/rho1")
                       + f" = {float(m['density_ratio']):g}")
        if m.get("reynolds") is not None:
            out.append(f"Re = {float(m['reynolds']):g}")
        if m.get("bond") is not None:
            out.append(f"Bo = {float(m['bond']):g}")
        return out

    # ---------------------------------------------------------------- static canvas
    def _colourbar_geometry(self):
        r0, _ = self.box_origin
        bh, _ = self.box_shape
        fs = self.font_px
        x0 = self._panel_x + int(round(0.3 * fs))
        wbar = max(8, int(round(1.1 * fs)))
        y_top = r0 + int(round(0.40 * bh))
        y_bot = r0 + int(round(0.86 * bh))
        return x0, wbar, y_top, y_bot

    def _make_base(self) -> np.ndarray:
        H, Wimg, _ = self.image_shape
        base = np.empty(self.image_shape, np.uint8)
        base[:] = MARGIN
        im = Image.fromarray(base)
        dr = ImageDraw.Draw(im)
        r0, c0 = self.box_origin
        bh, bw = self.box_shape
        fs = self.font_px
        lw = max(1, int(round(self.line_px)))
        # frame around the box (outside it)
        dr.rectangle([c0 - lw, r0 - lw, c0 + bw - 1 + lw, r0 + bh - 1 + lw],
                     outline=FRAME, width=lw)
        # half labels above the box
        for text, xc in (("phases", c0 + bw * 0.25),
                         (FIELD_LABELS[self.right_field][0 if self._unicode else 1],
                          c0 + bw * 0.75)):
            dr.text((xc, r0 - lw - 0.35 * fs), text, fill=TEXT, font=self._font_small,
                    anchor="ms")
        self._draw_side_panel(dr)
        return np.asarray(im, dtype=np.uint8).copy()

    def _draw_side_panel(self, dr) -> None:
        """The static part of the side panel (case lines, phase legend, colour bar,
        length scale), shared by the 2-D and the 3-D frames."""
        r0, _ = self.box_origin
        bh, _ = self.box_shape
        fs = self.font_px
        # panel: case lines under the (dynamic) time line
        px = self._panel_x + int(round(0.3 * fs))
        y = r0 + int(round(2.0 * fs))
        for line in self._case_lines():
            dr.text((px, y), line, fill=TEXT, font=self._font, anchor="lt")
            y += int(round(1.35 * fs))
        # phase legend
        y += int(round(0.5 * fs))
        sq = int(round(0.9 * fs))
        names = (("light", "heavy") if not self.meta.get("density_ratio")
                 else ("light (\u03c1\u2081)" if self._unicode else "light (rho1)",
                       "heavy (\u03c1\u2082)" if self._unicode else "heavy (rho2)"))
        for k in range(2):
            dr.rectangle([px, y, px + sq - 1, y + sq - 1],
                         fill=tuple(int(v) for v in PHASE_COLOURS[k]))
            dr.text((px + sq + int(0.5 * fs), y + sq // 2), names[k], fill=TEXT,
                    font=self._font_small, anchor="lm")
            y += int(round(1.3 * fs))
        # colour bar: bands (lowest value at the bottom) with dark separators
        x0, wbar, y_top, y_bot = self._colourbar_geometry()
        dr.text((x0, y_top - int(0.6 * fs)), self._label(self.right_field), fill=TEXT,
                font=self._font_small, anchor="ls")
        n = self.n_levels
        edges = np.round(np.linspace(y_bot, y_top, n + 1)).astype(int)
        for k in range(n):
            dr.rectangle([x0, edges[k + 1], x0 + wbar - 1, edges[k]],
                         fill=tuple(int(v) for v in self.lut[k]))
        for k in range(1, n):
            dark = tuple(int(v * ISO_DARKEN) for v in self.lut[k])
            dr.line([x0, edges[k], x0 + wbar - 1, edges[k]], fill=dark, width=1)
        dr.rectangle([x0 - 1, y_top - 1, x0 + wbar, y_bot + 1], outline=FRAME, width=1)
        self._cb_edges = edges
        # length scale bar at the bottom of the panel
        L = nice_length(0.3 * self.width)
        Lpx = int(round(L * self._scale_x))
        yb = r0 + bh - int(round(0.6 * fs))
        th = max(2, int(round(0.3 * fs)))
        dr.rectangle([px, yb - th, px + Lpx - 1, yb - 1], fill=TEXT)
        for xe in (px, px + Lpx - 1):
            dr.line([xe, yb - th - int(0.35 * fs), xe, yb - 1], fill=TEXT, width=1)
        dr.text((px + Lpx / 2, yb - th - int(0.5 * fs)), fmt_length(L), fill=TEXT,
                font=self._font_small, anchor="ms")

    def _draw_dynamic(self, canvas: np.ndarray, t_star: float, lo: float, hi: float):
        """t* line and colour-bar tick labels (on a crop of the panel only)."""
        r0, _ = self.box_origin
        bh, _ = self.box_shape
        fs = self.font_px
        x0p = self._panel_x
        crop = canvas[r0:r0 + bh, x0p:x0p + self._panel_w]
        im = Image.fromarray(crop)
        dr = ImageDraw.Draw(im)
        dr.text((int(round(0.3 * fs)), 0), f"t* = {t_star:.2f}", fill=TEXT,
                font=self._font_big, anchor="lt")
        x0, wbar, y_top, y_bot = self._colourbar_geometry()
        n = self.n_levels
        ticks = sorted(set([0, n // 4, n // 2, (3 * n) // 4, n]))
        labels, mult = tick_labels([lo + (hi - lo) * k / n for k in ticks], self._unicode)
        xl = x0 - x0p + wbar
        for k, text in zip(ticks, labels):
            yk = self._cb_edges[k] - r0
            dr.line([xl, yk, xl + int(0.3 * fs), yk], fill=TEXT, width=1)
            dr.text((xl + int(0.45 * fs), yk), text, fill=TEXT,
                    font=self._font_small, anchor="lm")
        if mult:
            dr.text((xl + int(0.45 * fs), y_bot - r0 + int(1.0 * fs)), mult, fill=TEXT,
                    font=self._font_small, anchor="lm")
        crop[...] = np.asarray(im)
