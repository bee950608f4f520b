"""A plant that steps itself (a physics engine, a hardware-in-the-loop rig) in a sampled loop.

The sampled loop's continuous part is made of declarations integrated
between samples. An *external plant* is not a SymPy declaration: it keeps
its own state and advances it by ``step(dt, inputs)``. It joins the loop by
signal names, like any block: its ``inputs`` are continuous outputs of the
loop (the actuator's ``tau_R, tau_L``), its ``outputs`` are read by the
continuous blocks (posture error, metrics) and sampled by the discrete ones
(the sensors). Its outputs are loop states ``plant_<name>`` that change only
when it steps.

Between two samples the loop co-simulates: it steps the plant by at most
``plant.timestep`` with the continuous outputs at the start of the step,
then integrates the declared continuous states over the same interval with
the plant's outputs at its start, then reads the plant's new outputs. This
is first order in ``timestep`` (a zero-order hold of each side over one
plant step); choose ``timestep`` well below the sample time. It runs in the
Python driver (the plant is Python), never in machine code or the batch
engine.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

__all__ = ["ExternalPlant", "external_advance"]


class ExternalPlant:
    """What a sampled loop needs of a plant that steps itself (subclass it,
    or give any object with these members).

    Attributes
    ----------
    inputs : tuple of str
        The loop's continuous outputs it reads, e.g. ``("tau_R", "tau_L")``.
    outputs : tuple of str
        What it reports, e.g. ``("x", "y", "psi", "v", "psidot")`` (with
        ``theta_R, theta_L`` the encoders read its wheels).
    timestep : float
        Its longest step (s).
    """

    inputs: tuple = ()
    outputs: tuple = ()
    timestep: float = 1e-3

    def reset(self, state: Mapping[str, float]) -> None:
        """Start from the robot's ``x, y, psi, v, psidot`` (by name)."""
        raise NotImplementedError

    def step(self, dt: float, inputs: Sequence[float]) -> None:
        """Advance by ``dt`` (s) with ``inputs`` (ordered as :attr:`inputs`) held."""
        raise NotImplementedError

    def output(self) -> Sequence[float]:
        """The current outputs, ordered as :attr:`outputs`."""
        raise NotImplementedError


def check_plant(plant) -> None:
    """A TypeError or ValueError naming what an external plant lacks."""
    for name in ("inputs", "outputs", "timestep", "reset", "step", "output"):
        if not hasattr(plant, name):
            raise TypeError(f"plant: an external plant needs {name!r} (see ExternalPlant)")
    ts = plant.timestep
    if isinstance(ts, bool) or not (isinstance(ts, (int, float)) and 0 < ts < float("inf")):
        raise ValueError(f"plant.timestep = {ts!r} is invalid: must be a finite number > 0 (s)")
    for name in ("x", "y", "psi", "v", "psidot"):
        if name not in plant.outputs:
            raise ValueError(f"plant.outputs {list(plant.outputs)} lack {name!r}")


def external_advance(plant, base_advance, out, input_index, plant_index, n_outputs):
    """The sampled driver's ``advance`` with ``plant`` stepping itself
    (module doc); ``base_advance`` integrates the declared states,
    ``out`` gives the continuous outputs (``input_index`` of them feed the
    plant), ``plant_index`` are the loop states ``plant_<name>``."""

    def advance(t0, t1, y, p, sw, method, rtol, atol, step, mask, limit, calls, max_calls, work):
        buf = [0.0] * n_outputs
        t = t0
        tol = 1e-12 * max(1.0, abs(t1))
        while t < t1 - tol:
            h = min(plant.timestep, t1 - t)
            status = out(t, y, p, buf)
            if status:
                return status, t
            plant.step(h, [buf[i] for i in input_index])
            status, tf = base_advance(t, t + h, y, p, sw, method, rtol, atol, step, mask, limit,
                                      calls, max_calls, work)  # fmt: skip
            if status:
                return status, tf
            for i, value in zip(plant_index, plant.output()):
                y[i] = float(value)
            t = t + h
        return 0, t1

    return advance
