"""The tick loops never wait for machine code: every kernel they call is loaded before their first tick.

numba loads a kernel from its cache (or compiles it) at the first call: 5-40 ms each, 14 of them,
which stalled a session's first ticks and the first tick after the tare by up to ~0.1 s. The
loop's owners (controller, cell, hand, log, recorder) load theirs when they are made
(`wtp.jit.prepare`). Only a fresh process shows what a first session loads, so each case runs
in one. The replay's loop is the part of `_replay` between its two `compile_seconds()` readings.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numba import njit

from wtp.jit import prepare

_WATCH_COMPILES = textwrap.dedent("""
    from numba.core import dispatcher

    in_loop, loaded = [False], []  # loaded: the kernels compiled or loaded from the cache while in_loop[0]
    compile_for = dispatcher.Dispatcher.compile
    def compile(self, signature):
        known = len(self.overloads)
        entry = compile_for(self, signature)
        if in_loop[0] and len(self.overloads) > known:
            loaded.append(f"{self.py_func.__module__}.{self.py_func.__qualname__}")
        return entry
    dispatcher.Dispatcher.compile = compile
""")

_PROBE = _WATCH_COMPILES + textwrap.dedent("""
    import json, sys, tempfile
    from pathlib import Path
    import wtp.teach.session as session_module
    from wtp.teach.scenario import load_scenario

    teach, finish = session_module.TeachSession._teach, session_module.TeachSession._finish
    def loop(self, *args, **kwargs):
        in_loop[0] = True
        return teach(self, *args, **kwargs)
    def after_loop(self, *args, **kwargs):
        in_loop[0] = False
        return finish(self, *args, **kwargs)
    session_module.TeachSession._teach, session_module.TeachSession._finish = loop, after_loop
    program, motion, compensation = sys.argv[1:4]
    session = session_module.TeachSession(load_scenario(program), compensation=compensation, motion=motion)
    result = session.run(Path(tempfile.mkdtemp()))
    print(json.dumps({"loaded": loaded, "ended_by": result.ended_by, "duration_s": result.summary["duration_s"]}))
""")

_EVERY_STEP = """format = 1
name = "every_step"
tool = "hollow_cylinder"
seed = 3

[[steps]]
action = "move"
offset_m = [0.05, 0.0, -0.03]
turn_deg = [0.0, 0.0, 15.0]
duration_s = 0.6

[[steps]]
action = "mark"
label = "here"

[[steps]]
action = "hold"
duration_s = 0.3

[[steps]]
action = "push"
force_N = [0.0, 6.0, 0.0]
duration_s = 0.3

[[steps]]
action = "release"
duration_s = 0.3

[[steps]]
action = "tare"
duration_s = 0.6

[[steps]]
action = "release"
duration_s = 0.2
"""


@pytest.mark.parametrize("motion, compensation", [("command", "full"), ("kalman", "static"), ("reference", "none")])
def test_no_kernel_is_loaded_inside_the_tick_loop(tmp_path, motion, compensation):
    program = tmp_path / "every_step.toml"
    program.write_text(_EVERY_STEP)
    run = subprocess.run([sys.executable, "-c", _PROBE, str(program), motion, compensation], capture_output=True,
                         text=True, cwd=tmp_path, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    outcome = json.loads(run.stdout.strip().splitlines()[-1])
    assert outcome["ended_by"] == "script" and outcome["duration_s"] > 2.3  # the whole script ran
    assert outcome["loaded"] == []


_REPLAY_PROBE = _WATCH_COMPILES + textwrap.dedent("""
    import json, sys
    from pathlib import Path
    import wtp.replay.session as replay_session

    seconds = replay_session.compile_seconds
    def loop_edge():  # read once before the loop's first tick and once after its last
        in_loop[0] = not in_loop[0]
        return seconds()
    replay_session.compile_seconds = loop_edge
    result = replay_session.run_replay(Path(sys.argv[1]), timing=sys.argv[2])
    print(json.dumps({"loaded": loaded, "ticks": int(result.time_s.shape[0])}))
""")


@pytest.mark.parametrize("timing", ["toppra", "recorded"])
def test_no_kernel_is_loaded_inside_the_replay_loop(tmp_path, timing):
    program = tmp_path / "every_step.toml"
    program.write_text(_EVERY_STEP)
    taught = subprocess.run([sys.executable, "-m", "wtp.cli", "teach", str(program), "--out", str(tmp_path / "run")],
                            capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert taught.returncode == 0, taught.stderr[-2000:]
    run = subprocess.run([sys.executable, "-c", _REPLAY_PROBE, str(tmp_path / "run"), timing], capture_output=True,
                         text=True, cwd=tmp_path, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    outcome = json.loads(run.stdout.strip().splitlines()[-1])
    assert outcome["ticks"] > 400 and outcome["loaded"] == []


def test_prepare_loads_the_signature_a_call_then_uses():
    @njit
    def kernel(a, scale, *rest):
        return a[0] * scale + len(rest)

    arguments = (np.arange(3.0), 2.0, np.zeros((2, 2)), True)
    prepare(kernel, *arguments)
    assert len(kernel.overloads) == 1
    assert kernel(*arguments) == 2.0
    assert len(kernel.overloads) == 1  # the call found the prepared code
    prepare(kernel, np.arange(3.0)[::2], 2.0)  # another layout, no rest: another signature
    assert len(kernel.overloads) == 2
