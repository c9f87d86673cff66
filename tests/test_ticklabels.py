"""Log-axis tick labels in plain text: the same ticks and the same labels as matplotlib's mathtext ones."""

import warnings

import matplotlib.scale
import pytest

from sinterflow import plots
from sinterflow.ticklabels import PlainLogScale, plain_label


@pytest.mark.parametrize(("mathtext", "plain"), [
    (r"$\mathdefault{10^{-5}}$", "10⁻⁵"),
    (r"$\mathdefault{10^{0}}$", "10⁰"),
    (r"$\mathdefault{10^{12}}$", "10¹²"),
    (r"$\mathdefault{2\times10^{-6}}$", "2×10⁻⁶"),
    (r"$\mathdefault{2.5\times10^{3}}$", "2.5×10³"),
    ("", ""),
    (r"$\mathdefault{-10^{2}}$", r"$\mathdefault{-10^{2}}$"),   # another form: left as it is
])
def test_plain_label(mathtext, plain):
    assert plain_label(mathtext) == plain


def _labels(limits, scale_class):
    with warnings.catch_warnings():      # matplotlib >= 3.11 warns of its own LogScale's "axis" parameter
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        matplotlib.scale.register_scale(scale_class)
    try:
        fig, ax = plots.plt.subplots()
        ax.set_yscale("log")
        ax.set_ylim(*limits)
        fig.canvas.draw()
        ticks = [(list(ax.get_yticks(minor=m)), [t.get_text() for t in ax.get_yticklabels(minor=m)])
                 for m in (False, True)]
        plots.plt.close(fig)
        return ticks
    finally:
        matplotlib.scale.register_scale(PlainLogScale)     # as sinterflow.plots leaves it


@pytest.mark.parametrize("limits", [(1e-5, 7e-5), (1e-3, 1e2), (0.5, 300.0), (1e-9, 1e-6), (2e-7, 9e-7)])
def test_log_axes_of_sinterflow_figures_carry_the_same_labels_without_mathtext(limits):
    mathtext = _labels(limits, matplotlib.scale.LogScale)
    plain = _labels(limits, PlainLogScale)
    for (ticks_m, labels_m), (ticks_p, labels_p) in zip(mathtext, plain):
        assert ticks_p == ticks_m
        assert labels_p == [plain_label(s) for s in labels_m]
        assert not any("$" in s for s in labels_p)
    assert any(s for s in plain[0][1])            # labelled at all
