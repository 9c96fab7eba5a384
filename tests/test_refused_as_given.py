"""Refused values are shown as given (wtp.config.as_given), and the run-id check reads within the input bound.

- A program's settle_s, a step's duration_s, script_tolerance_*, and [safety]'s speed cap and workspace walls
  were shown rounded (%g): `settle_s = 60.0000001` was refused with "at most 60 s, got 60".
- `run_id_of` (the check that a folder's files are from one run) read a file whole whatever its length.
"""

import pytest

from wtp.errors import ConfigError, WtpError
from wtp.teach.outputs import run_id_of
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


def test_the_run_id_check_holds_a_session_file_to_the_input_bound(tmp_path):
    """A teach.json of 65 MB (its JSON, then nothing): refused naming the file and the bound, not read whole."""
    path = tmp_path / "teach.json"
    path.write_text('{"run_id": "abc"}')
    with open(path, "r+b") as f:
        f.truncate(65 * 2**20)
    with pytest.raises(WtpError) as refused:
        run_id_of(path)
    assert str(path) in str(refused.value) and "65 MB long" in str(refused.value) \
        and "at most 64 MB" in str(refused.value)
