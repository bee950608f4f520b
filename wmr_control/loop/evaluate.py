"""Evaluating a block diagram: its blocks sorted once, through public API only.

python-control's ``InterconnectedSystem`` finds its internal signals by
repeated passes over every block, and keeps the parameters of the last call
on the blocks themselves (so one loop cannot be simulated from two threads
at once). :class:`BlockLoop` evaluates the same diagram from its public
attributes (``syslist``, ``connect_map``, ``output_map``, each block's
``outfcn``/``updfcn`` and ``params``) the way Simulink or Modelica tools do:

- every block output is a node; it reads the block's inputs it depends on
  (a declared block says which, :meth:`Declaration.feedthrough`; a plain
  block is assumed to read all its inputs unless it has none, no output
  function, ``direct_feedthrough = False``, or ``feedthrough_outputs``
  naming the only outputs that read them);
- nodes are sorted once; each block is evaluated at each level where one of
  its outputs is due (the OASMC's torques before the plant, its ``s'``
  after), with the newest values of its inputs;
- parameters are passed to each call explicitly, never stored.

A cycle of nodes is an algebraic loop: :func:`check_algebraic_loops` raises
:class:`~wmr_control.engine.assemble.AlgebraicLoopError` naming its signals.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from wmr_control.engine.assemble import _levels

__all__ = ["BlockLoop", "check_algebraic_loops", "output_reads"]


def output_reads(blk) -> dict[str, tuple[str, ...]]:
    """The inputs each output of a block may depend on (see module doc)."""
    spec = getattr(blk, "spec", None)
    if spec is not None:
        return spec.default.feedthrough()
    inputs = tuple(blk.input_labels)
    if not inputs or getattr(blk, "direct_feedthrough", True) is False:
        return {o: () for o in blk.output_labels}
    through = getattr(blk, "feedthrough_outputs", None)
    if through is not None:  # only these outputs depend on the inputs
        return {o: inputs if o in through else () for o in blk.output_labels}
    if getattr(blk, "outfcn", None) is None:
        return {o: () for o in blk.output_labels}
    return {o: inputs for o in blk.output_labels}


def _state_output(blk, k: int):
    """The index of the state that output ``k`` of a declared block is, or None."""
    spec = getattr(blk, "spec", None)
    if spec is None:
        return None
    decl = spec.default
    expr = decl.output_exprs[k]
    states = decl.state_symbols
    return states.index(expr) if expr in states else None


def _graph(blocks: Sequence):
    """Nodes ``(block index, output index)`` and what each reads."""
    source = {}
    for b, blk in enumerate(blocks):
        for k, out in enumerate(blk.output_labels):
            source.setdefault(out, (b, k))
    nodes, deps = [], []
    index = {}
    for b, blk in enumerate(blocks):
        for k, _out in enumerate(blk.output_labels):
            index[(b, k)] = len(nodes)
            nodes.append((b, k))
    for blk in blocks:
        reads = output_reads(blk)
        for out in blk.output_labels:
            deps.append([index[source[i]] for i in reads.get(out, ()) if i in source])
    return nodes, deps


def check_algebraic_loops(blocks: Sequence) -> None:
    """Refuse a diagram whose signals depend on themselves without a state
    in between, naming the signals on the cycle (:class:`AlgebraicLoopError`)."""
    nodes, deps = _graph(blocks)
    labelled = [(f"{blocks[b].output_labels[k]}", None, None, b, 0) for b, k in nodes]
    _levels(labelled, deps)


class BlockLoop:
    """Right-hand side and outputs of an interconnected system, evaluated
    block by block in sorted order with explicit parameters (module doc).

    Parameters
    ----------
    system : InterconnectedSystem
        A diagram without external inputs (``control.interconnect`` of
        nonlinear blocks, e.g. :func:`wmr_control.loop.closed_loop.closed_loop`).
    """

    def __init__(self, system) -> None:
        self.system = system
        self.blocks = list(system.syslist)
        nodes, deps = _graph(self.blocks)
        labelled = [(self.blocks[b].output_labels[k], None, None, b, 0) for b, k in nodes]
        level = _levels(labelled, deps)
        # An output that is one of its block's states is copied from the
        # state; the block is evaluated at every other level of its outputs.
        self.copies = []  # (flat output index, flat state index)
        trivial = set()
        for i, (b, k) in enumerate(nodes):
            state = _state_output(self.blocks[b], k)
            if state is not None:
                trivial.add(i)
                self.copies.append((b, k, state))
        self.plan = sorted({(level[i], nodes[i][0]) for i in range(len(nodes)) if i not in trivial})
        self.plan = [b for _, b in self.plan]
        self.state_slices, self.input_slices, self.output_slices = [], [], []
        xs = us = ys = 0
        for blk in self.blocks:
            self.state_slices.append(slice(xs, xs + blk.nstates))
            self.input_slices.append(slice(us, us + blk.ninputs))
            self.output_slices.append(slice(ys, ys + blk.noutputs))
            xs += blk.nstates
            us += blk.ninputs
            ys += blk.noutputs
        self.connect = np.asarray(system.connect_map, dtype=float)
        self.output_map = np.asarray(system.output_map, dtype=float)
        self.n_outputs_all = ys
        self.copies = [
            (self.output_slices[b].start + k, self.state_slices[b].start + j)
            for b, k, j in self.copies
        ]
        self.copy_out = np.array([c[0] for c in self.copies], dtype=int)
        self.copy_state = np.array([c[1] for c in self.copies], dtype=int)

    def block_params(self, params: Mapping | None) -> list[dict]:
        """Each block's parameters as python-control merges them: the
        block's own, then the loop's, then ``params``."""
        merged = {**self.system.params, **dict(params or {})}
        out = []
        for blk in self.blocks:
            if getattr(blk, "spec", None) is not None:
                # Its own keys only: a bare key of another block (a user's
                # "phi") is that block's, and unknown keys are refused for
                # the whole loop before any work (simulate).
                out.append({**blk.params, **{k: v for k, v in merged.items() if k in blk.params}})
            else:
                out.append({**blk.params, **merged})
        return out

    def _bound(self, bparams) -> list:
        """Per block ``(outputs(t, x, u), rates(t, x, u))`` with its parameters
        bound: a declared block evaluates both at once (validated once per
        simulation); a plain block through its public functions."""
        out = []
        for blk, p in zip(self.blocks, bparams):
            evaluator = getattr(blk.outfcn, "__self__", None)
            if getattr(blk, "spec", None) is not None and hasattr(evaluator, "bind"):
                run, n_out = evaluator.bind(p), evaluator.n_out

                def outputs(t, x, u, run=run, n_out=n_out):
                    return run(t, x, u)[:n_out]

                def rates(t, x, u, run=run, n_out=n_out):
                    return run(t, x, u)[n_out:]

            else:
                if blk.outfcn is None:  # the outputs are the state

                    def outputs(t, x, u):
                        return x

                else:

                    def outputs(t, x, u, blk=blk, p=p):
                        return blk.outfcn(t, x, u, p)

                def rates(t, x, u, blk=blk, p=p):
                    return blk.updfcn(t, x, u, p)

            out.append((outputs, rates))
        return out

    def _signals(self, t, x, bound):
        y = np.zeros(self.n_outputs_all)
        y[self.copy_out] = x[self.copy_state]
        u = np.zeros(self.connect.shape[0])
        for b in self.plan:
            rows = self.input_slices[b]
            if self.blocks[b].ninputs:
                u[rows] = self.connect[rows] @ y
            y[self.output_slices[b]] = bound[b][0](t, x[self.state_slices[b]], u[rows])
        u = self.connect @ y  # every input, now that every output is known
        return u, y

    def functions(self, params: Mapping | None = None):
        """``(rhs(t, x), out(t, x))`` with ``params`` bound for one simulation."""
        bound = self._bound(self.block_params(params))
        with_states = [b for b, blk in enumerate(self.blocks) if blk.nstates]

        def rhs(t, x):
            x = np.asarray(x, dtype=float)
            u, _ = self._signals(t, x, bound)
            dx = np.empty(x.size)
            for b in with_states:
                sl = self.state_slices[b]
                dx[sl] = bound[b][1](t, x[sl], u[self.input_slices[b]])
            return dx

        def out(t, x):
            u, y = self._signals(t, np.asarray(x, dtype=float), bound)
            return self.output_map @ np.concatenate([y, u])

        return rhs, out
