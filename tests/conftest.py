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
