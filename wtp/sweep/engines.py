"""Where a study's cases run: local processes, or a dask.distributed cluster (`pip install 'wtp[cluster]'`).

An engine takes the cases (id, spec, case folder) and yields `(case id, row)` as each finishes, in any
order; a case interrupted on its worker yields nothing. `open_engine` connects (or starts) what the engine
needs and checks it before any case is submitted, so an unreachable `--address` is a WtpError up front.

- `local`: a process pool of `jobs` workers (fork of this process); a case writes its outputs straight into
  the study's folder.
- `dask`: `distributed.Client(address)` joins a running scheduler; without an address a `LocalCluster` of
  `jobs` worker processes (one thread each) is started and closed with the engine. The workers get the case
  as text and return the row, with the outputs zipped unless --figures-only (the client unpacks them).
"""

from __future__ import annotations

import importlib
import logging
import os
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Iterator

from wtp import __version__
from wtp.errors import WtpError
from wtp.names import SWEEP_ENGINES as ENGINES
from wtp.signals import die_with_parent
from wtp.sweep.case import CaseInterrupted, run_case

CONNECT_TIMEOUT_S = 5.0
STOP_GRACE_S = 5.0
WORKERS_TIMEOUT_S = 60.0
Task = tuple[str, dict, Path]  # case id, spec, the case's folder in the study's output


def check_engine(name: str, address: str | None) -> None:
    """WtpError when the engine's options cannot work whatever the cluster (an unknown or unsupported engine, an
    address for the local one, dask.distributed not installed): checked before the study's folder is made."""
    import importlib.util

    if name not in ENGINES:
        raise WtpError(f"--engine: unknown engine {name!r}; choose one of {', '.join(ENGINES)}")
    if name == "ray":
        raise WtpError("--engine ray: not supported by this wtp; use --engine dask (pip install 'wtp[cluster]')")
    if name == "local" and address is not None:
        raise WtpError("--address: only a cluster engine joins a cluster; add --engine dask")
    if name == "dask" and importlib.util.find_spec("distributed") is None:
        raise WtpError("--engine dask: dask.distributed is not installed (pip install 'wtp[cluster]')")


def open_engine(name: str, jobs: int, address: str | None) -> "LocalEngine | DaskEngine":
    """The engine, ready to run; WtpError when it cannot be had (not installed, unreachable, no wtp on workers)."""
    check_engine(name, address)
    if name == "local":
        return LocalEngine(jobs)
    return DaskEngine(jobs, address)


def _worker_signals() -> None:
    """Workers leave Ctrl-C to the parent (a teach session still ends cleanly on one: it installs its own
    handler), and die on SIGTERM (the parent's SIGTERM handler, inherited by the fork, is not theirs), which
    they also get when the sweep dies (SIGKILL): an orphan waited for cases for ever, holding OUT's lock."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    global _SWEEP_PID
    _SWEEP_PID = os.getppid()
    die_with_parent()


_SWEEP_PID: int | None = None
"""In a local worker, the sweep process that forked it."""


def _run_case_for_sweep(*args) -> dict:
    """`run_case` in a local worker, which ends after it when the sweep has died meanwhile: the SIGTERM that
    said so ended the case's teach at a tick, and the worker would then wait for the next case for ever."""
    try:
        return run_case(*args)
    finally:
        if os.getppid() != _SWEEP_PID:
            os._exit(1)


class LocalEngine:
    """`jobs` local worker processes; outputs are written in place."""

    name = "local"
    outputs_in_place = True

    def __init__(self, jobs: int):
        self.jobs = max(1, jobs)
        self._pool: ProcessPoolExecutor | None = None

    def describe(self) -> str:
        return f"local engine, {self.jobs} processes"

    def run(self, tasks: list[Task], figures: tuple[str, ...], figures_only: bool) -> Iterator[tuple[str, dict]]:
        if not tasks:
            return
        self._pool = ProcessPoolExecutor(max_workers=min(self.jobs, len(tasks)), initializer=_worker_signals)
        outputs = "none" if figures_only else "here"
        futures = {self._pool.submit(_run_case_for_sweep, spec, figures, outputs, str(folder)): case_id
                   for case_id, spec, folder in tasks}
        for future in as_completed(futures):
            try:
                yield futures[future], future.result()
            except CaseInterrupted:
                continue
            except Exception as error:  # the worker died (killed, out of memory): the case failed
                yield futures[future], engine_failure(error)

    def close(self, interrupted: bool = False) -> None:
        """Let the workers exit; interrupted: at once, pending cases cancelled, running ones killed (their
        folders are redone next run)."""
        if self._pool is None:
            return
        if not interrupted:
            self._pool.shutdown(wait=True)
            self._pool = None
            return
        processes = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:  # a teach or replay ends cleanly on SIGTERM, at its next tick
            process.join(timeout=STOP_GRACE_S)
            if process.is_alive():
                process.kill()
                process.join()
        self._pool = None


