"""The shipped Foxglove layout: generated from the model, and every topic it plots is one wtp records."""

import json
import re

from wtp.model.robot import JointLimits, compile_cell
from wtp.recording.channels import TEACH_CHANNELS
from wtp.recording.layout import LAYOUT_PATH, SPEED_TOPIC, layout_json


def test_shipped_layout_is_the_generated_one():
    """foxglove_layout.json equals what `python -m wtp.recording.layout` writes from today's model limits."""
    limits = JointLimits.from_model(compile_cell(None)).velocity
    assert LAYOUT_PATH.read_text() == layout_json(limits)


def test_layout_panels_use_recorded_topics():
    """The 3D panel follows tcp in world; the plots read /wrench/contact, /wrench/operator_truth and the speed script
    (fed by /joint_states, with the model's limits), all channels of teach.mcap."""
    layout = json.loads(LAYOUT_PATH.read_text())
    text = LAYOUT_PATH.read_text()
    panels = re.findall(r'"panelType":"(\w+)"', text)
    assert sorted(panels) == ["Plot", "Plot", "ThreeDee"]
    assert '"followTf":"tcp"' in text and '"fixedFrame":"world"' in text
    topics = {spec.topic for spec in TEACH_CHANNELS}
    paths = re.findall(r'"value":"([^"]+)"', text)
    for path in paths:
        topic = path.split(".")[0]
        assert topic in topics or topic == SPEED_TOPIC, path
    assert {"/wrench/contact", "/wrench/operator_truth"} <= {p.split(".")[0] for p in paths}
    script = layout["userScripts"]["joint_speed_ratio"]["sourceCode"]
    assert 'inputs = ["/joint_states"]' in script
    limits = JointLimits.from_model(compile_cell(None)).velocity
    written = [float(v) for v in re.search(r"LIMITS = \[([^\]]*)\]", script).group(1).split(",")]
    assert written == limits.tolist()
