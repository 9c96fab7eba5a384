"""Parameter studies (`programs/studies/*.toml`, format 1): a base program, axes to vary, figures to collect.

```toml
format = 1
name = "zoo_compensation"
description = "..."
program = "pick_and_place"        # the base program: a bare name (programs/NAME.toml) or a path
                                  #   (relative paths: from the study file's folder, else the working folder)
figures = ["compensation.force_error_rms_N", "teach.hold_drift_mm"]   # report.json dotted keys, one column each

[sample]                          # optional
kind = "grid"                     # grid: every combination of the axes' values (default)
                                  # random: `n` cases, each axis drawn independently with `seed`
n = 20                            # random only: number of cases
seed = 0                          # random only: seed of the draw

[axes]                            # each axis: a list of values, or a range
tool = ["gripper", "zoo/drill", "my_tools/x.toml"]        # tool files (bare: tools/NAME.toml; zoo/NAME: tools/zoo/)
"teach.compensation" = ["static", "full"]
"admittance.mass_scale" = { min = 0.5, max = 8.0, n = 5, log = true }   # grid: n values from min to max;
                                                                         # random: drawn in [min, max]

[expect]                          # optional: thresholds over the study; `wtp sweep` exits 1 when one falls short
"compensation.force_error_rms_N" = { max = 0.8, of = "every" }   # of: every (default) | median | mean | max | min
                                                                 #     of the cases that ran
failed_cases = { max = 0 }        # cases whose run raised an error
```

The axes (every other name is an error):

| axis | values | what it changes |
|---|---|---|
| `program` | program names or paths | the base program itself (e.g. a gentle and a brisk script) |
| `tool` | tool names or paths | the tool file the program uses (the tool mounted and the one the controller knows) |
| `tool.mass_scale` | number > 0 | that tool's mass and inertia (and their uncertainty bounds) times this |
| `tool.com_offset_m` | [dx, dy, dz] | added to that tool's centre of mass [m, tool frame] |
| `seed` | integer >= 0 | the program's seed (sensor and encoder noise), also the replay's |
| `admittance.mass_scale`, `admittance.damping_scale` | number > 0 | Lambda_d, D_d (the program's, else the paper's) times this |
| `sensor.noise_scale` | number >= 0 | the sensor's white noise (the program's, else the default) times this |
| `SECTION.KEY` | as the program format takes it | any key of the program's `[teach]`, `[true_tool]`, `[admittance]`, `[safety]`, `[sensor]`, `[encoder]`, `[hand]`, `[replay]` tables, e.g. `"teach.motion" = ["kalman", "reference"]`, `"replay.timing" = ["toppra", "ruckig"]`, `"sensor.offset" = [[...6...], [...6...]]` |

Ranges: `{min, max, n, log = false}` in a grid (n values, evenly or log-spaced; integers for `seed`);
`{min, max, log = false}` in a random sample (uniform, or log-uniform; integers for `seed`). Each case is
validated as a program before anything runs: a value the program format refuses names the axis.

A case is shipped as text: the program with the case's values written in (tomli-w), and its tool file
(also as text, edited when `tool.*` axes apply). It is replayed as its program's `[replay]` says, with the
program's seed. Nothing in it names a path of
the submitting machine, so a worker elsewhere runs it as it is. The case's id is a digest of that text:
a case whose program, tool or settings change is a new case.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from wtp.config import (check_keys, is_number, parse_toml, read_array, read_bound, read_header, read_string, read_table,
                        read_toml, refuse_other_kind, require, resolve_named_file, short)
from wtp.control.admittance import PAPER_DAMPING, PAPER_MASS
from wtp.cell.sensor import FTSensorParams
from wtp.errors import ConfigError
from wtp.files import read_input_text
from wtp.model.tool import tool_from_dict
from wtp.paths import NOT_PROGRAMS, PROGRAMS_DIR, TOOLS_DIR
from wtp.report.checks import FIGURE_KEYS, check_expect_keys, check_figure_name
from wtp.teach.scenario import scenario_from_dict

FORMAT_VERSION = 1
STUDIES_DIR = PROGRAMS_DIR / "studies"
SAMPLE_KINDS = ("grid", "random")
AGGREGATES = ("every", "median", "mean", "max", "min")
PROGRAM_SECTIONS = ("teach", "true_tool", "admittance", "safety", "sensor", "encoder", "hand", "replay")
DERIVED_AXES = ("program", "tool", "tool.mass_scale", "tool.com_offset_m", "seed", "admittance.mass_scale",
                "admittance.damping_scale", "sensor.noise_scale")
CASE_FILE_PROGRAM = "program.toml"
CASE_FILE_TOOL = "tool.toml"
FAILED_CASES = "failed_cases"
MAX_CASES = 20_000
_TOP_KEYS = ("format", "name", "description", "program", "figures", "sample", "axes", "expect")


@dataclass(frozen=True)
class Case:
    """One run of the study: its values per axis and what a worker needs (`spec`, JSON-able text only)."""

    index: int
    id: str
    values: dict[str, Any]
    spec: dict

    @property
    def seed(self) -> int:
        return self.spec["seed"]


@dataclass(frozen=True)
class Study:
    """A study file, validated; `cases` are built (and each checked as a program) on load."""

    name: str
    source: str
    description: str
    axes: dict[str, list]
    figures: tuple[str, ...]
    expect: dict[str, dict]
    sample: str
    cases: tuple[Case, ...] = field(repr=False)


def load_study(path: str | Path) -> Study:
    """A study from its file (or a bare name resolved in programs/studies/); ConfigError names file and key."""
    p = resolve_named_file(path, STUDIES_DIR, "study")
    return study_from_dict(read_toml(p), p)


def study_from_dict(data: dict, path: Path) -> Study:
    src = str(path)
    refuse_other_kind(data, src, "study")
    name = read_header(data, _TOP_KEYS, src, FORMAT_VERSION)
    figures = _read_figures(require(data, "figures", src, ""), src)
    sample = read_table(data.get("sample", {}), src, "sample")
    check_keys(sample, ("kind", "n", "seed"), src, "sample")
    kind = read_string(sample.get("kind", "grid"), src, "sample.kind")
    if kind not in SAMPLE_KINDS:
        raise ConfigError(src, "sample.kind", f"{kind!r} is not one of {', '.join(SAMPLE_KINDS)}")
    if kind == "grid" and ("n" in sample or "seed" in sample):
        raise ConfigError(src, "sample", "n and seed belong to a random sample (kind = \"random\")")
    axes_table = read_table(data.get("axes", {}), src, "axes")
    base = _read_program_source(require(data, "program", src, ""), path, src, "program")
    if kind == "grid":
        axes = {axis: _grid_values(axis, spec, src) for axis, spec in axes_table.items()}
        count = math.prod(len(values) for values in axes.values())
        if count > MAX_CASES:
            raise ConfigError(src, "axes", f"the grid has {count} cases; at most {MAX_CASES} (split the study, or "
                                           f"sample it: [sample] kind = \"random\")")
        combos = [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())] if axes else [{}]
    else:
        n = sample.get("n")
        if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= MAX_CASES):
            raise ConfigError(src, "sample.n", f"expected an integer from 1 to {MAX_CASES}, got {short(n)}")
        seed = sample.get("seed", 0)
        if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
            raise ConfigError(src, "sample.seed", f"expected a non-negative integer, got {short(seed)}")
        for axis in axes_table:
            _axis_kind(axis, src)
        rng = np.random.default_rng(seed)
        combos = [{axis: _draw(axis, spec, rng, src) for axis, spec in axes_table.items()} for _ in range(n)]
        axes = {axis: sorted({json.dumps(c[axis]) for c in combos}) for axis in axes_table}
        axes = {axis: [json.loads(v) for v in values] for axis, values in axes.items()}
    for figure in figures:
        if figure in axes or figure in ("case", "seed", "status", "error"):
            raise ConfigError(src, "figures", f"{figure!r} is also the name of a column (an axis or case field)")
    builder = _CaseBuilder(src, path, base)
    builder.spec({}, blame="program")  # the base program as it is, first
    for axis, values in axes.items():  # each value alone first, so that a refusal names its axis
        for value in values:
            builder.spec({axis: value}, blame=f"axes.{axis}")
    cases = []
    seen: dict[str, int] = {}
    for index, values in enumerate(combos):
        spec = builder.spec(values)
        case_id = _digest(spec)
        if case_id in seen:
            raise ConfigError(src, "axes", f"cases {seen[case_id]} and {index} are the same run "
                                           f"({_describe(values)}): a duplicate value, or a random draw that repeats")
        seen[case_id] = index
        cases.append(Case(index=index, id=case_id, values=values, spec=spec))
    return Study(name=name, source=src, description=read_string(data.get("description", ""), src, "description"),
                 axes=axes, figures=figures, expect=_read_expect(data.get("expect", {}), figures, src),
                 sample=kind, cases=tuple(cases))


# --------------------------------------------------------------------------------------------
# Axes and their values
# --------------------------------------------------------------------------------------------

def _axis_kind(axis: str, src: str) -> str:
    """'derived' (handled here) or 'program' (written into the program's table, checked by its reader)."""
    if axis in DERIVED_AXES:
        return "derived"
    section, _, key = axis.partition(".")
    if section in PROGRAM_SECTIONS and key and "." not in key:
        return "program"
    raise ConfigError(src, f"axes.{axis}", f"unknown axis; valid: {', '.join(DERIVED_AXES)}, or SECTION.KEY of "
                                           f"the program's [{'], ['.join(PROGRAM_SECTIONS)}] tables")


def _check_value(axis: str, value: object, src: str, key: str) -> Any:
    """A derived axis's value, type-checked (program keys are checked by the program reader)."""
    def fail(expected: str):
        raise ConfigError(src, key, f"expected {expected}, got {short(value)}")

    if axis in ("program", "tool"):
        if not isinstance(value, str) or not value:
            fail("a file name (string)")
    elif axis == "seed":
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
            fail("a non-negative integer")
    elif axis == "tool.com_offset_m":
        read_array(value, (3,), src, key)
    elif axis in ("tool.mass_scale", "admittance.mass_scale", "admittance.damping_scale"):
        if not (is_number(value) and math.isfinite(value) and value > 0):
            fail("a positive number")
    elif axis == "sensor.noise_scale":
        if not (is_number(value) and math.isfinite(value) and value >= 0):
            fail("a number >= 0")
    return value


def _range(spec: dict, src: str, key: str, keys: tuple[str, ...]) -> tuple[float, float, bool]:
    check_keys(spec, keys, src, key)
    low = float(read_array(require(spec, "min", src, key), (), src, f"{key}.min"))
    high = float(read_array(require(spec, "max", src, key), (), src, f"{key}.max"))
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise ConfigError(src, f"{key}.log", "expected true or false")
    if high < low:
        raise ConfigError(src, key, f"max {high:g} is below min {low:g}")
    if log and low <= 0:
        raise ConfigError(src, f"{key}.min", "a log range needs min > 0")
    return low, high, log


def _grid_values(axis: str, spec: object, src: str) -> list:
    key = f"axes.{axis}"
    kind = _axis_kind(axis, src)
    if isinstance(spec, dict):
        low, high, log = _range(spec, src, key, ("min", "max", "n", "log"))
        n = require(spec, "n", src, key)
        if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= MAX_CASES):  # before any value exists
            raise ConfigError(src, f"{key}.n", f"expected an integer from 1 to {MAX_CASES} (a study's most cases), "
                                               f"got {short(n)}")
        values = (np.geomspace(low, high, n) if log else np.linspace(low, high, n)).tolist()
        if axis == "seed":
            values = sorted({int(round(v)) for v in values})
        values = [float(f"{v:.12g}") if isinstance(v, float) else v for v in values]
    elif isinstance(spec, list) and spec:
        values = _check_plain(spec, src, key)
    else:
        raise ConfigError(src, key, f"expected a non-empty list of values or a range {{min, max, n}}, "
                                    f"got {short(spec)}")
    if kind == "derived":
        values = [_check_value(axis, v, src, f"{key}[{i}]") for i, v in enumerate(values)]
    return values


