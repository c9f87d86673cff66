"""A pair's neck-growth PNG drawn with Pillow alone (the figure of `sinterflow simulate`).

matplotlib's import (about 0.4 s) and one figure (about 0.3 s) cost several times the pair's engine run, so the
pair's PNG is drawn here: the same content as plots.plot_curve (the regimes shaded, the curve, the
characteristic times, mass conservation's radii and geometric neck) on the same 7 x 4.5 in at 120 dpi, drawn at
twice the size and reduced (anti-aliased lines and text), in matplotlib's default colours and its DejaVu Sans
font where matplotlib is installed.  PDF and SVG (`--figure-format`) are drawn by matplotlib (plots.py).
"""

from __future__ import annotations

import functools
import math
import struct
import zlib
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from sinterflow.fileio import atomic_write_bytes

__all__ = ["curve_png", "nice_ticks"]

DPI = 120
SIZE_IN = (7.0, 4.5)
SCALE = 2                     # drawn at twice the size, then reduced: anti-aliased lines and text
# matplotlib's default colour cycle (C0 ... C3) and plots.py's regime colours, blended at alpha 0.6 on white
C0, C1, C2, C3 = "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728"
REGIME_COLOURS = {1: "#c7e9c0", 2: "#fdd0a2", 3: "#c6dbef"}
REGIME_NAMES = {1: "regime 1 adhesive (JKR)", 2: "regime 2 visco-elastic", 3: "regime 3 viscous"}
GRID = (176, 176, 176)        # matplotlib's grid colour, drawn at alpha 0.3 over the shading


def _blend(colour: str, alpha: float) -> tuple[int, int, int]:
    rgb = [int(colour[i:i + 2], 16) for i in (1, 3, 5)]
    return tuple(round(alpha * c + (1 - alpha) * 255) for c in rgb)  # type: ignore[return-value]


def _over(colour: tuple[int, int, int], under: tuple[int, int, int], alpha: float = 0.3) -> tuple[int, int, int]:
    """colour at alpha over the colour under it."""
    return tuple(round(alpha * c + (1 - alpha) * u) for c, u in zip(colour, under))  # type: ignore[return-value]


def _px(points: float) -> int:
    """Points (1/72 in) to pixels of the drawing (at SCALE times the PNG's resolution)."""
    return max(1, round(points * DPI / 72 * SCALE))


@functools.lru_cache(maxsize=1)
def _font_path() -> str | None:
    """matplotlib's DejaVu Sans (found once per process, without importing matplotlib), or None."""
    try:
        import importlib.util

        spec = importlib.util.find_spec("matplotlib")
        if spec is not None and spec.submodule_search_locations:
            path = Path(list(spec.submodule_search_locations)[0]) / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf"
            if path.is_file():
                return str(path)
    except (ImportError, ValueError):
        pass
    return None


def _font(points: float):
    size = _px(points)
    path = _font_path()
    if path is not None:
        try:
            return ImageFont.truetype(path, size)
        except OSError:
            pass
    return ImageFont.load_default(size)


def _png_bytes(image: Image.Image) -> bytes:
    """An RGB image as PNG (8-bit RGB, no filter, zlib level 1, pHYs at DPI).

    Pillow's encoder filters each row adaptively: 14-20 ms of CPU for the 840 x 540 curve at any compression
    level. Rows without a filter, compressed at level 1: 11 ms, a file of about the same size (`make bench`,
    row "pair PNG writer", measures both on the same image).
    """
    if image.mode != "RGB":
        image = image.convert("RGB")
    width, height = image.size
    raw = image.tobytes()
    stride = 3 * width
    rows = b"".join(b"\x00" + raw[k:k + stride] for k in range(0, len(raw), stride))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    per_metre = round(DPI / 0.0254)
    return (b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1))
            + chunk(b"IDAT", zlib.compress(rows, 1))
            + chunk(b"IEND", b""))


