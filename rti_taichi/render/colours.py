"""The renderer's colours and colour ranges (NumPy only, no Taichi, no Pillow).

Phases: Okabe-Ito sky blue (light) and orange (heavy) on a neutral dark background; the
right-half field: quantised viridis bands with darker iso-lines between them.  Colour
ranges: fixed (the hydrostatic range for pressure) or per frame.

Threshold: ``FLAT_RANGE_REL = 1e-6`` of max(|value|, 1) (in the field's units): a frame
whose values are all equal gets that half-width around them, so the bands have a
non-zero range to divide.
"""
from typing import Mapping

import numpy as np

#: matplotlib's viridis sampled at 33 equally spaced points (0, 1/32, ..., 1), 0-255.
VIRIDIS_33 = np.array([
    [68, 1, 84], [71, 13, 96], [72, 24, 106], [72, 35, 116], [71, 45, 123],
    [69, 55, 129], [66, 64, 134], [62, 73, 137], [59, 82, 139], [55, 91, 141],
    [51, 99, 141], [47, 107, 142], [44, 114, 142], [41, 122, 142], [38, 130, 142],
    [35, 137, 142], [33, 145, 140], [31, 152, 139], [31, 160, 136], [34, 167, 133],
    [40, 174, 128], [50, 182, 122], [63, 188, 115], [78, 195, 107], [94, 201, 98],
    [112, 207, 87], [132, 212, 75], [152, 216, 62], [173, 220, 48], [194, 223, 35],
    [216, 226, 25], [236, 229, 27], [253, 231, 37],
], dtype=np.float64)

#: Okabe-Ito colours: index 0 = light phase (sky blue), 1 = heavy phase (orange).
PHASE_COLOURS = np.array([[86, 180, 233], [230, 159, 0]], dtype=np.uint8)
#: Empty box pixels (gaps between discs, no fluid): neutral dark grey.
BACKGROUND = np.array([38, 38, 38], dtype=np.uint8)
MARGIN = np.array([255, 255, 255], dtype=np.uint8)
TEXT = (25, 25, 25)
FRAME = (90, 90, 90)
IFACE_CORE = (255, 255, 255)
IFACE_HALO = (20, 20, 20)
ISO_DARKEN = 0.55          # iso-line colour = band colour * (1 - 0.45)

FLAT_RANGE_REL = 1e-6      # see the module docstring


def viridis_levels(n: int) -> np.ndarray:
    """``n`` viridis colours (float 0-255, shape (n, 3)) sampled at the band centres."""
    t = (np.arange(n) + 0.5) / n * 32.0
    i0 = np.clip(np.floor(t).astype(int), 0, 31)
    w = (t - i0)[:, None]
    return np.round((1.0 - w) * VIRIDIS_33[i0] + w * VIRIDIS_33[i0 + 1])


def palette() -> np.ndarray:
    """Rows 0 background, 1 light phase, 2 heavy phase, 3 interface core, 4 halo (float)."""
    return np.array([BACKGROUND, PHASE_COLOURS[0], PHASE_COLOURS[1], IFACE_CORE, IFACE_HALO],
                    dtype=np.float64)


def hydrostatic_range(rho_heavy: float, gravity: float, height: float,
                      p_top: float = 0.0) -> tuple[float, float]:
    """Fixed pressure colour range ``[p_top, p_top + rho_heavy*|g|*height]``.

    This bounds the hydrostatic pressure of any stratification of the two fluids in a
    box of the given height (the heavy fluid everywhere is the extreme case), so the
    colours mean the same thing in every frame of a movie.
    """
    p0 = float(p_top)
    return (p0, p0 + float(rho_heavy) * abs(float(gravity)) * float(height))


def value_range_for(field: str, meta: Mapping | None, height: float):
    """The fixed colour range to use for ``field``, or None for per-frame ranges.

    Pressure with ``meta['rho_heavy']`` and ``meta['gravity']``: :func:`hydrostatic_range`
    (with ``meta.get('p_top', 0)``; the solver fixes p = 0 on the top wall).  Speed and
    vorticity have no natural a-priori scale here: None.
    """
    m = meta or {}
    if field == "pressure" and m.get("rho_heavy") is not None and m.get("gravity") is not None:
        if float(m["rho_heavy"]) * abs(float(m["gravity"])) > 0:
            return hydrostatic_range(m["rho_heavy"], m["gravity"], height, m.get("p_top") or 0.0)
    return None


def chosen_range(value_range, field: str, meta: Mapping | None, height: float):
    """A renderer's colour range: ``value_range`` (lo, hi) as given (ValueError unless
    hi > lo), or when it is None the field's default, :func:`value_range_for`."""
    if value_range is None:
        return value_range_for(field, meta, height)
    lo, hi = float(value_range[0]), float(value_range[1])
    if not hi > lo:
        raise ValueError("value_range must have hi > lo")
    return (lo, hi)


def frame_range(values: np.ndarray, field: str) -> tuple[float, float]:
    """A frame's own colour range: vorticity symmetric +-max|w|, speed [0, max], else
    [min, max] (non-finite values ignored; (0, 1) if none is left)."""
    v = values[np.isfinite(values)] if values.size else values
    if v.size == 0:
        return (0.0, 1.0)
    if field == "vorticity":
        a = float(np.max(np.abs(v)))
        lo, hi = -a, a
    elif field == "speed":
        lo, hi = 0.0, float(np.max(v))
    else:
        lo, hi = float(np.min(v)), float(np.max(v))
    if not hi > lo:
        d = max(abs(hi), 1.0) * FLAT_RANGE_REL
        lo, hi = lo - d, hi + d
    return lo, hi
