"""map.png and compare.png: maps a reader understands without the code (Pillow).

A figure is one or more map panels side by side and a column with the legend, a scale bar
and a north arrow. Each panel is drawn in the *scenario's* frame (x right, y up, as the
scenario file sketches it), not the map's own (the robot's start frame): the map raster is
resampled through the robot's true start pose (``frame``), and the estimated path goes the
same way, so localization drift shows as the red path leaving the green one. The extent is
the scenario's (its walls and true stops plus a margin), so maps of two methods or two runs
of one scenario line up. Axes are in metres.

Colours: unknown grey, free white, wall (occupied) black; a grid map shades each known cell
by its occupancy probability (white free .. black occupied). True walls thin blue; true path
green with a dot at each stop; estimated path red with the robot at each stop as a dot and a
tick along its estimated heading; the first stop ringed.

Why Pillow, not matplotlib: Pillow is already a dependency (the map raster), draws every
element here (text with its built-in scalable font, lines, polygons) and imports in a few
milliseconds; matplotlib would add about 40 MB of packages to install and a few hundred
milliseconds to every process that draws, for no element this figure needs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mapper.mapping import Canvas, Pose, unit

if TYPE_CHECKING:  # Pillow is imported where a PNG is drawn: start-up of other commands stays short
    from PIL import Image, ImageDraw, ImageFont

UNKNOWN = 150
TRUE_PATH = (0, 150, 0)
EST_PATH = (210, 0, 0)
TRUTH_WALL = (60, 110, 255)
INK = (0, 0, 0)
PAPER = (255, 255, 255)
AXIS_GREY = (110, 110, 110)

TITLE_PX, LABEL_PX, SMALL_PX = 20, 15, 13
MARGIN_L, MARGIN_R, MARGIN_T, MARGIN_B, GAP = 62, 20, 74, 56, 30
LEGEND_W = 250


def map_image(occupied: np.ndarray, free: np.ndarray, probability: np.ndarray | None = None) -> np.ndarray:
    """Greyscale image (uint8) of a map, in the canvas's row/col order."""
    img = np.full(occupied.shape, UNKNOWN, dtype=np.uint8)
    if probability is not None:
        known = (probability < 0.49) | (probability > 0.51)
        img[known] = np.clip(255.0 * (1.0 - probability[known]), 0, 255).astype(np.uint8)
    else:
        img[free] = 255
    img[occupied] = 0
    return img


@dataclass(frozen=True)
class Panel:
    """One map: its raster (`map_image`, map frame), its title and the estimated poses (map frame)."""

    grey: np.ndarray
    title: str
    est_poses: Sequence[Pose]
    shaded: bool = False  # a grid map: grey levels are probabilities


@dataclass(frozen=True)
class View:
    """What every panel of a figure shares. ``frame``: the robot's true start pose in the
    scenario (x cm, y cm, heading deg), which maps the map frame into the scenario's;
    ``truth_walls`` (N x 4) and ``true_poses`` in the map frame; ``north_deg``: the scenario
    direction magnetic north points to (CCW from +x)."""

    canvas: Canvas
    frame: tuple[float, float, float]
    title: str
    truth_walls: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    true_poses: Sequence[Pose] = ()
    north_deg: float | None = None
    margin_cm: float = 40.0
    target_px: int = 820  # the longer side of a panel's map area


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # a Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def to_scenario(frame: Sequence[float], x, y):
    """Map-frame points into the scenario frame (the inverse of evaluation.world_to_map)."""
    x0, y0, th0 = (float(v) for v in frame)
    c, s = unit(th0)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    return x0 + c * x - s * y, y0 + s * x + c * y


def to_map(frame: Sequence[float], x, y):
    x0, y0, th0 = (float(v) for v in frame)
    c, s = unit(th0)
    dx, dy = np.asarray(x, dtype=float) - x0, np.asarray(y, dtype=float) - y0
    return c * dx + s * dy, -s * dx + c * dy


