"""`python -m wtp.bench sweep`: cases per minute of a study, local engine vs dask, and each engine's overhead.

The study (default: the shipped zoo_compensation) is cut to `cases` cases spread evenly over it and run
`--figures-only` into a temporary folder, once per engine and run. Printed per engine (median over runs):
start-up (pool or cluster ready, a cluster's workers with wtp imported), cases per minute once running, the
time inside a case (mean, median), and the overhead per case: the wall time
of the running phase times the workers, minus the time the cases spent inside `run_case`, per case (what
the engine costs beyond the work: shipping, scheduling, a fresh worker's imports).
"""

from __future__ import annotations

import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

from wtp.errors import WtpError


def sweep(study_name: str = "zoo_compensation", cases: int = 8, jobs: int = 2, runs: int = 1,
          engines: tuple[str, ...] = ("local", "dask")) -> dict[str, dict[str, float]]:
    """Times the study on each engine; prints and returns {engine: {startup_s, cases_per_min, overhead_s, ...}}."""
    from wtp.sweep.run import run_sweep
    from wtp.sweep.study import load_study

    study = load_study(study_name)
    if cases < 1:
        raise WtpError("--cases must be >= 1")
    step = max(1, len(study.cases) // cases)
    study = dataclasses.replace(study, cases=study.cases[::step][:cases], expect={})
    print(f"sweep benchmark: {len(study.cases)} of the {study.name} cases (every {step}th), --jobs {jobs}, "
          f"--figures-only, {runs} run(s) per engine")
    results = {}
    for engine in engines:
        samples = []
        for run in range(runs):
            ready = {}
            with tempfile.TemporaryDirectory(prefix="wtp-bench-sweep-") as out:
                start = time.perf_counter()
                result = run_sweep(study, Path(out), engine=engine, jobs=jobs, figures_only=True, summary=False,
                                   on_start=lambda todo, done, e: ready.setdefault("t", time.perf_counter()))
                end = time.perf_counter()
            failed = [r for r in result.rows if r["status"] != "ok"]
            if failed:
                raise WtpError(f"{len(failed)} cases failed on the {engine} engine, e.g. {failed[0]['error']}")
            running = end - ready["t"]
            inside = sum(r["seconds"] for r in result.rows)
            samples.append({"startup_s": ready["t"] - start, "cases_per_min": 60 * len(result.rows) / running,
                            "case_s": inside / len(result.rows),
                            "case_median_s": statistics.median(r["seconds"] for r in result.rows),
                            "overhead_s": (running * min(jobs, len(result.rows)) - inside) / len(result.rows)})
            print(f"  {engine} run {run + 1}: start-up {samples[-1]['startup_s']:.1f} s, "
                  f"{samples[-1]['cases_per_min']:.1f} cases/min, {samples[-1]['case_s']:.1f} s inside a case "
                  f"(median {samples[-1]['case_median_s']:.1f} s), "
                  f"overhead {samples[-1]['overhead_s']:.2f} s per case")
        results[engine] = {key: statistics.median(s[key] for s in samples) for key in samples[0]}
    print(f"{'engine':<8} {'start-up [s]':>13} {'cases/min':>10} {'case mean [s]':>14} {'case median [s]':>16} "
          f"{'overhead/case [s]':>18}")
    for engine, r in results.items():
        print(f"{engine:<8} {r['startup_s']:>13.1f} {r['cases_per_min']:>10.1f} {r['case_s']:>14.1f} "
              f"{r['case_median_s']:>16.1f} {r['overhead_s']:>18.2f}")
    return results
