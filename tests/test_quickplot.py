"""The pair's curve.png drawn with Pillow (quickplot): its axes map the data where they should, its regimes and
lines are drawn in their colours, and `simulate` draws it without importing matplotlib."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from sinterflow.quickplot import C2, DPI, REGIME_COLOURS, _blend, _png_bytes, curve_png, nice_ticks

ROOT = Path(__file__).resolve().parents[1]


def fake_curve(mass_conservation=False):
    t = np.linspace(0.0, 20.0, 121)
    ratio = np.minimum(1.25, 0.3 + 0.25 * np.sqrt(t))
    regime = np.where(t < 0.2, 1, np.where(t < 0.6, 2, 3))
    params = SimpleNamespace(radius=32.1e-6, fluidity=2.7e-5, separation_distance=6e-7, formulation="consistent",
                             mass_conservation=mass_conservation)
    curve = SimpleNamespace(time_s=t, neck_ratio=ratio, regime=regime, params=params)
    if mass_conservation:
        curve.geometric_neck_ratio = 0.9 * ratio
        curve.particle_radii = np.column_stack([np.linspace(1, 1.2, t.size)] * 2) * params.radius
    return curve


@pytest.mark.parametrize("lo,hi", [(0.0, 1.35), (0.0, 20.0), (0.0, 0.18), (2.0, 7.5), (0.0, 3.3e-3)])
def test_ticks_are_round_evenly_spaced_and_inside(lo, hi):
    ticks = nice_ticks(lo, hi, target=8)
    assert 3 <= len(ticks) <= 12
    steps = np.diff(ticks)
    np.testing.assert_allclose(steps, steps[0], rtol=1e-9)
    mantissa = steps[0] / 10 ** np.floor(np.log10(steps[0]))
    assert min(abs(mantissa - m) for m in (1, 2, 2.5, 5)) < 1e-9
    assert lo - 1e-12 <= ticks[0] < lo + steps[0] and hi - steps[0] < ticks[-1] <= hi + 1e-12


def _axes_box(image: np.ndarray) -> tuple[int, int, int, int]:
    """The axes' frame: the long black rows and columns of the image."""
    dark = image.sum(axis=2) < 200
    rows = np.flatnonzero(dark.sum(axis=1) > 0.6 * image.shape[1])
    cols = np.flatnonzero(dark.sum(axis=0) > 0.5 * image.shape[0])
    return cols[0], rows[0], cols[-1], rows[-1]


def test_png_maps_the_curve_into_its_axes(tmp_path):
    curve = fake_curve()
    curve_png(curve, tmp_path / "curve.png", times={"t_vis_s": 0.6, "t_neck_ratio_1_s": 9.0})
    image = Image.open(tmp_path / "curve.png")
    assert image.size == (840, 540) and image.format == "PNG"
    pixels = np.asarray(image.convert("RGB")).astype(int)
    left, top, right, bottom = _axes_box(pixels)
    assert right - left > 600 and bottom - top > 380
    # y runs from 0 to max(1.35, 1.05 max a/R) = 1.35; x from 0 to 20 s: the curve's pixel at t = 16 s
    x = round(left + 16.0 / 20.0 * (right - left))
    y = bottom - 1.25 / 1.35 * (bottom - top)
    column = pixels[top + 2:bottom - 2, x]
    darkest = top + 2 + int(np.argmin(column.sum(axis=1)))
    assert abs(darkest - y) <= 3 and column.sum(axis=1).min() < 150
    # the viscous regime's shade fills the axes where nothing is drawn (a point below the curve, off the grid)
    viscous = np.array(_blend(REGIME_COLOURS[3], 0.6))
    colours = pixels[top + 5:bottom - 5, x + 40:x + 60].reshape(-1, 3)
    assert np.any(np.all(np.abs(colours - viscous) <= 2, axis=1))


