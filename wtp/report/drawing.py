"""Which plots a report draws, and drawing them: here, or in helper processes while this one computes.

`PlotDrawer(parallel=True)` forks one helper process before matplotlib is imported here; the helper
imports it (wtp.report.plots) while this process reads the folder and computes the figures, then
forks the other helpers (nothing is imported twice), so that both cores draw at the end: this
process never imports matplotlib, the slowest import of a report. Each plot is handed, as soon as
its arrays exist (`draw`), to the helper holding the least among those that said they are ready:
the tracking and replay plots while the compensation section is still being computed. A helper
receives and sends in threads of its own, so that neither side waits for the other to read.
`results()` waits for them. A plot a helper failed to deliver (it died, or raised) is given to
another or, failing that, drawn here. The results do not depend on where they were made.

The helpers ignore Ctrl-C (the parent handles it and stops them) and exit when the parent's end of
their pipe closes, also if the parent was killed. They write nothing.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import queue
import signal
import threading
from multiprocessing.connection import wait

__all__ = ["PlotDrawer", "can_fork_helper", "plot_jobs", "render_plots"]

HELPERS = 3
"""Helper processes of a parallel PlotDrawer (the others are forked by the first once matplotlib is imported).
Three on two cores: the three large compensation plots, which come last, are drawn at once."""

PLOT_COST = {"tracking_position": 3, "tracking_keyframes": 1, "compensation_wrenches": 3, "compensation_modes": 3,
             "compensation_errors": 3, "compensation_vibration": 1, "replay_timing": 2}
"""Rough relative drawing times: a plot goes to the helper whose plots in hand cost the least."""


def plot_jobs(figures: dict, series: dict) -> list[tuple[str, str]]:
    """(plot name, key of its arrays in `series`) for every plot the data allow, in the page's order."""
    jobs = []
    if figures.get("tracking") is not None and series.get("tracking"):
        jobs += [("tracking_position", "tracking"), ("tracking_keyframes", "tracking")]
    if series.get("compensation"):
        jobs += [("compensation_wrenches", "compensation"), ("compensation_modes", "compensation"),
                 ("compensation_errors", "compensation")]
        if series["compensation"].get("vibration_um") is not None:
            jobs.append(("compensation_vibration", "compensation"))
    if figures.get("replay") is not None and series.get("replay"):
        jobs.append(("replay_timing", "replay"))
    return jobs


def render_plots(figures: dict, series: dict, parallel: bool = False) -> dict[str, bytes]:
    """{name: PNG bytes} of every plot the data allow (`plot_jobs`), in the page's order."""
    drawer = PlotDrawer(parallel)
    for name, key in plot_jobs(figures, series):
        drawer.draw(name, figures, series[key])
    return drawer.results()


def _render(name: str, figures: dict, arrays: dict) -> bytes:
    from wtp.report.plots import render_one

    return render_one(name, figures, arrays)


