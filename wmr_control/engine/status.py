"""What a generated function's status code means (one description for the
block loop, the fused loop and the batch engine)."""

from __future__ import annotations

import math

from symbolic.program import FIRST_STAGE_CODE
from wmr_control.core.errors import SimulationError

__all__ = ["describe_status", "program_view", "status_error"]


def describe_status(status: int, module, labels) -> tuple[str, str | None]:
    """``(message, signal)`` of a generated function's non-zero status:
    a failed guard, a division by zero in a stage, or a non-finite result
    (``labels`` name the results)."""
    if 0 < status < FIRST_STAGE_CODE:
        return tuple(module.GUARDS[status - 1])
    if status >= FIRST_STAGE_CODE:
        stage = module.STAGES[status - FIRST_STAGE_CODE]
        return (
            f"the {stage} cannot be evaluated (a division by zero, an overflow, or a "
            "value outside a function's domain)",
            stage,
        )
    return "non-finite result", labels[-1 - status]


def status_error(
    status: int, t: float, module, labels, state_labels=(), xs=(), out=()
) -> SimulationError:
    """The :class:`SimulationError` of a status code; ``labels`` name the
    function's results, ``state_labels``/``xs`` the state it was given and
    ``out`` its output buffer (a failed guard's quantity is ``out[0]``)."""
    message, signal = describe_status(status, module, labels)
    if 0 < status < FIRST_STAGE_CODE and len(out) and "{value" in message:
        message = message.format(value=out[0])
    if status < 0:
        bad = [lbl for lbl, v in zip(state_labels, xs) if not math.isfinite(v)]
        message = f"non-finite state {bad}" if bad else f"non-finite value of {signal}"
    return SimulationError(message, time=t, signal=signal)


def program_view(program):
    """What :func:`describe_status` reads of a generated function, from its
    :class:`~symbolic.program.Program`: its guards and stage names."""
    import types

    return types.SimpleNamespace(
        GUARDS=[(g.message, g.signal) for g in program.guards],
        STAGES=[s.name for s in program.stages],
    )