def nice_ticks(lo: float, hi: float, target: int = 6) -> list[float]:
    """Tick values at 1, 2, 2.5 or 5 times a power of ten, inside [lo, hi] (about `target` of them)."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    raw = (hi - lo) / max(1, target - 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 2.5, 5, 10) if m * power >= raw * (1 - 1e-9))
    first = math.ceil(lo / step - 1e-9)
    ticks = []
    k = first
    while k * step <= hi * (1 + 1e-12) + 1e-300:
        ticks.append(k * step)
        k += 1
    return ticks


def _label(value: float, step: float) -> str:
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
    if step * 10 ** decimals != round(step * 10 ** decimals):   # 2.5 steps need one more digit
        decimals += 1
    return f"{value:.{decimals}f}"


class _Axes:
    def __init__(self, draw: ImageDraw.ImageDraw, box: tuple[int, int, int, int], xlim, ylim):
        self.draw, self.box, self.xlim, self.ylim = draw, box, xlim, ylim

    def x(self, value: float) -> float:
        left, _, right, _ = self.box
        return left + (value - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * (right - left)

    def y(self, value: float) -> float:
        _, top, _, bottom = self.box
        return bottom - (value - self.ylim[0]) / (self.ylim[1] - self.ylim[0]) * (bottom - top)

    def clip(self, points):
        left, top, right, bottom = self.box
        return [(min(max(px, left), right), min(max(py, top), bottom)) for px, py in points]

    def line(self, xs, ys, colour, width: float, dash: tuple[float, float] | None = None) -> None:
        points = self.clip([(self.x(a), self.y(b)) for a, b in zip(xs, ys) if math.isfinite(b)])
        if len(points) < 2:
            return
        if dash is None:
            self.draw.line(points, fill=colour, width=_px(width), joint="curve")
            return
        on, off = _px(dash[0]), _px(dash[1])
        carry, drawing = 0.0, True
        for (x0, y0), (x1, y1) in zip(points, points[1:]):
            length = math.hypot(x1 - x0, y1 - y0)
            pos = 0.0
            while pos < length:
                left = (on if drawing else off) - carry
                end = min(length, pos + left)
                if drawing:
                    f0, f1 = pos / length, end / length
                    self.draw.line([(x0 + f0 * (x1 - x0), y0 + f0 * (y1 - y0)),
                                    (x0 + f1 * (x1 - x0), y0 + f1 * (y1 - y0))], fill=colour, width=_px(width))
                carry = carry + (end - pos)
                if carry >= (on if drawing else off) - 1e-9:
                    carry, drawing = 0.0, not drawing
                pos = end


def _legend(draw, entries, box, font) -> None:
    """Entries (label, kind, colour, dash) in a framed box at the lower right of the axes."""
    if not entries:
        return
    pad, swatch, gap = _px(4), _px(20), _px(6)
    height = max(draw.textbbox((0, 0), "Ag", font=font)[3], _px(8))
    widths = [draw.textlength(label, font=font) for label, *_ in entries]
    width = pad * 2 + swatch + gap + max(widths)
    total = pad * 2 + len(entries) * height + (len(entries) - 1) * _px(2)
    right, bottom = box[2] - _px(5), box[3] - _px(5)
    left, top = right - width, bottom - total
    draw.rounded_rectangle([left, top, right, bottom], radius=_px(2), fill=(255, 255, 255), outline=(204, 204, 204),
                           width=_px(0.8))
    y = top + pad
    for label, kind, colour, dash in entries:
        mid = y + height / 2
        if kind == "patch":
            draw.rectangle([left + pad, mid - height * 0.3, left + pad + swatch, mid + height * 0.3], fill=colour)
        elif kind == "marker":
            r = _px(3)
            cx = left + pad + swatch / 2
            draw.ellipse([cx - r, mid - r, cx + r, mid + r], fill=colour)
        else:
            x0, x1 = left + pad, left + pad + swatch
            if dash is None:
                draw.line([(x0, mid), (x1, mid)], fill=colour, width=_px(1.5))
            else:
                on, off = _px(dash[0]), _px(dash[1])
                x = x0
                while x < x1:
                    draw.line([(x, mid), (min(x + on, x1), mid)], fill=colour, width=_px(1.5))
                    x += on + off
        draw.text((left + pad + swatch + gap, mid), label, fill=(0, 0, 0), font=font, anchor="lm")
        y += height + _px(2)


def curve_png(curve, path: str | Path, *, times: dict | None = None, data=None) -> None:
    """a/R against t with the regimes shaded and the characteristic times marked (plots.plot_curve's figure)."""
    width, height = round(SIZE_IN[0] * DPI) * SCALE, round(SIZE_IN[1] * DPI) * SCALE
    image = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(image)
    tick_font, label_font, small = _font(10), _font(10), _font(8)
    title_font = _font(9)
    t = [float(v) for v in curve.time_s]
    ratio = [float(v) for v in curve.neck_ratio]
    finite = [v for v in ratio if math.isfinite(v)]
    ylim = (0.0, max(1.35, (max(finite) if finite else 0.0) * 1.05))
    xlim = (t[0], t[-1]) if t[-1] > t[0] else (t[0], t[0] + 1.0)
    yticks = nice_ticks(*ylim, target=8)
    xticks = nice_ticks(*xlim, target=9)
    ystep = yticks[1] - yticks[0] if len(yticks) > 1 else 1.0
    xstep = xticks[1] - xticks[0] if len(xticks) > 1 else 1.0
    ylabels = [_label(v, ystep) for v in yticks]
    left = _px(10) + max(draw.textlength(s, font=tick_font) for s in ylabels) + _px(3.5 + 3.5) + _px(12)
    box = (round(left), _px(22), width - _px(14), height - _px(42))
    ax = _Axes(draw, box, xlim, ylim)

    entries = []
    # the regimes, shaded where each holds (as plots._shade_regimes); spans: (x0, x1, colour) of the axes'
    # background from left to right, a later span drawn over an earlier one
    regime = [int(v) for v in curve.regime]
    start, seen = 0, set()
    spans = [(box[0], box[2], (255, 255, 255))]
    for k in range(1, len(t) + 1):
        if k == len(t) or regime[k] != regime[start]:
            r = regime[start]
            if r in REGIME_COLOURS:
                colour = _blend(REGIME_COLOURS[r], 0.6)
                x0, x1 = ax.x(t[start]), ax.x(t[min(k, len(t) - 1)])
                draw.rectangle([x0, box[1], x1, box[3]], fill=colour)
                spans.append((x0, x1, colour))
                if r not in seen:
                    seen.add(r)
                    entries.append((REGIME_NAMES[r], "patch", colour, None))
            start = k
    # the grid at alpha 0.3 over the background, inside the axes: each piece of a line drawn in the grid colour
    # blended over the background it crosses (no mask image to composite)
    width = _px(0.8)
    inside = width // 2 + 1       # a line this close to the frame would stick out of the axes: the frame covers it
    for v in yticks:
        y = ax.y(v)
        if not box[1] + inside <= y <= box[3] - inside:
            continue
        for x0, x1, colour in spans:
            draw.line([(max(x0, box[0]), y), (min(x1, box[2]), y)], fill=_over(GRID, colour), width=width)
    for v in xticks:
        x = ax.x(v)
        if not box[0] + inside <= x <= box[2] - inside:
            continue
        colour = next((c for x0, x1, c in reversed(spans) if x0 <= x <= x1), (255, 255, 255))
        draw.line([(x, box[1]), (x, box[3])], fill=_over(GRID, colour), width=width)

    growing = curve.params.mass_conservation
    if times and times.get("t_neck_ratio_1_s") is not None:
        ax.line(xlim, (1.0, 1.0), (128, 128, 128), 1.0, dash=(1, 1.65))
    if growing:
        one = 2.0 ** (1.0 / 3.0)
        ax.line(xlim, (one, one), C2, 0.8, dash=(1, 1.65))
        entries.append(("one sphere: 2^(1/3)", "line", C2, (1, 1.65)))
        ax.line(t, [float(v) for v in curve.geometric_neck_ratio], C2, 1.5, dash=(3.7, 1.6))
        entries.append(("geometric neck a_geo/R0 (growing radii)", "line", C2, (3.7, 1.6)))
        ax.line(t, [float(v) / curve.params.radius for v in curve.particle_radii[:, 0]], C1, 1.5, dash=(1, 1.65))
        entries.append(("particle radius R1/R10", "line", C1, (1, 1.65)))
    ax.line(t, ratio, (0, 0, 0), 1.8)
    entries.insert(len(seen), ("DEM (LIGGGHTS), a/R = sqrt(δ/R0)" if growing else "DEM (LIGGGHTS)", "line",
                               (0, 0, 0), None))
    if data is not None:
        r = _px(3)
        for a, b in zip(data.time_s, data.neck_ratio):
            if xlim[0] <= a <= xlim[1] and ylim[0] <= b <= ylim[1]:
                draw.ellipse([ax.x(a) - r, ax.y(b) - r, ax.x(a) + r, ax.y(b) + r], fill=C3)
        entries.append((f"measured {data.label}", "marker", C3, None))
    if times:
        t_vis = times.get("t_vis_s")
        if t_vis is not None and xlim[0] <= t_vis <= xlim[1]:
            ax.line((t_vis, t_vis), ylim, C0, 1.0, dash=(3.7, 1.6))
            draw.text((ax.x(t_vis), ax.y(0.05)), f"t_vis = {t_vis:.3g} s", fill=C0, font=small, anchor="ls")
        t_one = times.get("t_neck_ratio_1_s")
        if t_one is not None and xlim[0] <= t_one <= xlim[1]:
            draw.text((ax.x(t_one), ax.y(1.02)), f"a/R = 1 at {t_one:.3g} s", fill=(0, 0, 0), font=small,
                      anchor="ls")

    # frame, ticks and their labels, axis labels, title
    draw.rectangle(box, outline=(0, 0, 0), width=_px(0.8))
    tick = _px(3.5)
    for v, text in zip(yticks, ylabels):
        y = ax.y(v)
        draw.line([(box[0] - tick, y), (box[0], y)], fill=(0, 0, 0), width=_px(0.8))
        draw.text((box[0] - tick - _px(3.5), y), text, fill=(0, 0, 0), font=tick_font, anchor="rm")
    for v in xticks:
        x = ax.x(v)
        draw.line([(x, box[3]), (x, box[3] + tick)], fill=(0, 0, 0), width=_px(0.8))
        draw.text((x, box[3] + tick + _px(3.5)), _label(v, xstep), fill=(0, 0, 0), font=tick_font, anchor="mt")
    draw.text(((box[0] + box[2]) / 2, height - _px(6)), "time t [s]", fill=(0, 0, 0), font=label_font, anchor="md")
    ylabel = Image.new("L", (round(draw.textlength("neck ratio a/R [-]", font=label_font)) + 4, _px(14)), 0)
    ImageDraw.Draw(ylabel).text((2, ylabel.height / 2), "neck ratio a/R [-]", fill=255, font=label_font,
                                anchor="lm")
    ylabel = ylabel.rotate(90, expand=True)
    image.paste((0, 0, 0), (_px(4), round((box[1] + box[3] - ylabel.height) / 2)), ylabel)
    p = curve.params
    draw.text(((box[0] + box[2]) / 2, box[1] - _px(5)),
              f"R = {p.radius * 1e6:.4g} µm, C1 = {p.fluidity:.4g}, δc = {p.separation_distance:.4g} m, "
              f"{p.formulation}", fill=(0, 0, 0), font=title_font, anchor="md")
    _legend(draw, entries, box, small)

    image = image.reduce(SCALE)          # the mean of each SCALE x SCALE block
    atomic_write_bytes(path, _png_bytes(image))
