"""The campaign report's pieces that need no campaign: drawing its figures on two processes."""

from __future__ import annotations

import pytest

from sinterflow.fileio import save_figure
from sinterflow.plots import plt
from sinterflow.report import draw_in_two_processes

from .conftest import child_processes


def _drawing(path, k, fail=False):
    def draw():
        if fail:
            raise ValueError(f"figure {k} cannot be drawn")
        fig, ax = plt.subplots(figsize=(4, 3), dpi=80)
        ax.semilogy([1, 2, 3], [10.0 ** -k, 10.0 ** (1 - k), 10.0 ** (2 - k)], "o-", label=f"figure {k}")
        ax.legend()
        save_figure(fig, path)
        plt.close(fig)
    return draw


def test_figures_drawn_on_two_processes_equal_those_drawn_in_one(tmp_path):
    """Every second figure is drawn by a forked child: all five files exist and are the same bytes as the figures
    drawn one after the other in this process."""
    (tmp_path / "two").mkdir()
    (tmp_path / "one").mkdir()
    draw_in_two_processes([_drawing(tmp_path / "two" / f"f{k}.png", k) for k in range(5)])
    for k in range(5):
        _drawing(tmp_path / "one" / f"f{k}.png", k)()
    for k in range(5):
        assert (tmp_path / "two" / f"f{k}.png").read_bytes() == (tmp_path / "one" / f"f{k}.png").read_bytes()
    assert not list((tmp_path / "two").glob(".*.tmp"))


def test_a_figure_failing_in_the_child_raises_its_own_error_here(tmp_path):
    """A drawing of the child's share that fails is drawn again by this process, which raises its error; the
    figures that could be drawn are there, complete."""
    drawings = [_drawing(tmp_path / f"f{k}.png", k, fail=(k == 1)) for k in range(4)]
    with pytest.raises(ValueError, match="figure 1 cannot be drawn"):
        draw_in_two_processes(drawings)
    assert (tmp_path / "f0.png").is_file() and (tmp_path / "f2.png").is_file()
    assert not (tmp_path / "f1.png").exists()


def test_a_failing_share_here_stops_the_drawing_child(tmp_path):
    """This process's own figure fails while the child still draws (slowly): the child is stopped and reaped at
    once, its figure is absent and no temporary is left; the error is the figure's own."""
    import time

    def slow(path):
        def draw():
            time.sleep(30)
            _drawing(path, 9)()
        return draw

    before = child_processes()
    started = time.monotonic()
    with pytest.raises(ValueError, match="figure 0 cannot be drawn"):
        draw_in_two_processes([_drawing(tmp_path / "f0.png", 0, fail=True), slow(tmp_path / "f1.png")])
    assert time.monotonic() - started < 10
    assert not (tmp_path / "f1.png").exists() and not list(tmp_path.glob(".*.tmp"))
    assert child_processes() - before == set()   # reaped: the drawing child is gone, not even a zombie


def test_an_interrupt_while_waiting_for_the_child_stops_it(tmp_path):
    """This process's share is done and it waits for the child's slow one when Ctrl-C (or the CLI's SIGTERM, raised
    as KeyboardInterrupt) comes: the child is stopped and reaped at once, not left drawing after the command."""
    import signal
    import time

    def slow(path):
        def draw():
            time.sleep(30)
            _drawing(path, 9)()
        return draw

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    before = child_processes()
    started = time.monotonic()
    try:
        signal.alarm(2)            # fires while this process waits in waitpid for the child
        with pytest.raises(KeyboardInterrupt):
            draw_in_two_processes([_drawing(tmp_path / "f0.png", 0), slow(tmp_path / "f1.png")])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert time.monotonic() - started < 10
    assert (tmp_path / "f0.png").is_file()
    assert not (tmp_path / "f1.png").exists() and not list(tmp_path.glob(".*.tmp"))
    assert child_processes() - before == set()   # reaped: the drawing child is gone, not even a zombie
