"""Log-axis tick labels as plain Unicode text ("10⁻⁵", "2×10⁻⁵") instead of matplotlib's mathtext.

matplotlib labels a log axis "$\\mathdefault{10^{-5}}$", and every such label goes through the mathtext parser, in
tight_layout and again when the figure is saved.  Measured on the calibration's evolution figure (three log axes),
in fresh processes as the forked drawing children are: 0.64-0.75 s of CPU to save the PNG with mathtext labels,
0.41-0.59 s with these.  The ticks and the choice of labelled minor ticks are matplotlib's own; only the text form
of the label changes.  `use_plain_log_labels` registers the "log" scale that uses them (sinterflow.plots calls it).
"""

from __future__ import annotations

import re

from matplotlib import scale
from matplotlib.ticker import LogFormatterSciNotation

_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
_MATHTEXT = re.compile(r"^\$\\mathdefault\{(?:(?P<mantissa>[0-9.]+)\\times)?(?P<base>10)\^\{(?P<exp>-?[0-9]+)\}\}\$$")


def plain_label(label: str) -> str:
    """'$\\mathdefault{2\\times10^{-5}}$' -> '2×10⁻⁵'; a label of another form is returned unchanged."""
    match = _MATHTEXT.match(label)
    if match is None:
        return label
    power = match["base"] + match["exp"].translate(_SUPERSCRIPT)
    return f"{match['mantissa']}×{power}" if match["mantissa"] else power


class PlainLogFormatter(LogFormatterSciNotation):
    """matplotlib's default log formatter (same ticks, same choice of labelled minor ticks), in plain text."""

    def __call__(self, x, pos=None):
        return plain_label(super().__call__(x, pos))


class PlainLogScale(scale.LogScale):
    """matplotlib's "log" scale with PlainLogFormatter in place of its default formatters (their settings kept)."""

    name = "log"

    def __init__(self, *args, base=10, subs=None, nonpositive="clip"):
        # args: matplotlib before 3.11 passes the axis; 3.11 and later pass none to a scale without a parameter
        # named "axis" (and warn of one that has it)
        super().__init__(*args[:1], base=base, subs=subs, nonpositive=nonpositive)

    def set_default_locators_and_formatters(self, axis):
        super().set_default_locators_and_formatters(axis)
        for formatter in (axis.get_major_formatter(), axis.get_minor_formatter()):
            if type(formatter) is LogFormatterSciNotation:
                formatter.__class__ = PlainLogFormatter


def use_plain_log_labels() -> None:
    """Make set_xscale/set_yscale("log"), semilogy and loglog use PlainLogScale in this process."""
    scale.register_scale(PlainLogScale)
