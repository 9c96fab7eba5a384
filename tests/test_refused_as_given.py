"""Refused values are shown as given (wtp.config.as_given).

- A program's settle_s, a step's duration_s, script_tolerance_*, and [safety]'s speed cap and workspace walls
  were shown rounded (%g): `settle_s = 60.0000001` was refused with "at most 60 s, got 60".
"""

import pytest

from wtp.errors import ConfigError
from wtp.teach.scenario import load_scenario

PROGRAM = """format = 1
name = "given"
tool = "hollow_cylinder"
{tables}
[[steps]]
action = "hold"
duration_s = {duration}
"""


@pytest.mark.parametrize("tables, duration, key, shown", [
    ("[teach]\nsettle_s = 60.0000001", "0.1", "teach.settle_s", "got 60.0000001"),
    ("", "3600.0000001", "steps[0].duration_s", "got 3600.0000001"),
    ("[teach]\nscript_tolerance_mm = 1000.0000001", "0.1", "teach.script_tolerance_mm", "got 1000.0000001"),
    ("[safety]\ntcp_speed_max_m_s = 2.0000001", "0.1", "safety.tcp_speed_max_m_s", "2.0000001 m/s is above 2 m/s"),
    ("[safety]\nworkspace_max_m = [2.5000001, 0.8, 1.3]", "0.1", "safety.workspace_max_m", "x = 2.5000001 m is"),
])
def test_a_refused_value_just_past_its_bound_is_shown_as_given(tmp_path, tables, duration, key, shown):
    """One ConfigError naming the file and the key, the value as written (not rounded onto the bound)."""
    path = tmp_path / "given.toml"
    path.write_text(PROGRAM.format(tables=tables, duration=duration))
    with pytest.raises(ConfigError) as refused:
        load_scenario(path)
    message = str(refused.value)
    assert str(path) in message and key in message and shown in message, message