class DaskEngine:
    """A dask.distributed cluster: joined at `address`, or a LocalCluster of `jobs` workers started here."""

    name = "dask"
    outputs_in_place = False

    def __init__(self, jobs: int, address: str | None):
        try:
            import distributed
        except ImportError:
            raise WtpError("--engine dask: dask.distributed is not installed (pip install 'wtp[cluster]')") from None
        self.address = address
        self.cluster = None
        logging.getLogger("distributed").setLevel(logging.ERROR)
        try:
            if address is None:
                # the worker processes inherit an ignored SIGINT: Ctrl-C at the terminal reaches the whole
                # process group, and the workers' own handlers would print tracebacks; the client stops them
                previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
                try:
                    self.cluster = distributed.LocalCluster(n_workers=max(1, jobs), threads_per_worker=1,
                                                            processes=True, dashboard_address=None,
                                                            # no dashboard, but its HTTP server still listens:
                                                            # on a free local port, not on 8787 (another
                                                            # cluster's, or a warning when taken)
                                                            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                                            silence_logs=logging.ERROR)
                finally:
                    signal.signal(signal.SIGINT, previous)
                self.client = distributed.Client(self.cluster, timeout=f"{WORKERS_TIMEOUT_S}s")
            else:
                self.client = distributed.Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
        except Exception as error:  # OSError, TimeoutError, ValueError (a malformed address), ...
            self.close()
            where = (f"--address {address}: cannot reach a dask scheduler" if address
                     else "cannot start a local dask cluster")
            first = str(error).splitlines()[0] if str(error) else ""
            raise WtpError(f"{where} ({type(error).__name__}: {first})") from None
        try:
            self.client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
            versions = self.client.run(worker_warm_up)
        except Exception as error:
            self.close()
            raise WtpError(f"the dask cluster{f' at {address}' if address else ''} has no worker that runs wtp "
                           f"({type(error).__name__}: {error}); install wtp on every worker") from None
        self.workers = len(versions)
        self.versions = sorted(set(versions.values()))

    def describe(self) -> str:
        where = f"scheduler {self.address}" if self.address else "a local cluster"
        other = "" if self.versions == [__version__] else f"; NOT the wtp {__version__} here: results may differ"
        return f"dask engine, {where}, {self.workers} workers (wtp {', '.join(self.versions)}{other})"

    def run(self, tasks: list[Task], figures: tuple[str, ...], figures_only: bool) -> Iterator[tuple[str, dict]]:
        import distributed

        if not tasks:
            return
        futures = [self.client.submit(run_case, spec, figures, "none" if figures_only else "pack", None,
                                      key=f"wtp-case-{case_id}-{os.getpid()}", pure=False, retries=0)
                   for case_id, spec, _ in tasks]
        ids = {future.key: case_id for future, (case_id, _, _) in zip(futures, tasks)}
        self._futures = futures
        for future in distributed.as_completed(futures):
            try:
                row = future.result()
            except CaseInterrupted:
                continue
            except Exception as error:  # KilledWorker, a worker that lost its connection, ...
                row = engine_failure(error)
            future.release()
            yield ids[future.key], row

    def close(self, interrupted: bool = False) -> None:
        futures = getattr(self, "_futures", None)
        if interrupted and futures:
            try:
                self.client.cancel(futures, force=True)
            except Exception:  # the scheduler is gone already
                pass
        for thing in (getattr(self, "client", None), self.cluster):
            if thing is not None:
                try:
                    if thing is self.cluster:
                        thing.close(timeout=10)
                    else:
                        thing.close()
                except Exception:  # closing a cluster that did not start, or one already gone
                    pass
        self.cluster = None


def worker_warm_up() -> str:
    """Run on each worker before the cases: import what a case needs (fails there without wtp); its wtp version."""
    for module in ("wtp.teach.session", "wtp.replay.session", "wtp.report.build"):
        importlib.import_module(module)

    return __version__


def engine_failure(error: BaseException) -> dict:
    """The row of a case whose worker failed under it."""
    text = str(error).strip().splitlines()
    return {"status": "failed", "error": f"engine: {type(error).__name__}: {text[0] if text else ''}",
            "traceback": None, "ended_by": None, "seconds": None}
