"""Who draws the campaign's figures, and when (:mod:`uav_soil.campaign.figures` says what each
shows): ``uav-soil experiment`` draws them in processes forked from one that imports matplotlib
while the campaign runs (:class:`FigureDrawer`), so the command itself never pays for the
import; :func:`write_figures` draws them in this process.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Sequence
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.figures import FIGURES, _pyplot, draw
from uav_soil.campaign.runner import Row
from uav_soil.campaign.summary import matched_rows

__all__ = ["FigureDrawer", "write_figures"]


_FROM_CONFIG = ("visibility",)
"""Figures drawn from the config alone: a FigureDrawer draws them while the campaign runs."""
_FROM_ROWS = ("steps", "success", "distance", "heuristic_lissajous", "failures")
"""Figures drawn from the episodes, the slowest first."""


def _draw_quietly(key: str, out_dir: Path, rows: Sequence[Row], cfg: CampaignConfig) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the drawing process's handler
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})  # forked with it blocked
    try:
        draw(key, out_dir, rows, cfg)
    except Exception:  # the command draws it again itself, where its traceback belongs
        os._exit(1)


def _serve(conn: Connection, out_dir: Path, cfg: CampaignConfig, processes: int,
           parent: int) -> None:
    """A FigureDrawer's process: import matplotlib, then draw each figure in a process forked
    from this one (it inherits matplotlib and the rows: nothing imported or sent twice), at
    most ``processes`` at a time, as soon as what it needs is here. Sends back the keys of
    the figures that failed."""
    running: dict[Any, tuple[str, Any]] = {}

    def stop(*_signal: object) -> None:  # the command ends this process with SIGTERM
        children = [child for _, child in running.values()]
        for child in children:
            child.terminate()
        for child in children:
            child.join(timeout=1.0)
        os._exit(1)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the command's; it ends this
    plt = _pyplot()
    warm = plt.figure(figsize=(1, 1))  # load the font once here rather than in every child
    warm.text(0.5, 0.5, "θ = 0.7 (%)")
    warm.canvas.draw()
    plt.close(warm)
    ctx = multiprocessing.get_context("fork")
    todo = list(_FROM_CONFIG)
    rows: Sequence[Row] | None = None
    failed: list[str] = []
    while todo or running or rows is None:
        while todo and len(running) < processes:
            key = todo.pop(0)
            child = ctx.Process(target=_draw_quietly, args=(key, out_dir, rows, cfg),
                                name=f"figure {key}")
            # no SIGTERM between the fork and the child's entry in running
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
            child.start()
            running[child.sentinel] = (key, child)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
        ready = wait([conn, *running], timeout=1.0)
        done = os.getppid() != parent  # the command is gone (killed)
        for r in ready:
            if r is conn:
                try:
                    msg = conn.recv()
                except EOFError:
                    msg = None
                if msg is None:  # the command stopped early: no more figures
                    done = True
                else:
                    rows = msg
                    todo += _FROM_ROWS
            else:
                key, child = running.pop(r)
                child.join()
                if child.exitcode != 0:
                    failed.append(key)
        if done:
            stop()
    conn.send(failed)


class FigureDrawer:
    """Draws the figures of one run. With ``processes > 1`` (and when this process may fork:
    ``runner.allow_fork`` was called) it forks a process at once that imports matplotlib and
    draws the figures that need no episodes, while the campaign runs; :meth:`start` then
    hands it the rows, and it draws the rest in up to ``processes`` processes at a time
    until :meth:`wait` (or :meth:`write`: both) returns. Otherwise :meth:`wait` draws them
    all here. Use it as a context manager: leaving it early stops the drawing."""

    def __init__(self, out_dir: Path, cfg: CampaignConfig, processes: int = 1) -> None:
        from uav_soil.campaign import runner

        self.out_dir, self.cfg = Path(out_dir), cfg
        self._conn: Connection | None = None
        self._server: Any = None
        self._rows: list[Row] | None = None
        self._answered = False
        if processes > 1 and runner._FORK_SAFE:
            ctx = multiprocessing.get_context("fork")
            self._conn, theirs = ctx.Pipe()
            self._server = ctx.Process(target=_serve, name="figures", args=(
                theirs, self.out_dir, cfg, processes, os.getpid()))
            self._server.start()
            theirs.close()

    def write(self, rows: Sequence[Row]) -> list[Path]:
        """Write every figure (the episodes whose belief is the world's theta: a
        ``--belief-thetas`` run's others are the mismatch table's); returns their paths."""
        self.start(rows)
        return self.wait()

    def start(self, rows: Sequence[Row]) -> None:
        """Hand the drawing process the rows and return at once (:meth:`wait` for the
        figures); without a drawing process, only keep them for :meth:`wait`."""
        self._rows = matched_rows(rows)
        if self._conn is not None:
            try:
                self._conn.send(self._rows)
            except OSError:  # the drawing process died: wait() draws everything here
                self.close()

    def wait(self) -> list[Path]:
        """Wait for the figures of the rows given to :meth:`start`; draws here the ones the
        drawing process did not (all of them without one). Returns their paths."""
        if self._rows is None:
            raise RuntimeError("FigureDrawer.wait() before start()")
        todo: list[str] = list(FIGURES)
        if self._conn is not None:
            try:
                failed = set(self._conn.recv())
                self._answered = True
                todo = [k for k in todo if k in failed]
            except (EOFError, OSError):  # the drawing process died: draw everything here
                pass
            self.close()
        for key in todo:  # here, so that a failure shows its own traceback
            draw(key, self.out_dir, self._rows, self.cfg)
        return [self.out_dir / v for v in FIGURES.values()]

    def close(self) -> None:
        """Stop the drawing process: at once unless :meth:`wait` has its answer (it then
        ends by itself)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._server is not None:
            if not self._answered:
                self._server.terminate()  # it stops its children too
            self._server.join(timeout=5.0)
            if self._server.exitcode is None:
                self._server.kill()
                self._server.join()
            self._server = None

    def __enter__(self) -> FigureDrawer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_figures(out_dir: Path, rows: Sequence[Row], cfg: CampaignConfig, *,
                  processes: int = 1) -> list[Path]:
    """Write every figure into ``out_dir``; returns the paths written.

    ``processes > 1`` draws them in up to that many forked processes (when this process may
    fork: ``runner.allow_fork`` was called); see FigureDrawer to start drawing before the
    rows are there. Only the episodes whose belief is the world's theta are drawn (a
    ``--belief-thetas`` run's other episodes are the mismatch table's)."""
    with FigureDrawer(out_dir, cfg, processes) as drawer:
        return drawer.write(rows)
