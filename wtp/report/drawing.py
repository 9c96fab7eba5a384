"""Which plots a report draws, and drawing them: here, or in a helper process while this one computes.

`PlotDrawer(parallel=True)` forks one helper process before matplotlib is imported here; the helper
imports it (wtp.report.plots) while this process reads the folder and computes the figures, and
draws each plot as soon as its arrays are handed over (`draw`): the tracking and replay plots
while the compensation section is still being computed. `results()` then waits for the helper,
drawing here the plots still waiting for it, so both cores work at the end. A plot the helper
failed to deliver (it died, or raised) is drawn here. The PNG bytes do not depend on where a plot
was drawn.

The helper ignores Ctrl-C (the parent handles it and stops the helper) and exits when the parent's
end of the pipe closes, also if the parent was killed. It writes nothing.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections import deque

__all__ = ["PlotDrawer", "can_fork_helper", "plot_jobs", "render_plots"]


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


class PlotDrawer:
    """Collects plot jobs (name, figures, arrays) and returns {name: PNG bytes} in the order they were given.

    With `parallel` (and `can_fork_helper()`), a helper process draws them as they come; else they are
    drawn here in `results()`.
    """

    def __init__(self, parallel: bool = False):
        self._order: list[str] = []
        self._jobs: dict[str, tuple[str, dict, dict]] = {}
        self._waiting: deque[str] = deque()  # not yet handed to the helper
        self._at_helper: str | None = None   # the job the helper is drawing
        self._helper_ready = False
        self._done: dict[str, bytes] = {}
        self._conn = self._process = None
        if parallel and can_fork_helper():
            context = multiprocessing.get_context("fork")
            here, there = context.Pipe()
            self._process = context.Process(target=_serve, args=(there, here), daemon=True, name="wtp-report-plots")
            self._process.start()
            there.close()
            self._conn = here

    def draw(self, name: str, figures: dict, arrays: dict) -> None:
        """Queues one plot (a name already given is ignored)."""
        if name in self._jobs:
            return
        self._order.append(name)
        self._jobs[name] = (name, figures, arrays)
        self._waiting.append(name)
        self._pump()

    def results(self) -> dict[str, bytes]:
        """{name: PNG bytes} of every job, in the order given; stops the helper."""
        try:
            while self._waiting or self._at_helper is not None:
                self._pump()
                if self._waiting:  # the helper (when free) has taken the front; this process takes the back
                    name = self._waiting.pop()
                    self._done[name] = _render(*self._jobs[name])
                elif self._conn is not None:
                    self._conn.poll(0.5)
            return {name: self._done[name] for name in self._order}
        finally:
            self.close()

    def close(self) -> None:
        """Stops the helper (idempotent)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._process is not None:
            self._process.join(timeout=1.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join()
            self._process = None

    def _pump(self) -> None:
        """Receives what the helper sent, and hands it the next job when it is free."""
        if self._conn is None:
            return
        try:
            while self._conn.poll():
                message = self._conn.recv()
                if message[0] == "ready":
                    self._helper_ready = True
                elif message[0] == "png":
                    self._done[message[1]] = message[2]
                    self._at_helper = None
                else:  # "failed": drawn here, where its error (if any) reaches the caller
                    self._waiting.appendleft(message[1])
                    self._at_helper = None
            if self._helper_ready and self._at_helper is None and self._waiting:
                name = self._waiting.popleft()
                self._at_helper = name
                self._conn.send(self._jobs[name])
        except (OSError, EOFError):  # the helper is gone: the rest is drawn here
            if self._at_helper is not None:
                self._waiting.appendleft(self._at_helper)
                self._at_helper = None
            self.close()


def _serve(conn, parents_end) -> None:
    """The helper: imports the plotting, says ready, then draws each job it receives until the pipe closes."""
    parents_end.close()  # so that the pipe closes when the parent's end does
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        import wtp.report.plots  # noqa: F401  (the slow part, done while the parent computes)

        conn.send(("ready",))
        while True:
            try:
                name, figures, arrays = conn.recv()
            except EOFError:
                return
            try:
                conn.send(("png", name, _render(name, figures, arrays)))
            except Exception:  # noqa: BLE001  (the parent draws it again and sees the error)
                conn.send(("failed", name))
    except (OSError, EOFError):
        return
    finally:
        os._exit(0)  # nothing of the parent's (atexit handlers, buffers) runs twice