def test_png_writer_round_trips_every_pixel(tmp_path):
    rng = np.random.default_rng(7)
    for size in ((840, 540), (1, 1), (3, 257)):
        pixels = rng.integers(0, 256, size=(size[1], size[0], 3), dtype=np.uint8)
        (tmp_path / "x.png").write_bytes(_png_bytes(Image.fromarray(pixels, "RGB")))
        image = Image.open(tmp_path / "x.png")
        image.load()                                   # decodes the whole stream, checking every chunk's CRC
        assert image.format == "PNG" and image.mode == "RGB" and image.size == size
        assert np.array_equal(np.asarray(image), pixels)
        assert image.info["dpi"] == pytest.approx((DPI, DPI), abs=0.02)


def test_grid_lines_blend_over_the_regime_they_cross(tmp_path):
    """The grid is matplotlib's grey at alpha 0.3 over each regime's shade (and over white outside them)."""
    curve_png(fake_curve(), tmp_path / "curve.png")
    pixels = np.asarray(Image.open(tmp_path / "curve.png").convert("RGB")).astype(int)
    left, top, right, bottom = _axes_box(pixels)
    # the viscous regime (t > 0.6 s) holds from x(0.6 s) on; its shade with the grid over it, and without
    viscous = np.array(_blend(REGIME_COLOURS[3], 0.6))
    grid_over = np.round(0.3 * 176 + 0.7 * viscous)
    region = pixels[top + 6:bottom - 6, left + (right - left) // 2:right - 6].reshape(-1, 3)
    assert np.sum(np.all(np.abs(region - grid_over) <= 2, axis=1)) > 500
    assert np.sum(np.all(np.abs(region - viscous) <= 2, axis=1)) > 10 * 500
    # nothing of the grid outside the frame: the rows just below it are white but for the tick marks
    below = pixels[bottom + 2:bottom + 4, left + 5:right - 5].reshape(-1, 3)
    assert np.sum(np.all(below == 255, axis=1)) > 0.9 * len(below)


def test_mass_conservation_adds_its_lines(tmp_path):
    curve_png(fake_curve(), tmp_path / "fixed.png")
    curve_png(fake_curve(mass_conservation=True), tmp_path / "grown.png")
    green = np.array([int(C2[i:i + 2], 16) for i in (1, 3, 5)])

    def greens(name):
        pixels = np.asarray(Image.open(tmp_path / name).convert("RGB")).astype(int).reshape(-1, 3)
        return int(np.sum(np.all(np.abs(pixels - green) <= 30, axis=1)))

    assert greens("grown.png") > 500 > greens("fixed.png")


@pytest.mark.engine
def test_simulate_draws_the_png_without_matplotlib(engine, tmp_path):
    out = tmp_path / "out"
    code = ("import sys\nfrom sinterflow.cli import main\n"
            f"try:\n    main([ 'simulate', 'pa12_virgin', '--output', {str(out)!r}])\n"
            "except SystemExit as e:\n    assert not e.code, e.code\n"
            "print('MPL' if any(m.startswith('matplotlib') for m in sys.modules) else 'NOMPL')\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("NOMPL")
    assert Image.open(out / "curve.png").size == (840, 540)
    assert json.loads((out / "summary.json").read_text())["files"]["figures"] == ["curve.png"]
    # --figure-format: matplotlib draws the PDF and the PNG beside it
    result = subprocess.run([sys.executable, "-m", "sinterflow.cli", "simulate", "pa12_virgin", "--output",
                             str(tmp_path / "pdf"), "--figure-format", "pdf", "--figure-format", "svg"],
                            capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "pdf" / "curve.pdf").read_bytes()[:5] == b"%PDF-"
    assert b"<svg" in (tmp_path / "pdf" / "curve.svg").read_bytes()[:500]
    assert Image.open(tmp_path / "pdf" / "curve.png").size == (840, 540)
    assert (tmp_path / "pdf" / "curve.csv").read_text() == (out / "curve.csv").read_text()


def test_figure_format_without_plot_is_refused_before_the_engine(tmp_path):
    result = subprocess.run([sys.executable, "-m", "sinterflow.cli", "simulate", "pa12_virgin", "--output",
                             str(tmp_path / "x"), "--no-plot", "--figure-format", "pdf"], capture_output=True,
                            text=True, timeout=60, cwd=ROOT)
    assert result.returncode != 0
    assert "--figure-format" in result.stderr and "Fix:" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "x").exists()
