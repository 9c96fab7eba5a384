"""`python -m wtp.bench live`: what `wtp teach --live` costs the loop: real-time factor with and without it.

Sessions are interleaved (plain, live with nobody connected, live with a Foxglove client subscribed to
every channel and reading, in another process), `runs` of each, on one CPU like `bench teach`; the
figure is the median real-time factor of each kind and the slow-down against plain. Needs the
`websockets` package (the test extra) for the client.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

LIVE_OVERHEAD_TARGET = 0.05
SUBPROTOCOL = "foxglove.sdk.v1"


class FoxgloveClient:
    """A Foxglove WebSocket client in a thread: subscribes to every advertised channel, counts messages per topic
    (`read=False`: stops reading once subscribed, a stalled client)."""

    def __init__(self, url: str, read: bool = True):
        from websockets.sync.client import connect

        self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10, legacy=True)
        self.topics: dict[int, str] = {}
        self.counts: dict[str, int] = {}
        self.first: dict[str, dict] = {}
        self.last: dict[str, dict] = {}
        self.subscribed = threading.Event()
        self.read = read
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                message = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # the server went away
                return
            if isinstance(message, str):
                self._control(json.loads(message))
                if self.subscribed.is_set() and not self.read:
                    return
                continue
            opcode, subscription, _ = struct.unpack_from("<BIQ", message)
            if opcode == 1 and subscription in self.topics:
                topic = self.topics[subscription]
                self.counts[topic] = self.counts.get(topic, 0) + 1
                self.last[topic] = json.loads(message[13:])
                self.first.setdefault(topic, self.last[topic])

    def _control(self, data: dict) -> None:
        if data.get("op") != "advertise":
            return
        subscriptions = []
        for channel in data["channels"]:
            subscription = len(self.topics) + 1
            self.topics[subscription] = channel["topic"]
            subscriptions.append({"id": subscription, "channelId": channel["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
        self.subscribed.set()

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=5)
        self.ws.close()


def _client_process(port: int) -> subprocess.Popen:
    code = ("import sys, time; from wtp.bench.live import FoxgloveClient; "
            f"c = FoxgloveClient('ws://127.0.0.1:{port}'); c.subscribed.wait(10); print('ready', flush=True); "
            "sys.stdin.read(); c.close(); print(sum(c.counts.values()), flush=True)")
    process = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    if process.stdout.readline().strip() != "ready":
        raise RuntimeError("the benchmark's Foxglove client did not connect")
    return process


def live(runs: int = 5, program: str = "pick_and_place") -> dict[str, float]:
    """Median real-time factor of teach sessions without --live, with it and no client, with a reading client."""
    from wtp.recording.live import live_view
    from wtp.teach.scenario import load_scenario
    from wtp.teach.session import TeachSession

    scenario = load_scenario(program)
    kinds = ("plain", "live, no client", "live, client reading")
    factors: dict[str, list[float]] = {kind: [] for kind in kinds}
    shares: dict[str, list[float]] = {kind: [] for kind in kinds}
    cpu_shares: dict[str, list[float]] = {kind: [] for kind in kinds}
    spent: list[list[float]] = []
    dt = TeachSession(scenario).dt
    due_s = _due_cost_s()
    cpus = os.sched_getaffinity(0)
    try:
        for run in range(runs):
            for kind in kinds:
                session = TeachSession(scenario)
                view = client = None
                if kind != "plain":
                    os.sched_setaffinity(0, cpus)  # the client process may use any CPU
                    view = live_view(session.cell.model, port=0)
                    if kind == "live, client reading":
                        client = _client_process(view.port)
                        time.sleep(0.3)
                    session.live = view
                    view.publish = _timed(view.publish, spent)
                os.sched_setaffinity(0, {min(cpus)})
                try:
                    with tempfile.TemporaryDirectory() as out:
                        summary = session.run(Path(out)).summary
                        factor = summary["realtime_factor"]
                finally:
                    if client is not None:
                        received = client.communicate("", timeout=30)[0].strip()
                    if view is not None:
                        view.close()
                factors[kind].append(factor)
                if view is not None:
                    ticks = summary["duration_s"] / dt
                    wall_in, cpu_in = spent.pop()
                    loop_wall = summary["duration_s"] / factor
                    shares[kind].append((wall_in + ticks * due_s) / loop_wall)
                    cpu_shares[kind].append((cpu_in + ticks * due_s) / loop_wall)
                extra = (f", {view.published} ticks published; due() and publish() took {100 * shares[kind][-1]:.2f} % "
                         f"of the loop's wall time ({100 * cpu_shares[kind][-1]:.2f} % as the loop thread's CPU time, "
                         "preemption left out)") if view is not None else ""
                extra += f", client got {received} messages" if client is not None else ""
                print(f"run {run + 1}/{runs} {kind}: {factor:.1f}x real time{extra}")
    finally:
        os.sched_setaffinity(0, cpus)
    result = {kind: float(np.median(values)) for kind, values in factors.items()}
    result.update({f"{kind} share": float(np.median(values)) for kind, values in shares.items() if values})
    result.update({f"{kind} cpu share": float(np.median(values)) for kind, values in cpu_shares.items() if values})
    print(f"teach {program}, median of {runs} interleaved runs, loop on CPU {min(cpus)}:")
    for kind in kinds:
        slowdown = 1 - result[kind] / result["plain"]
        print(f"  {kind:22s} {result[kind]:.1f}x real time" +
              ("" if kind == "plain" else f"  ({100 * slowdown:+.1f} % slower by the real-time factors; the live "
                                          f"view's own calls took {100 * result[kind + ' share']:.2f} % of the loop's "
                                          f"wall time, {100 * result[kind + ' cpu share']:.2f} % as CPU time; target "
                                          f"<= {100 * LIVE_OVERHEAD_TARGET:.0f} %)"))
    return result


def _timed(function, spent: list[list[float]]):
    """`function`, adding the wall time and this thread's CPU time of each call [s] to spent[-1] (per session)."""
    spent.append([0.0, 0.0])

    def timed(*args, **kwargs):
        start, start_cpu = time.perf_counter(), time.thread_time()
        try:
            return function(*args, **kwargs)
        finally:
            spent[-1][0] += time.perf_counter() - start
            spent[-1][1] += time.thread_time() - start_cpu
    return timed


def _due_cost_s(calls: int = 200_000) -> float:
    """Wall time of one LiveView.due() [s] (a clock read and a comparison), median of 5 batches."""
    from wtp.recording.live import LiveView

    view = LiveView.__new__(LiveView)
    view._next_s = float("inf")
    batches = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(calls):
            view.due()
        batches.append((time.perf_counter() - start) / calls)
    return float(np.median(batches))
