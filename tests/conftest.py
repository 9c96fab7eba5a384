"""Shared fixtures: the shipped tools and cells with an ideal (noiseless) sensor, built once per session."""

import numpy as np
import pytest

from wtp.cell.sensor import EncoderParams, FTSensorParams
from wtp.cell.sim import Cell, SimParams
from wtp.model.tool import load_tool


@pytest.fixture(scope="session")
def cylinder():
    return load_tool("hollow_cylinder")


@pytest.fixture(scope="session")
def gripper():
    return load_tool("gripper")


@pytest.fixture(params=["hollow_cylinder", "gripper"], scope="session")
def any_tool(request):
    return load_tool(request.param)


def ideal_params(seed: int = 0) -> SimParams:
    """Simulation settings with a perfect sensor and perfect encoders."""
    return SimParams(sensor=FTSensorParams.ideal(), encoder=EncoderParams.ideal(), seed=seed)


def ideal_cell(tool) -> Cell:
    return Cell(tool, ideal_params())


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# pick_and_place's first move, then a hold far longer than any test waits: a signal always lands mid-session
LONG_SESSION = """format = 1
name = "long_session"
tool = "hollow_cylinder"
[[steps]]
action = "move"
position_m = [0.45, -0.22, 0.20]
rpy_deg = [180.0, 15.0, 160.0]
duration_s = 3.5
[[steps]]
action = "mark"
label = "pick"
[[steps]]
action = "hold"
duration_s = 600.0
"""
