"""The generated C controller inside a sampled loop (``implementation="c"``).

The loop's ``update`` computes the sensors and the sampled signals; the C
library (:func:`wmr_control.loop.controller.c_controller`, compiled from
the same discrete program) then computes the controller's outputs and next
state from them, and its values replace the Python controller's in what
the update writes (held torques, next states, outputs). So the torques the
plant gets and the controller's state are C's; the Python values serve
only as the layout.
"""

from __future__ import annotations

from wmr_control.core.errors import SimulationError

__all__ = ["c_update"]


def _index(labels, wanted) -> list[int]:
    position = {label: i for i, label in enumerate(labels)}
    return [position[w] for w in wanted]


def c_update(loop, update, values):
    """``update(t, x, p, out)`` with the controller's part computed by
    ``loop._c`` (a :class:`wmr_control.engine.ccode.CController`)."""
    ctrl, dp, d = loop._c, loop._c.dp, loop.definition
    params = ctrl.params({k: values.values[k] for k in dp.defaults()})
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
    states = _index(d.state_labels, dp.state_labels)
    nxt = _index(labels, [f"{s}[k+1]" for s in dp.state_labels])
    outs = [outputs_at + i for i in _index(d.discrete_outputs, dp.output_labels)]
    held = [f"pending_{h}[k+1]" if d.delay else f"hold_{h}" for h in d.held]
    torques = _index(labels, held)
    from_c = _index(dp.output_labels, d.held)

    def run(t, x, p, out):
        status = update(t, x, p, out)
        if status:
            return status
        u = [float(out[i]) for i in sources]
        code, y, x1 = ctrl.evaluate(params, [float(x[i]) for i in states], u)
        if code:
            from wmr_control.loop.controller import describe_c_status

            message, signal = describe_c_status(dp, code)
            raise SimulationError(f"C controller: {message}", time=float(t), signal=signal)
        for i, j in zip(nxt, range(len(x1))):
            out[i] = x1[j]
        for i, j in zip(outs, range(len(y))):
            out[i] = y[j]
        for i, j in zip(torques, from_c):
            out[i] = y[j]
        return 0

    return run