def _draw(axis: str, spec: object, rng: np.random.Generator, src: str) -> Any:
    key = f"axes.{axis}"
    if isinstance(spec, list) and spec:
        value = _check_plain(spec, src, key)[int(rng.integers(len(spec)))]
    elif isinstance(spec, dict):
        low, high, log = _range(spec, src, key, ("min", "max", "log"))
        if axis == "seed":
            value = int(rng.integers(int(math.ceil(low)), int(math.floor(high)) + 1))
        else:
            u = float(rng.uniform(math.log(low), math.log(high)) if log else rng.uniform(low, high))
            value = float(f"{(math.exp(u) if log else u):.12g}")
    else:
        raise ConfigError(src, key, f"expected a non-empty list of values or a range {{min, max}}, got {short(spec)}")
    return _check_value(axis, value, src, key) if axis in DERIVED_AXES else value


def _describe(values: dict) -> str:
    return ", ".join(f"{k} = {json.dumps(v)}" for k, v in values.items()) or "no axes"


def _plain(value: object) -> bool:
    """A value a case can carry: finite numbers, strings, booleans, and lists or tables of them."""
    if isinstance(value, (str, bool, int)):
        return True
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list):
        return all(_plain(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in value.items())
    return False


def _check_plain(values: list, src: str, key: str) -> list:
    for i, value in enumerate(values):
        if not _plain(value):
            raise ConfigError(src, f"{key}[{i}]", f"expected finite numbers, strings, booleans or lists or tables of "
                                                  f"them, got {short(value)}")
    return values


# --------------------------------------------------------------------------------------------
# Building a case: the program and tool text with the case's values written in
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Source:
    """A program or tool file read for the study: where it is, its parsed content and its text."""

    path: Path
    data: dict
    text: str


def _read_program_source(value: object, study_path: Path, src: str, key: str) -> _Source:
    name = read_string(value, src, key)
    return _read_source(name, study_path, PROGRAMS_DIR, "program", src, key)


def _read_source(name: str, study_path: Path, folder: Path, what: str, src: str, key: str) -> _Source:
    """A bare NAME in `folder` (or zoo/NAME below it), else a path from the study's folder or the working folder."""
    p = Path(name)
    try:
        if p.suffix == "" and not p.is_absolute() and (folder / f"{name}.toml").is_file():
            p = folder / f"{name}.toml"
        elif not p.is_absolute() and (study_path.parent / p).is_file():
            p = study_path.parent / p
        else:
            p = resolve_named_file(p, folder, what, NOT_PROGRAMS if what == "program" else None)
        text = read_input_text(p)
        data = parse_toml(text, p)
        refuse_other_kind(data, str(p), what)
    except ConfigError as error:
        raise ConfigError(src, key, f"{error.path}: {error.problem}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(src, key, f"{p}: cannot read ({getattr(error, 'strerror', None) or error})") from None
    return _Source(path=p.resolve(), data=data, text=text)


class _CaseBuilder:
    """Turns a case's axis values into its spec; every program and tool it writes is validated."""

    def __init__(self, src: str, study_path: Path, base: _Source):
        self.src, self.study_path, self.base = src, study_path, base
        self._sources: dict[tuple[str, str], _Source] = {}
        self._checked: set[str] = set()

    def _source(self, kind: str, name: str, key: str) -> _Source:
        if (kind, name) not in self._sources:
            folder, what = (PROGRAMS_DIR, "program") if kind == "program" else (TOOLS_DIR, "tool")
            self._sources[kind, name] = _read_source(name, self.study_path, folder, what, self.src, key)
        return self._sources[kind, name]

    def spec(self, values: dict, blame: str = "axes") -> dict:
        """The case's spec; a refusal names the key `blame` and the values set."""
        program = self._source("program", values["program"], blame) if "program" in values else self.base
        data = copy.deepcopy(program.data)
        tool = self._program_tool(program, values.get("tool"), blame)
        tool_data = copy.deepcopy(tool.data)
        for axis, value in values.items():
            if axis in ("program", "tool"):
                continue
            if axis == "seed":
                data["seed"] = value
            elif axis == "tool.mass_scale":
                _scale_tool_mass(tool_data, value)
            elif axis == "tool.com_offset_m":
                if "com_m" in tool_data and isinstance(tool_data["com_m"], list) and len(tool_data["com_m"]) == 3:
                    tool_data["com_m"] = [float(c) + float(d) for c, d in zip(tool_data["com_m"], value)]
            elif axis in ("admittance.mass_scale", "admittance.damping_scale", "sensor.noise_scale"):
                _scale_program_vector(data, axis, value)
            else:
                section, _, key = axis.partition(".")
                table = data.setdefault(section, {})
                if not isinstance(table, dict):
                    raise ConfigError(self.src, blame, f"the program's {section} is not a table")
                table[key] = value
        tool_text = tool.text if tool_data == tool.data else tomli_w.dumps(tool_data)
        data["tool"] = CASE_FILE_TOOL
        program_text = tomli_w.dumps(data)
        where = f" ({_describe(values)})" if values else ""
        key = program_text + "\0" + tool_text
        if key not in self._checked:
            try:
                tool_from_dict(tomllib.loads(tool_text), CASE_FILE_TOOL)
                scenario_from_dict(tomllib.loads(program_text), Path(CASE_FILE_PROGRAM))
            except ConfigError as error:
                raise ConfigError(self.src, blame, f"{error.key or error.path}: {error.problem}{where}") from None
            self._checked.add(key)
        seed = data.get("seed", 0)
        return {"program_name": str(data.get("name", "")), "program_text": program_text, "tool_text": tool_text,
                "seed": int(seed)}

    def _program_tool(self, program: _Source, tool_name: str | None, blame: str) -> _Source:
        if tool_name is not None:
            return self._source("tool", tool_name, blame)
        name = program.data.get("tool")
        if not isinstance(name, str):
            raise ConfigError(self.src, blame, f"{program.path}: tool: expected a tool name or path")
        p = Path(name)
        if p.suffix and not p.is_absolute() and (program.path.parent / p).is_file():
            name = str(program.path.parent / p)
        return self._source("tool", name, blame)


def _scale_tool_mass(tool: dict, factor: float) -> None:
    """Mass, inertia and their uncertainty bounds times `factor` (the COM stays: the same shape, denser)."""
    def scaled(x):
        return [scaled(v) for v in x] if isinstance(x, list) else float(x) * factor if is_number(x) else x

    for table, keys in ((tool, ("mass_kg",)), (tool.get("inertia"), ("about_com_kgm2", "ixx", "iyy", "izz", "ixy",
                                                                     "ixz", "iyz")),
                        (tool.get("uncertainty"), ("mass_kg", "inertia_kgm2"))):
        if isinstance(table, dict):
            for k in keys:
                if k in table:
                    table[k] = scaled(table[k])


def _scale_program_vector(data: dict, axis: str, factor: float) -> None:
    section, key = {"admittance.mass_scale": ("admittance", "mass"),
                    "admittance.damping_scale": ("admittance", "damping"),
                    "sensor.noise_scale": ("sensor", "noise_std")}[axis]
    defaults = {"mass": PAPER_MASS, "damping": PAPER_DAMPING, "noise_std": tuple(FTSensorParams().noise_std)}
    table = data.setdefault(section, {})
    if isinstance(table, dict):
        base = table.get(key, list(defaults[key]))
        table[key] = [float(v) * factor for v in base] if isinstance(base, list) else base


def _digest(spec: dict) -> str:
    return "c" + hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:12]


# --------------------------------------------------------------------------------------------
# Figures and the study's [expect]
# --------------------------------------------------------------------------------------------

def _read_figures(value: object, src: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise ConfigError(src, "figures", f"expected a non-empty list of report.json keys, got {short(value)}")
    for i, figure in enumerate(value):
        if not isinstance(figure, str) or not figure or any(not part for part in figure.split(".")):
            raise ConfigError(src, f"figures[{i}]", f"expected a dotted report.json key, got {short(figure)}")
        check_figure_name(figure, FIGURE_KEYS, "FIGURE_KEYS", src, f"figures[{i}]")  # before hours of cases
    if len(set(value)) != len(value):
        raise ConfigError(src, "figures", "a figure is listed twice")
    return tuple(value)


def _read_expect(value: object, figures: tuple[str, ...], src: str) -> dict[str, dict]:
    expect = read_table(value, src, "expect")
    out = {}
    for key, bound in expect.items():
        where = f"expect.{key}"
        checked = read_bound(bound, src, where, extra_keys=("of",))
        if key != FAILED_CASES and key not in figures:
            raise ConfigError(src, where, f"not one of the study's figures ({', '.join(figures)}) nor {FAILED_CASES}")
        of = bound.get("of", "every")
        if key == FAILED_CASES and "of" in bound:
            raise ConfigError(src, f"{where}.of", "failed_cases is a count: no `of`")
        if of not in AGGREGATES:
            raise ConfigError(src, f"{where}.of", f"{short(of)} is not one of {', '.join(AGGREGATES)}")
        out[key] = {**checked, "of": of}
    check_expect_keys({key: bound for key, bound in out.items() if key != FAILED_CASES}, src)
    return out


def check_study(study: Study, rows: list[dict]) -> list[str]:
    """One line per study-level [expect] threshold that the rows fall short of; [] when all hold."""
    failures = []
    ran = [r for r in rows if r.get("status") == "ok"]
    for key, bound in study.expect.items():
        if key == FAILED_CASES:
            value, what = float(sum(1 for r in rows if r.get("status") == "failed")), FAILED_CASES
            values = [(value, what)]
        else:
            numbers = [(r.get(key), r["case"]) for r in ran]
            bad = [case for v, case in numbers if not (is_number(v) and math.isfinite(v))]
            if bad or not numbers:
                failures.append(f"{key}: no number in {len(bad)} of {len(numbers)} cases that ran"
                                + (f" (e.g. {bad[0]})" if bad else ""))
                continue
            xs = np.array([v for v, _ in numbers], dtype=float)
            if bound["of"] == "every":
                values = [(float(v), f"{key} of case {case}") for v, case in numbers]
            else:
                values = [(float(getattr(np, bound["of"])(xs)), f"{bound['of']} {key}")]
        for side in ("max", "min"):
            if side not in bound:
                continue
            short_of = [(v, what) for v, what in values
                        if (side == "max" and not v <= bound[side]) or (side == "min" and not v >= bound[side])]
            if short_of:
                v, what = short_of[0]
                more = f" (and {len(short_of) - 1} more cases)" if len(short_of) > 1 else ""
                failures.append(f"{what} = {v:.6g}, {side} {bound[side]:g}{more}")
    return failures


def shipped_studies() -> list[Path]:
    """Every programs/studies/*.toml, sorted by name."""
    return sorted(STUDIES_DIR.glob("*.toml"))


