"""The keyboard operator: a person at the terminal pushes the tool, in real time.

The keys (`key_help()` prints this table, built from the key maps below, when the session starts):

    w / s   +x / -x        i / k   about +x / -x
    a / d   +y / -y        j / l   about +y / -y
    r / f   +z / -z        u / o   about +z / -z
    m or space   mark this pose as significant
    t            re-tare the sensor (hands off, arm at rest)
    q or Esc     end the session (what was taught is kept)

A press pushes for PRESS_S; the terminal's key repeat keeps a held key pushing. While the arm
settles and the sensor is tared (the status line says "settling, hands off"), pushes are ignored:
a push then would be tared away as if it were the tool's weight.
Forces act at the TCP (the admittance's control point), along and about WORLD axes, so a key
translates or turns the tool without the other. The session runs at wall-clock pace; a status
line shows the TCP position, the contact wrench and the mode.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import tty

import numpy as np

from wtp.errors import WtpError
from wtp.operators.hand import HandCommand, WallClockPacer

PUSH_N = 15.0
TWIST_NM = 0.3
PRESS_S = 0.25
STATUS_EVERY_S = 0.1
FORCE_KEYS = {"w": (0, 1), "s": (0, -1), "a": (1, 1), "d": (1, -1), "r": (2, 1), "f": (2, -1)}
TORQUE_KEYS = {"i": (0, 1), "k": (0, -1), "j": (1, 1), "l": (1, -1), "u": (2, 1), "o": (2, -1)}
QUIT_KEYS = ("q", "\x1b")
MARK_KEYS = ("m", " ")


def key_help() -> str:
    """What a person at the terminal needs to know, from the key maps themselves."""
    def pair(keys: dict, axis: int, about: str) -> str:
        plus, minus = (k for sign in (1, -1) for k, v in keys.items() if v == (axis, sign))
        return f"{plus} / {minus}   {about}+{'xyz'[axis]} / -{'xyz'[axis]}"

    rows = [f"    {pair(FORCE_KEYS, axis, ''):<22}{pair(TORQUE_KEYS, axis, 'about ')}" for axis in range(3)]
    return "\n".join([
        f"Keys (a press pushes {PUSH_N:g} N along, or {TWIST_NM:g} N m about, a world axis for {PRESS_S:g} s; "
        f"hold a key to keep pushing):", *rows,
        "    m or space   mark this pose as significant",
        "    t            re-tare the sensor (hands off, arm at rest)",
        "    q or Esc     end the session (what was taught is kept)", ""])


class KeyboardOperator:
    """Reads keys without blocking from a terminal file descriptor and turns them into pushes.

    Args:
        session: the teach session (for the status line: compensator, mode).
        fd: the terminal to read (default: standard input); it is put in cbreak mode until `close`.
        status: a writable text stream for the status line (default: standard error).
    """

    end_reason = "operator"

    def __init__(self, session, fd: int | None = None, status=None):
        self.session = session
        self.fd = sys.stdin.fileno() if fd is None else fd
        if not os.isatty(self.fd):
            raise WtpError("the keyboard operator needs a terminal on standard input "
                           "(run wtp teach in a terminal, or use --operator scripted)")
        self.status = status or sys.stderr
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        self._force_until = np.zeros(3)
        self._force_sign = np.zeros(3)
        self._torque_until = np.zeros(3)
        self._torque_sign = np.zeros(3)
        self._force = np.zeros(3)
        self._torque = np.zeros(3)
        self._pacer = WallClockPacer()
        self._next_status = 0.0
        self.status.write(key_help() + "\n")

    def close(self) -> None:
        """Give the terminal back as it was."""
        termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
        self.status.write("\n")
        self.status.flush()

    def _keys(self) -> str:
        keys = ""
        while select.select([self.fd], [], [], 0)[0]:
            chunk = os.read(self.fd, 64)
            if not chunk:
                break
            keys += chunk.decode(errors="ignore")
        return keys

    def update(self, t: float, R_tcp, p_tcp, p_grasp, v_grasp, omega) -> HandCommand:
        """Keep wall-clock pace, read the keys, return the hand's wrench at the grasp (world axes)."""
        self._pacer.wait_until(t)
        mark, tare, done = None, False, False
        settling = t < self.session.settle_s
        for key in self._keys().lower():
            if settling and (key in FORCE_KEYS or key in TORQUE_KEYS):
                continue
            if key in FORCE_KEYS:
                axis, sign = FORCE_KEYS[key]
                self._force_until[axis], self._force_sign[axis] = t + PRESS_S, sign
            elif key in TORQUE_KEYS:
                axis, sign = TORQUE_KEYS[key]
                self._torque_until[axis], self._torque_sign[axis] = t + PRESS_S, sign
            elif key in MARK_KEYS:
                mark = ""
            elif key == "t":
                tare = True
            elif key in QUIT_KEYS:
                done = True
        np.multiply(self._force_sign, PUSH_N * (self._force_until > t), out=self._force)
        np.multiply(self._torque_sign, TWIST_NM * (self._torque_until > t), out=self._torque)
        # the push acts at the TCP: expressed at the grasp it carries the moment (p_tcp - p_grasp) x f
        torque_at_grasp = self._torque + np.cross(p_tcp - p_grasp, self._force)
        if t >= self._next_status:
            self._next_status = t + STATUS_EVERY_S
            self._print_status(t, p_tcp, settling)
        hands_on = bool(self._force.any() or self._torque.any())
        return HandCommand(self._force, torque_at_grasp, hands_on=hands_on, mark=mark, tare=tare, done=done)

    def _print_status(self, t: float, p_tcp, settling: bool) -> None:
        F_c = self.session.compensator.F_c
        self.status.write(
            f"\r t {t:6.1f} s | TCP {p_tcp[0]:+.3f} {p_tcp[1]:+.3f} {p_tcp[2]:+.3f} m | "
            f"contact {np.linalg.norm(F_c[:3]):5.1f} N {np.linalg.norm(F_c[3:]):4.2f} N m | "
            f"{self.session.mode.value}/{self.session.motion} | {'settling, hands off' if settling else 'guiding'} ")
        self.status.flush()


def keyboard_operator_factory(console=None):
    """For `TeachSession(operator_factory=...)`: a keyboard operator on this terminal."""
    def make(session) -> KeyboardOperator:
        return KeyboardOperator(session)
    return make