def can_fork_helper() -> bool:
    """A helper process is worth it: fork exists, two cores are ours, and this is no daemon (a batch worker)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return ("fork" in multiprocessing.get_all_start_methods() and cores >= 2
            and not multiprocessing.current_process().daemon)


class _Helper:
    """This process's end of one helper: the connection, the helper's pid, the plots handed to it and not returned."""

    def __init__(self, conn, pid: int | None = None):
        self.conn = conn
        self.pid = pid
        self.ready = False  # it said so: it draws what it is handed at once
        self.holding: list[str] = []


class PlotDrawer:
    """Collects plot jobs (name, figures, arrays) and returns {name: PNG bytes} in the order they were given.

    With `parallel` (and `can_fork_helper()`), helper processes draw them as they come; else they are
    drawn here in `results()`.
    """

    def __init__(self, parallel: bool = False):
        self._order: list[str] = []
        self._jobs: dict[str, tuple[str, dict, dict]] = {}
        self._here: list[str] = []  # to be drawn in this process
        self._done: dict[str, bytes] = {}
        self._helpers: list[_Helper] = []
        self._process = None  # the first helper (the others are its children)
        if parallel and can_fork_helper():
            context = multiprocessing.get_context("fork")
            pipes = [context.Pipe() for _ in range(HELPERS)]
            self._process = context.Process(target=_serve_first, args=(pipes,), daemon=True, name="wtp-report-plots")
            self._process.start()
            for _, there in pipes:
                there.close()
            self._helpers = [_Helper(here) for here, _ in pipes]
            self._helpers[0].pid = self._process.pid

    def draw(self, name: str, figures: dict, arrays: dict) -> None:
        """Queues one plot (a name already given is ignored)."""
        if name in self._jobs:
            return
        self._order.append(name)
        self._jobs[name] = (name, figures, arrays)
        self._receive(block=False)
        self._hand_over(name)

    def results(self) -> dict[str, bytes]:
        """{name: PNG bytes} of every job, in the order given; stops the helpers."""
        try:
            while any(helper.holding for helper in self._helpers):
                self._receive(block=True)
            while self._here:
                name = self._here.pop(0)
                self._done[name] = _render(*self._jobs[name])
            return {name: self._done[name] for name in self._order}
        finally:
            self.close()

    def close(self) -> None:
        """Stops the helpers (idempotent)."""
        first = self._process.pid if self._process is not None else None
        for helper in self._helpers:
            helper.conn.close()
            if helper.holding and helper.pid not in (None, first):
                _stop(helper.pid)  # still drawing for nobody (the first helper is stopped below)
        self._helpers = []
        if self._process is not None:
            self._process.join(timeout=1.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join()
            self._process = None

    def _hand_over(self, name: str) -> None:
        """Sends the job to the live helper (one that said ready first) whose plots in hand cost the least, or keeps
        it to be drawn here."""
        while self._helpers:
            helper = min(self._helpers, key=lambda h: (not h.ready, sum(PLOT_COST.get(n, 2) for n in h.holding)))
            try:
                helper.conn.send(("plot", *self._jobs[name]))
            except (OSError, EOFError, ValueError):
                self._lost(helper)
                continue
            helper.holding.append(name)
            return
        self._here.append(name)

    def _receive(self, block: bool) -> None:
        """Takes in what the helpers sent (waits for at least one message if `block`)."""
        ready = wait([h.conn for h in self._helpers], timeout=None if block else 0)
        for helper in [h for h in self._helpers if h.conn in ready]:
            if helper not in self._helpers:  # lost while another's messages were taken in
                continue
            try:
                while helper.conn.poll():
                    message = helper.conn.recv()
                    if message[0] == "ready":
                        helper.pid, helper.ready = message[1], True
                    elif message[0] == "png":
                        self._done[message[1]] = message[2]
                        helper.holding.remove(message[1])
                    else:  # "failed": drawn here, where its error (if any) reaches the caller
                        helper.holding.remove(message[1])
                        self._here.append(message[1])
            except (OSError, EOFError):  # the helper is gone: what it held goes to the other, or is drawn here
                self._lost(helper)

    def _lost(self, helper: _Helper) -> None:
        if helper not in self._helpers:
            return
        self._helpers.remove(helper)
        helper.conn.close()
        for name in helper.holding:
            self._hand_over(name)


def _stop(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGTERM)
    except OSError:  # gone already
        pass


def _serve_first(pipes) -> None:
    """The first helper: imports the plotting (the slow part, while the parent computes), forks the others, serves;
    at the end waits for the others, so that none is left behind."""
    for here, _ in pipes:
        here.close()  # so that each pipe closes when the parent's end does
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    children = []
    try:
        try:
            import wtp.report.plots  # noqa: F401
        except Exception:  # noqa: BLE001  (the parent draws, and sees the error)
            return
        gc.freeze()  # the objects imported so far: the others' collections leave them (and their pages) alone
        for _, there in pipes[1:]:
            pid = _fork()
            if pid == 0:
                try:
                    for _, other in pipes:
                        if other is not there:
                            other.close()
                    _serve(there)
                finally:
                    os._exit(0)
            if pid is not None:
                children.append(pid)
            there.close()  # here (in a helper that could not fork, the parent sees that pipe close)
        _serve(pipes[0][1])
    finally:
        for pid in children:
            try:
                os.waitpid(pid, 0)
            except OSError:
                pass
        os._exit(0)  # nothing of the parent's (atexit handlers, buffers) runs twice


def _fork() -> int | None:
    """os.fork(): 0 in the child, the child's pid here; None if it failed."""
    try:
        return os.fork()
    except OSError:
        return None


def _serve(conn) -> None:
    """A helper's work: says ready, then draws each job it receives until the parent closes the pipe.

    One thread receives (the parent never waits to hand a job over), one sends (a finished plot never
    waits for the parent to read it), this one draws."""
    gc.disable()  # a helper draws a few plots and exits: collecting their figures' cycles only cost time (~5 %)
    inbox, outbox = queue.SimpleQueue(), queue.SimpleQueue()
    threading.Thread(target=_receive_into, args=(conn, inbox, outbox), daemon=True).start()
    threading.Thread(target=_send_from, args=(conn, outbox), daemon=True).start()
    outbox.put(("ready", os.getpid()))
    while (job := inbox.get()) is not None:
        _, name, figures, arrays = job
        try:
            outbox.put(("png", name, _render(name, figures, arrays)))
        except Exception:  # noqa: BLE001  (the parent draws it again and sees the error)
            outbox.put(("failed", name))


def _receive_into(conn, inbox, outbox) -> None:
    """Puts each plot job in the inbox."""
    try:
        while True:
            inbox.put(conn.recv())
    except (OSError, EOFError):  # the parent closed its end: the helper ends
        inbox.put(None)


def _send_from(conn, outbox) -> None:
    try:
        while True:
            conn.send(outbox.get())
    except (OSError, EOFError):
        pass
