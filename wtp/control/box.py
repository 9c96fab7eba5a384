"""The TCP's caps and the workspace box on a reference twist: how much of it the inversion may keep this tick.

Towards a wall the reference TCP moves no faster than it can brake to a stop there (sqrt(2 a d)), and no
more than the room in one tick; an axis already past its wall allows motion back inside only.

The inversion's kernel (wtp.control.ik) compiles these into itself, and numba's on-disk cache keys a kernel on
its own module's file only: after editing this file in a checkout, delete wtp/control/__pycache__/ik.* (an install
writes every file anew, so it recompiles).
"""

from __future__ import annotations

import math

from wtp.jit import kernel

__all__ = ["ROUNDING_M", "beyond_box", "box_scale", "cap_scale", "towards_wall"]

ROUNDING_M = 1e-12
"""A motion [m] over a tick below this is rounding, not motion: the box does not stop the arm for it."""


@kernel
def cap_scale(twist, speed_max, angular_speed_max):
    """The largest factor <= 1 that keeps the twist's linear and angular speeds within their caps."""
    speed = math.sqrt(twist[0] ** 2 + twist[1] ** 2 + twist[2] ** 2)
    angular = math.sqrt(twist[3] ** 2 + twist[4] ** 2 + twist[5] ** 2)
    scale = 1.0
    if speed > speed_max:
        scale = speed_max / speed
    if angular > angular_speed_max:
        scale = min(scale, angular_speed_max / angular)
    return scale


@kernel
def beyond_box(stop, twist, dt, workspace_min, workspace_max):
    """How far [m] stop + v dt is past the box on its worst axis (0 inside)."""
    beyond = 0.0
    for i in range(3):
        end = stop[i] + twist[i] * dt
        beyond = max(beyond, workspace_min[i] - end, end - workspace_max[i])
    return beyond


@kernel
def towards_wall(room, two_brake, dt):
    """The fastest TCP speed [m/s] towards a wall `room` [m] away that still stops there: sqrt(2 a room), and no
    more than the room in one tick (0 at or past the wall)."""
    if room <= 0.0:
        return 0.0
    return min(math.sqrt(room * two_brake), room / dt)


@kernel
def box_scale(stop, twist, dt, workspace_min, workspace_max, two_brake):
    """The largest factor s <= 1 with s v no faster towards each wall than `towards_wall` allows from `stop`.

    Axes where `stop` is already outside allow motion back inside only (s = 0 otherwise).
    """
    scale = 1.0
    for i in range(3):
        v = twist[i]
        if abs(v) * dt < ROUNDING_M:  # a rounding-level speed (1e-13 m/s past a wall left by the slide) is no motion
            continue
        if v < 0.0:
            scale = min(scale, towards_wall(stop[i] - workspace_min[i], two_brake, dt) / -v)
        elif v > 0.0:
            scale = min(scale, towards_wall(workspace_max[i] - stop[i], two_brake, dt) / v)
    return max(scale, 0.0)
