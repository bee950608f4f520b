"""Errors raised during a simulation, with the time and the signal."""

from __future__ import annotations

__all__ = ["SimulationError"]


class SimulationError(RuntimeError):
    """Numerical trouble in a simulation: a singular denominator, a diverging
    state, a solver failure.

    Attributes
    ----------
    time : float or None
        Simulation time (s) where it happened.
    signal : str or None
        The signal or block concerned.
    """

    def __init__(self, message: str, *, time: float | None = None, signal: str | None = None):
        where = []
        if time is not None:
            where.append(f"t = {time:.6g} s")
        if signal is not None:
            where.append(f"signal {signal!r}")
        super().__init__(f"{message} ({', '.join(where)})" if where else message)
        self.time = time
        self.signal = signal
