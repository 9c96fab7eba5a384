"""Random set-ups for property tests: plausible tools up to the arm's payload, start poses near the limits."""

import tomllib

import numpy as np

from wtp.model.tool import tool_from_dict


def _numbers(values) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in values) + "]"


def random_tool_toml(rng: np.random.Generator, name: str = "random") -> str:
    """A tool file: a uniform box of 0.2-7 kg, its centre of mass up to ~0.1 m off the sensor, random mount and TCP."""
    return f"""format = 1
name = "{name}"
mass_kg = {rng.uniform(0.2, 7.0):.6g}
com_m = {_numbers([*rng.uniform(-0.05, 0.05, size=2), rng.uniform(0.0, 0.1)])}
[geometry]
shape = "box"
size_m = {_numbers(rng.uniform(0.03, 0.25, size=3))}
[mount]
position_m = {_numbers([0.0, 0.0, rng.uniform(0.0, 0.03)])}
rpy_deg = {_numbers(rng.uniform(-30, 30, size=3))}
[tcp]
position_m = {_numbers([*rng.uniform(-0.05, 0.05, size=2), rng.uniform(0.05, 0.3)])}
[grasp]
position_m = {_numbers([*rng.uniform(-0.05, 0.05, size=2), rng.uniform(0.02, 0.15)])}
"""


def random_tool(rng: np.random.Generator, name: str = "random"):
    return tool_from_dict(tomllib.loads(random_tool_toml(rng, name)), name)


def random_start(rng: np.random.Generator, lower: np.ndarray, upper: np.ndarray, home: np.ndarray) -> np.ndarray:
    """Joints about home, with 0-3 of them at (or a hair inside) their margins [lower, upper]."""
    q = np.clip(home + rng.normal(scale=0.4, size=home.shape), lower, upper)
    for i in rng.choice(home.shape[0], size=int(rng.integers(0, 4)), replace=False):
        inside = float(rng.choice([0.0, rng.uniform(0.0, 0.02)]))
        q[i] = upper[i] - inside if rng.random() < 0.5 else lower[i] + inside
    return q
