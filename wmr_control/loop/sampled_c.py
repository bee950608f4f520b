"""The generated C controller inside a sampled loop (``implementation="c"``).

The loop's ``update`` computes the sensors and the sampled signals; the C
library (:func:`wmr_control.loop.controller.c_controller`, compiled from
the same discrete program) then computes the controller's outputs and next
state from them, and its values replace the Python controller's in what
the update writes (held torques, next states, outputs). So the torques the
plant gets and the controller's state are C's; the Python values serve
only as the layout. The loop's update runs the stages of the controller's
discrete program (:class:`wmr_control.engine.hybrid.HybridDefinition`), so
the two agree to the bit.
"""

from __future__ import annotations

from dataclasses import dataclass

from wmr_control.core.errors import SimulationError

__all__ = ["Wiring", "c_update", "wiring"]


def _index(labels, wanted) -> list[int]:
    position = {label: i for i, label in enumerate(labels)}
    return [position[w] for w in wanted]


@dataclass(frozen=True)
class Wiring:
    """Where the controller's program reads and writes in the loop.

    Attributes
    ----------
    inputs : list of int
        Per input of the program (``dp.input_labels``): its entry in what
        the loop's ``update`` writes (a measurement, a sampled signal).
    states : list of int
        Per state of the program: its entry in the loop state.
    next_states, outputs : list of int
        Entries of ``update``'s results that hold the program's next state
        and its outputs.
    torques : list of int
        Entries of the held (or pending) torques, fed from the program's
        outputs ``held``.
    held : list of int
        Those outputs (indices in ``dp.output_labels``).
    """

    inputs: list
    states: list
    next_states: list
    outputs: list
    torques: list
    held: list


def wiring(d, dp) -> Wiring:
    """The :class:`Wiring` of the controller program ``dp`` (a
    :class:`~wmr_control.engine.discrete.DiscreteProgram`) in the sampled
    loop ``d`` (a :class:`~wmr_control.engine.hybrid.HybridDefinition`)."""
    labels = d.update_labels
    outputs_at = len(labels) - len(d.sampled) - len(d.discrete_outputs)
    sources = []
    for name in dp.input_labels:
        if f"meas_{name}" in d.discrete_outputs:
            sources.append(outputs_at + d.discrete_outputs.index(f"meas_{name}"))
        elif name in d.sampled:
            sources.append(labels.index(f"sampled_{name}"))
        else:
            sources.append(outputs_at + d.discrete_outputs.index(name))
    held = [f"pending_{h}[k+1]" if d.delay else f"hold_{h}" for h in d.held]
    return Wiring(
        inputs=sources,
        states=_index(d.state_labels, dp.state_labels),
        next_states=_index(labels, [f"{s}[k+1]" for s in dp.state_labels]),
        outputs=[outputs_at + i for i in _index(d.discrete_outputs, dp.output_labels)],
        torques=_index(labels, held),
        held=_index(dp.output_labels, d.held),
    )


def c_update(loop, update, values):
    """``update(t, x, p, out)`` with the controller's part computed by
    ``loop._c`` (a :class:`wmr_control.engine.ccode.CController`)."""
    ctrl, dp = loop._c, loop._c.dp
    params = ctrl.params({k: values.values[k] for k in dp.defaults()})
    w = wiring(loop.definition, dp)

    def run(t, x, p, out):
        status = update(t, x, p, out)
        if status:
            return status
        u = [float(out[i]) for i in w.inputs]
        code, y, x1 = ctrl.evaluate(params, [float(x[i]) for i in w.states], u)
        if code:
            from wmr_control.loop.controller import describe_c_status

            message, signal = describe_c_status(dp, code)
            raise SimulationError(f"C controller: {message}", time=float(t), signal=signal)
        for i, v in zip(w.next_states, x1):
            out[i] = v
        for i, v in zip(w.outputs, y):
            out[i] = v
        for i, j in zip(w.torques, w.held):
            out[i] = y[j]
        return 0

    return run
