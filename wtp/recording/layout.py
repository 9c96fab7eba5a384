"""The Foxglove layout shipped with wtp (`foxglove_layout.json` beside this module), built with foxglove-sdk's
`foxglove.layouts` so that it follows the app's layout format.

Panels: a 3D view in `world` following `tcp` (the robot from /scene on /tf, the taught path and
poses); the estimated contact force (/wrench/contact) against the simulator's truth
(/wrench/operator_truth, dashed), in ft_sensor axes [N]; each joint's speed as a fraction of its
limit (a user script divides |/joint_states.velocity| by the model's limits; 1 = at the limit).
`python -m wtp.recording.layout` writes the file again from the model's limits.
"""

from __future__ import annotations

from pathlib import Path

from wtp.files import write_text_atomic

LAYOUT_PATH = Path(__file__).with_name("foxglove_layout.json")
SPEED_TOPIC = "/wtp/joint_speed_ratio"
AXIS_COLORS = {"x": "#e6194b", "y": "#3cb44b", "z": "#4363d8"}


def _speed_script(velocity_limits) -> str:
    limits = ", ".join(repr(float(v)) for v in velocity_limits)
    return f"""// |joint velocity| / velocity limit per joint (1 = at the limit), from /joint_states; limits [rad/s] of
// the wtp model (robots/lwr4plus), written when the layout was generated.
import {{ Input }} from "./types.ts";

const LIMITS = [{limits}];

type Output = {{ joint1: number; joint2: number; joint3: number; joint4: number; joint5: number; joint6: number;
  joint7: number; limit: number }};

export const inputs = ["/joint_states"];
export const output = "{SPEED_TOPIC}";

export default function script(event: Input<"/joint_states">): Output {{
  const v = (event.message as {{ velocity: (number | null)[] }}).velocity;
  const ratio = (i: number) => Math.abs(v[i] ?? NaN) / LIMITS[i];
  return {{ joint1: ratio(0), joint2: ratio(1), joint3: ratio(2), joint4: ratio(3), joint5: ratio(4),
    joint6: ratio(5), joint7: ratio(6), limit: 1 }};
}}
"""


def layout_json(velocity_limits) -> str:
    """The layout as Foxglove JSON text."""
    import foxglove.layouts as fl

    three_d = fl.ThreeDeePanel(title="cell (follows tcp)", config=fl.ThreeDeeConfig(follow_tf="tcp", fixed_frame="world"))
    contact = [fl.PlotSeries(value=f"/wrench/contact.force.{axis}", label=f"contact f{axis} [N]",
                             color=AXIS_COLORS[axis]) for axis in "xyz"]
    truth = [fl.PlotSeries(value=f"/wrench/operator_truth.force.{axis}", label=f"truth f{axis} [N]",
                           color=AXIS_COLORS[axis], line_style="dashed") for axis in "xyz"]
    wrench_plot = fl.PlotPanel(title="contact force estimate vs the operator's true force (ft_sensor axes)",
                               config=fl.PlotConfig(paths=contact + truth, show_legend=True, y_axis_label="N"))
    speeds = [fl.PlotSeries(value=f"{SPEED_TOPIC}.joint{i}", label=f"joint{i}") for i in range(1, 8)]
    speeds.append(fl.PlotSeries(value=f"{SPEED_TOPIC}.limit", label="limit", color="#000000", line_style="dashed"))
    speed_plot = fl.PlotPanel(title="joint speed / limit", config=fl.PlotConfig(paths=speeds, show_legend=True,
                                                                                min_y_value=0.0, max_y_value=1.1))
    plots = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=wrench_plot),
                                                         fl.SplitItem(content=speed_plot)])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[fl.SplitItem(proportion=3, content=three_d),
                                                                         fl.SplitItem(proportion=2, content=plots)]),
                       user_scripts={"joint_speed_ratio": fl.UserScript(name="joint speed / limit",
                                                                       source_code=_speed_script(velocity_limits))})
    return layout.to_json() + "\n"


def write_layout(path: Path = LAYOUT_PATH) -> None:
    """Write the layout from the model's velocity limits."""
    from wtp.model.robot import JointLimits, compile_cell

    write_text_atomic(path, layout_json(JointLimits.from_model(compile_cell(None)).velocity))


if __name__ == "__main__":
    write_layout()
