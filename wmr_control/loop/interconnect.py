"""``control.interconnect`` with the blocks evaluated once each, in sorted order.

python-control's ``InterconnectedSystem`` finds its internal signals by
repeated passes: every pass calls every block's output function, until the
signals stop changing, so a chain of *k* feed-through blocks costs about
*k* + 1 calls of *every* block per right-hand-side evaluation. Simulink and
Modelica tools instead *sort* the blocks: a block whose outputs depend only on
its state (no direct feed-through) is evaluated first, then each feed-through
block once, after the blocks that feed it.

:func:`sorted_interconnect` builds the same ``InterconnectedSystem`` (same
signals, states, ``params``; it works with ``input_output_response`` and
everything else) whose static-signal computation follows that sorted order.
Linear interconnections are returned as python-control builds them
(``LinearICSystem``). The default path of this project does not use this
module at all: :func:`wmr_control.loop.closed_loop.closed_loop` with
``fused=True`` (the default of ``run_scenario``) is one generated system.

A block declares that it has no feed-through with the attribute
``direct_feedthrough = False``; a block with ``outfcn=None`` or without inputs
has none either. The result is identical to python-control's (tested).
"""

from __future__ import annotations

import sys as _sys

import control as ct
import numpy as np

__all__ = ["SortedInterconnectedSystem", "sorted_interconnect", "has_feedthrough"]

#: python-control's own ``interconnect`` (kept even if a test suite replaces
#: ``control.interconnect`` by :func:`sorted_interconnect`).
_STOCK_INTERCONNECT = _sys.modules["control.nlsys"].interconnect  # ct.nlsys is the factory


def has_feedthrough(sys: ct.NonlinearIOSystem) -> bool:
    """Whether the outputs of ``sys`` may depend on its inputs."""
    declared = getattr(sys, "direct_feedthrough", None)
    if declared is not None:
        return bool(declared)
    if sys.ninputs == 0:
        return False
    return getattr(sys, "outfcn", True) is not None


class SortedInterconnectedSystem(ct.InterconnectedSystem):
    """An ``InterconnectedSystem`` whose blocks are evaluated in sorted order.

    Signals are found by Gauss–Seidel passes in topological order: each block
    is evaluated with the newest values of its inputs, and, after the first
    pass, only when those inputs changed. On an acyclic diagram the first pass
    gives the answer; a block that declares ``weak_inputs`` (inputs on which
    the outputs other blocks need do not depend, such as a controller's
    diagnostics that use a measured acceleration) is sorted as if those inputs
    were absent and re-evaluated once they are known. A genuine algebraic loop
    raises ``RuntimeError`` like python-control.
    """

    def set_connect_map(self, connect_map) -> None:
        super().set_connect_map(connect_map)
        self._sorted_plan = None
        self._evaluation_plan()

    def set_input_map(self, input_map) -> None:
        super().set_input_map(input_map)
        self._sorted_plan = None
        self._evaluation_plan()

    def _evaluation_plan(self):
        plan = getattr(self, "_sorted_plan", None)
        if plan is not None:
            return plan
        slices, si, ii, oi = [], 0, 0, 0
        for sys in self.syslist:
            slices.append(
                (
                    slice(si, si + sys.nstates),
                    slice(ii, ii + sys.ninputs),
                    slice(oi, oi + sys.noutputs),
                )
            )
            si, ii, oi = si + sys.nstates, ii + sys.ninputs, oi + sys.noutputs
        feed = [has_feedthrough(s) for s in self.syslist]
        n = len(self.syslist)
        # Which of each block's outputs (as global output indices) depend on its inputs.
        ft_out = []
        for i, sys in enumerate(self.syslist):
            start = slices[i][2].start
            if not feed[i]:
                ft_out.append(set())
                continue
            declared = getattr(sys, "feedthrough_outputs", None)
            labels = sys.output_labels if declared is None else declared
            ft_out.append({start + sys.output_labels.index(lbl) for lbl in labels})
        # Blocks with some state-only outputs are evaluated first too (with the
        # inputs as they are), so that those outputs are known to every block.
        prologue = [i for i in range(n) if not feed[i] or len(ft_out[i]) < self.syslist[i].noutputs]
        depends = [set() for _ in range(n)]
        for j, sys in enumerate(self.syslist):
            weak = set(getattr(sys, "weak_inputs", ()))
            strong = [k for k, lbl in enumerate(sys.input_labels) if lbl not in weak]
            rows = self.connect_map[slices[j][1], :][strong, :]
            read = set(np.flatnonzero(np.any(rows != 0, axis=0)).tolist())
            depends[j] = {i for i in range(n) if feed[i] and read & ft_out[i]}
        order, done = [], set()
        pending = [i for i in range(n) if feed[i]]
        while pending:
            ready = [j for j in pending if depends[j] - {j} <= done] or pending[:1]
            for j in ready:
                order.append(j)
                done.add(j)
                pending.remove(j)
        rows = [
            (self.connect_map[slices[j][1], :], self.input_map[slices[j][1], :]) for j in range(n)
        ]
        self._sorted_plan = (prologue, order, slices, feed, rows)
        return self._sorted_plan

    def _compute_static_io(self, t, x, u):
        prologue, order, slices, feed, rows = self._evaluation_plan()
        ninputs, noutputs = self.connect_map.shape
        ylist = np.zeros(noutputs + ninputs)
        ulist = self.input_map @ u
        youts = ylist[:noutputs]
        used = {}
        syslist = self.syslist
        for j in prologue:
            s_x, s_u, s_y = slices[j]
            youts[s_y] = syslist[j]._out(t, x[s_x], ulist[s_u]).reshape(-1)
        for j in order:
            s_x, s_u, s_y = slices[j]
            conn, inmap = rows[j]
            ulist[s_u] = used[j] = conn @ youts + inmap @ u
            youts[s_y] = syslist[j]._out(t, x[s_x], ulist[s_u]).reshape(-1)
        for _ in range(len(order) + 1):
            changed = False
            for j in order:
                s_x, s_u, s_y = slices[j]
                conn, inmap = rows[j]
                new = conn @ youts + inmap @ u
                if not np.array_equal(new, used[j]):
                    ulist[s_u] = used[j] = new
                    youts[s_y] = syslist[j]._out(t, x[s_x], new).reshape(-1)
                    changed = True
            if not changed:
                break
        else:
            raise RuntimeError("algebraic loop detected")
        ulist = self.connect_map @ youts + self.input_map @ u
        ylist[noutputs:] = ulist
        return ulist, ylist


def sorted_interconnect(syslist, *args, **kwargs) -> SortedInterconnectedSystem:
    """``control.interconnect`` whose result evaluates its blocks in sorted order.

    Takes exactly the arguments of :func:`control.interconnect`.
    """
    sys = _STOCK_INTERCONNECT(syslist, *args, **kwargs)
    if not isinstance(sys, ct.InterconnectedSystem) or isinstance(sys, ct.LinearICSystem):
        return sys  # linear systems keep python-control's own class and evaluation
    sys.__class__ = SortedInterconnectedSystem
    sys._sorted_plan = None
    sys._evaluation_plan()  # built once, at construction (rebuilt by set_*_map)
    return sys
