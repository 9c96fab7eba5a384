"""MuJoCo's C step functions for the compiled physics tick of wtp.cell.sim.

A control tick is two physics substeps with the servo between them: through the Python bindings,
that is nine calls and their glue, which cost more than the physics of this small model. The
tick's kernel calls the same functions of the same loaded library (libmujoco) directly, at their
addresses, with the model's and data's addresses (`call2`, `call3`, `call_skip`: compiled calls through a
function address, which numba caches, unlike ctypes objects). Where the library cannot be found
beside the bindings, `c_functions` returns None and the simulator steps through the bindings (the
same calls, in the same order).
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["c_functions", "call2", "call3", "call_skip", "can_collide", "skip_collisions_if_none_possible"]

_LIBRARY_PATTERNS = ("libmujoco.so.*", "libmujoco.so", "libmujoco*.dylib", "mujoco.dll")
_NAMES = ("mj_step1", "mj_step2", "mj_fullM", "mj_forwardSkip")
_functions: tuple[int, ...] | None = None
_looked = False


def _load() -> tuple[int, ...] | None:
    folder = os.path.dirname(mujoco.__file__)
    for pattern in _LIBRARY_PATTERNS:
        for path in sorted(glob.glob(os.path.join(folder, pattern))):
            try:
                library = ctypes.CDLL(path)
            except OSError:
                continue
            functions = [getattr(library, name, None) for name in _NAMES]
            if all(f is not None for f in functions):
                return tuple(ctypes.cast(f, ctypes.c_void_p).value for f in functions)
    return None


def c_functions() -> tuple[int, ...] | None:
    """The addresses of mj_step1, mj_step2, mj_fullM and mj_forwardSkip in the libmujoco the bindings
    use; None when it is not found (or the bindings give no addresses of models and data)."""
    global _functions, _looked
    if not _looked:
        _looked = True
        if hasattr(mujoco.MjModel, "_address") and hasattr(mujoco.MjData, "_address"):
            _functions = _load()
    return _functions


def can_collide(model: mujoco.MjModel) -> bool:
    """Whether any contact can arise in `model`: an explicit contact pair, a flex, or two geoms whose
    contype and conaffinity bits meet (MuJoCo's filter, before its same-body and parent exclusions)."""
    if model.npair or model.nflex:
        return True
    contype, conaffinity = model.geom_contype.astype(np.int64), model.geom_conaffinity.astype(np.int64)
    meets = (contype[:, None] & conaffinity[None, :]) != 0
    return bool(np.any(meets | meets.T) if model.ngeom > 1 else False)


def skip_collisions_if_none_possible(model: mujoco.MjModel) -> bool:
    """Turns MuJoCo's collision detection off (mjDSBL_CONTACT) when `can_collide` says no contact can arise;
    returns whether it did. It would find nothing, but its broad phase runs at every substep (on wtp's cell
    ~1 us of a tick's physics, measured in the teach loop); the dynamics are the same bit for bit."""
    if can_collide(model):
        return False
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return True


def _void_call(builder, address, argument_types, values) -> None:
    function_type = ir.FunctionType(ir.VoidType(), argument_types)
    builder.call(builder.inttoptr(address, function_type.as_pointer()), values)


@intrinsic
def call2(typingctx, function, a, b):
    """function(a, b) for a C function `void f(T*, U*)` at the address `function`; a, b 64-bit addresses."""

    def codegen(context, builder, signature, args):
        _void_call(builder, args[0], [ir.IntType(64)] * 2, list(args[1:]))
        return context.get_dummy_value()

    return types.void(function, a, b), codegen


@intrinsic
def call3(typingctx, function, a, b, c):
    """function(a, b, c) for a C function `void f(T*, U*, V*)` at the address `function`; 64-bit addresses."""

    def codegen(context, builder, signature, args):
        _void_call(builder, args[0], [ir.IntType(64)] * 3, list(args[1:]))
        return context.get_dummy_value()

    return types.void(function, a, b, c), codegen


@intrinsic
def call_skip(typingctx, function, model, data, skip_stage, skip_sensor):
    """mj_forwardSkip(model, data, skip_stage, skip_sensor) at the address `function` (the two ints as C ints)."""

    def codegen(context, builder, signature, args):
        address, m, d, stage, sensor = args
        i64, i32 = ir.IntType(64), ir.IntType(32)
        _void_call(builder, address, [i64, i64, i32, i32], [m, d, builder.trunc(stage, i32), builder.trunc(sensor, i32)])
        return context.get_dummy_value()

    return types.void(function, model, data, skip_stage, skip_sensor), codegen