def extent(view: View) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) in scenario cm: the true walls and stops plus the margin."""
    walls = np.asarray(view.truth_walls, dtype=float).reshape(-1, 4)
    xs = [walls[:, 0], walls[:, 2], np.array([p.x_cm for p in view.true_poses])]
    ys = [walls[:, 1], walls[:, 3], np.array([p.y_cm for p in view.true_poses])]
    mx, my = np.concatenate(xs), np.concatenate(ys)
    if mx.size == 0:
        mx, my = np.zeros(1), np.zeros(1)
    sx, sy = to_scenario(view.frame, mx, my)
    m = view.margin_cm
    return float(sx.min()) - m, float(sx.max()) + m, float(sy.min()) - m, float(sy.max()) + m


def _resample(grey: np.ndarray, canvas: Canvas, frame, box, scale: float, size: tuple[int, int]) -> Image.Image:
    """The map raster seen in the scenario frame: each output pixel looks up the map cell under
    its centre (nearest), unknown outside the canvas."""
    from PIL import Image

    return Image.fromarray(resample_grey(grey, canvas, frame, box, scale, size)).convert("RGB")


def resample_grey(grey: np.ndarray, canvas: Canvas, frame, box, scale: float, size: tuple[int, int]) -> np.ndarray:
    """`_resample`'s raster (h x w uint8). The pixel centres go through `to_map` as a (1, w) row
    of x and an (h, 1) column of y (broadcast: each pixel's map coordinates are the same floats
    as from the whole meshgrid, with no meshgrid made), their cells are `Canvas.cell_of`'s, read
    by `Canvas.read` (``UNKNOWN`` off the canvas) instead of through a mask (issue 14). A
    frame turned by whole quarter turns (the embedded scenarios' starts) has separable cells."""
    w, h = size
    xmin, _, _, ymax = box
    xs = xmin + (np.arange(w) + 0.5) / scale
    ys = ymax - (np.arange(h) + 0.5) / scale
    x, y = xs[None, :], ys[:, None]
    c, s = unit(float(frame[2]))
    if (c == 0.0 or s == 0.0) and np.isfinite([*xs, *ys, float(frame[0]), float(frame[1])]).all():
        # a quarter-turn frame (unit's cos or sin exactly 0): each map coordinate is a term
        # times 0 (a zero, whatever its sign, in the same cell) plus one depending on the
        # column or the row alone, so the cells come from a row of x and a column of y
        mx = to_map(frame, x, y[:1])[0] if s == 0.0 else to_map(frame, x[:, :1], y)[0]
        my = to_map(frame, x[:, :1], y)[1] if s == 0.0 else to_map(frame, x, y[:1])[1]
        row, col = canvas.cell_of(mx, my)
    else:
        row, col = canvas.cell_of(*to_map(frame, x, y))
    return canvas.read(grey, row, col, UNKNOWN)  # (h, w): the indices broadcast


def _nice_step(span_cm: float, scale: float) -> float:
    """A tick step in cm (0.25, 0.5, 1, 2, 5 m ...) that leaves at least ~70 px between ticks."""
    for step in (25.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0):
        if step * scale >= 70:
            return step
    return 10_000.0


def _metres(cm: float) -> str:
    m = cm / 100.0
    return f"{m:g}" if abs(m - round(m, 2)) < 1e-9 else f"{m:.2f}"


def render_figure(path: str | Path, panels: Sequence[Panel], view: View) -> tuple[int, int]:
    """Write the figure (panels side by side, then the legend column); returns its size."""
    from PIL import Image, ImageDraw

    box = extent(view)
    xmin, xmax, ymin, ymax = box
    scale = view.target_px / max(xmax - xmin, ymax - ymin)  # px per cm
    pw, ph = max(1, round((xmax - xmin) * scale)), max(1, round((ymax - ymin) * scale))
    width = MARGIN_L + len(panels) * pw + (len(panels) - 1) * (GAP + MARGIN_L) + MARGIN_R + LEGEND_W
    height = MARGIN_T + ph + MARGIN_B
    img = Image.new("RGB", (width, height), PAPER)
    draw = ImageDraw.Draw(img)
    title_f, label_f, small_f = _font(TITLE_PX), _font(LABEL_PX), _font(SMALL_PX)
    draw.text((MARGIN_L, 8), view.title, fill=INK, font=title_f)

    for k, panel in enumerate(panels):
        left = MARGIN_L + k * (pw + GAP + MARGIN_L)
        top = MARGIN_T
        img.paste(_resample(panel.grey, view.canvas, view.frame, box, scale, (pw, ph)), (left, top))

        def px(x_map: float, y_map: float, left: int = left, top: int = top) -> tuple[float, float]:
            sx, sy = to_scenario(view.frame, x_map, y_map)
            return (left + (float(sx) - xmin) * scale, top + (ymax - float(sy)) * scale)

        _panel_overlay(draw, panel, view, px, scale)
        draw.rectangle([left - 1, top - 1, left + pw, top + ph], outline=INK, width=1)
        draw.text((left, top - 26), panel.title, fill=INK, font=label_f)
        _axes(draw, (left, top, pw, ph), box, scale, small_f, label_f)

    _legend(draw, (width - LEGEND_W + 10, MARGIN_T), view, scale, label_f, small_f, any(p.shaded for p in panels))
    img.save(path, format="PNG")
    return img.size


def _panel_overlay(draw: ImageDraw.ImageDraw, panel: Panel, view: View, px, scale: float) -> None:
    for x0, y0, x1, y1 in np.asarray(view.truth_walls, dtype=float).reshape(-1, 4):
        draw.line([px(x0, y0), px(x1, y1)], fill=TRUTH_WALL, width=2)
    for poses, colour in ((view.true_poses, TRUE_PATH), (panel.est_poses, EST_PATH)):
        if len(poses) >= 2:
            draw.line([px(p.x_cm, p.y_cm) for p in poses], fill=colour, width=2)
    rad = max(3.5, 4.5 * scale)  # 4.5 cm, at least 3.5 px
    for p in view.true_poses:
        x, y = px(p.x_cm, p.y_cm)
        draw.ellipse([x - rad / 2, y - rad / 2, x + rad / 2, y + rad / 2], fill=TRUE_PATH)
    for i, p in enumerate(panel.est_poses):
        x, y = px(p.x_cm, p.y_cm)
        draw.ellipse([x - rad, y - rad, x + rad, y + rad], fill=EST_PATH)
        hx, hy = px(p.x_cm + 3 * rad / scale * unit(p.theta_deg)[0], p.y_cm + 3 * rad / scale * unit(p.theta_deg)[1])
        draw.line([(x, y), (hx, hy)], fill=EST_PATH, width=2)
        if i == 0:
            draw.ellipse([x - 2 * rad, y - 2 * rad, x + 2 * rad, y + 2 * rad], outline=EST_PATH, width=2)


def _axes(draw: ImageDraw.ImageDraw, rect, box, scale: float, small_f, label_f) -> None:
    """Ticks and labels in metres on the left and bottom edges of a panel."""
    left, top, pw, ph = rect
    xmin, xmax, ymin, ymax = box
    step = _nice_step(max(xmax - xmin, ymax - ymin), scale)
    for v in np.arange(math.ceil(xmin / step) * step, xmax + 1e-9, step):
        x = left + (v - xmin) * scale
        draw.line([(x, top + ph), (x, top + ph + 6)], fill=INK, width=1)
        text = _metres(v)
        tw = draw.textlength(text, font=small_f)
        draw.text((x - tw / 2, top + ph + 8), text, fill=INK, font=small_f)
    for v in np.arange(math.ceil(ymin / step) * step, ymax + 1e-9, step):
        y = top + (ymax - v) * scale
        draw.line([(left - 6, y), (left, y)], fill=INK, width=1)
        text = _metres(v)
        tw = draw.textlength(text, font=small_f)
        draw.text((left - 9 - tw, y - SMALL_PX / 2 - 1), text, fill=INK, font=small_f)
    xl = "x (m)"
    draw.text((left + pw / 2 - draw.textlength(xl, font=label_f) / 2, top + ph + 28), xl, fill=INK, font=label_f)
    draw.text((4, top - 22), "y (m)", fill=INK, font=label_f)


def _legend(draw: ImageDraw.ImageDraw, at, view: View, scale: float, label_f, small_f, shaded: bool) -> None:
    x, y = at
    draw.text((x, y - 26), "legend", fill=INK, font=label_f)
    sw = 26

    def row(text: str, swatch) -> None:
        nonlocal y
        swatch(x, y + 2)
        draw.text((x + sw + 10, y + 1), text, fill=INK, font=small_f)
        y += 24

    def box(fill):
        return lambda x0, y0: draw.rectangle([x0, y0, x0 + sw, y0 + 14], fill=fill, outline=INK)

    def line(colour, dot=False, tick=False):
        def f(x0, y0):
            draw.line([(x0, y0 + 7), (x0 + sw, y0 + 7)], fill=colour, width=2)
            if dot:
                draw.ellipse([x0 + sw / 2 - 4, y0 + 3, x0 + sw / 2 + 4, y0 + 11], fill=colour)
            if tick:
                draw.line([(x0 + sw / 2, y0 + 7), (x0 + sw / 2 + 6, y0 - 1)], fill=colour, width=2)

        return f

    row("unknown", box((UNKNOWN,) * 3))
    row("free", box(PAPER))
    row("wall (map)", box(INK))
    if shaded:
        row("grid: grey = P(occupied)", lambda x0, y0: _gradient(draw, x0, y0, sw))
    row("true walls", line(TRUTH_WALL))
    row("true path, true stops", line(TRUE_PATH, dot=True))
    row("estimated path", line(EST_PATH))
    row("stop: estimated pose, heading", line(EST_PATH, dot=True, tick=True))
    row(
        "first stop (ringed)",
        lambda x0, y0: draw.ellipse([x0 + 5, y0 - 2, x0 + 21, y0 + 14], outline=EST_PATH, width=2),
    )

    # scale bar: 1 m (or what fits the column)
    y += 14
    bar_cm = 100.0
    while bar_cm * scale > LEGEND_W - 40 and bar_cm > 10:
        bar_cm /= 2
    blen = bar_cm * scale
    draw.text((x, y), "scale", fill=INK, font=label_f)
    y += 24
    draw.rectangle([x, y, x + blen / 2, y + 6], fill=INK, outline=INK)
    draw.rectangle([x + blen / 2, y, x + blen, y + 6], fill=PAPER, outline=INK)
    draw.text((x, y + 9), "0", fill=INK, font=small_f)
    label = f"{_metres(bar_cm)} m"
    draw.text((x + blen - draw.textlength(label, font=small_f) / 2, y + 9), label, fill=INK, font=small_f)
    y += 40

    if view.north_deg is not None:
        draw.text((x, y), "north", fill=INK, font=label_f)
        cx, cy, r = x + 40, y + 70, 34
        ux, uy = unit(view.north_deg)
        tip = (cx + r * ux, cy - r * uy)
        tail = (cx - r * ux, cy + r * uy)
        px_, py_ = -uy, -ux  # perpendicular in image coordinates
        draw.ellipse([cx - r - 4, cy - r - 4, cx + r + 4, cy + r + 4], outline=AXIS_GREY)
        draw.line([tail, tip], fill=INK, width=2)
        base = (cx + 0.45 * r * ux, cy - 0.45 * r * uy)
        draw.polygon([tip, (base[0] + 9 * px_, base[1] + 9 * py_), (base[0] - 9 * px_, base[1] - 9 * py_)], fill=INK)
        nx, ny = cx + (r + 16) * ux, cy - (r + 16) * uy
        draw.text((nx - 5, ny - 8), "N", fill=INK, font=label_f)
        draw.text((x + 90, y + 50), "magnetic north", fill=INK, font=small_f)
        draw.text((x + 90, y + 68), f"({view.north_deg:g}° CCW from +x)", fill=INK, font=small_f)


def _gradient(draw: ImageDraw.ImageDraw, x0: float, y0: float, w: int) -> None:
    for i in range(w + 1):
        g = round(255 * (1 - i / w))
        draw.line([(x0 + i, y0), (x0 + i, y0 + 14)], fill=(g, g, g))
    draw.rectangle([x0, y0, x0 + w, y0 + 14], outline=INK)
