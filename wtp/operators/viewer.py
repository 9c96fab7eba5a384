"""The MuJoCo viewer as the operator: where a display exists, drag the tool with the mouse.

In MuJoCo's viewer, double-click the tool to select it, then Ctrl + right-drag pulls it (a
force) and Ctrl + left-drag turns it (a torque). The viewer's perturbation becomes the
operator's hand: its wrench acts on the tool, the sensor measures it, and the admittance
follows. Space marks a pose, the window's close button ends the session. Runs in real time.

Without a display (no DISPLAY or WAYLAND_DISPLAY), it refuses with a clear error.
"""

from __future__ import annotations

import os

import numpy as np

from wtp.errors import WtpError
from wtp.operators.hand import HandCommand, WallClockPacer


def require_display() -> None:
    """Raise a clear error when there is no display for a window."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise WtpError("the MuJoCo viewer needs a display, and none is set (DISPLAY / WAYLAND_DISPLAY); "
                       "use --operator scripted or --operator keyboard")


class ViewerOperator:
    """A passive MuJoCo viewer on the session's simulator; the mouse drag is the hand."""

    end_reason = "operator"

    def __init__(self, session):
        require_display()
        import mujoco
        import mujoco.viewer

        self.mujoco = mujoco
        self.cell = session.cell
        self._marks: list[str] = []
        self.viewer = mujoco.viewer.launch_passive(self.cell.model, self.cell.data, key_callback=self._key)
        self._tool_body = self.cell.model.body("tool").id
        self._force = np.zeros(3)
        self._torque = np.zeros(3)
        self._pacer = WallClockPacer()

    def _key(self, keycode: int) -> None:
        if keycode == 32:  # space
            self._marks.append("")

    def update(self, t: float, R_tcp, p_tcp, p_grasp, v_grasp, omega) -> HandCommand:
        self._pacer.wait_until(t)
        self._force.fill(0.0)
        self._torque.fill(0.0)
        perturb = self.viewer.perturb
        if perturb.select == self._tool_body and perturb.active:
            wrench = np.zeros(6)
            data = self.cell.data
            saved = data.xfrc_applied[self._tool_body].copy()
            data.xfrc_applied[self._tool_body] = 0.0
            self.mujoco.mjv_applyPerturbForce(self.cell.model, data, perturb)
            wrench[:] = data.xfrc_applied[self._tool_body]
            data.xfrc_applied[self._tool_body] = saved
            # MuJoCo applies the drag at the body's centre of mass; express it at the grasp
            self._force[:] = wrench[:3]
            self._torque[:] = wrench[3:] + np.cross(data.xipos[self._tool_body] - p_grasp, wrench[:3])
        self.viewer.sync()
        mark = self._marks.pop(0) if self._marks else None
        return HandCommand(self._force, self._torque, hands_on=bool(self._force.any()), mark=mark,
                           done=not self.viewer.is_running())

    def close(self) -> None:
        self.viewer.close()


def viewer_operator_factory():
    """For `TeachSession(operator_factory=...)`: the viewer operator (checks for a display first)."""
    require_display()  # before anything is built
    return ViewerOperator
