"""Sampled-data loops: continuous parts, discrete parts and held outputs, as one program set.

A robot's controller samples a continuous plant. :class:`HybridDefinition`
composes, by signal names and with :func:`~wmr_control.engine.assemble.assemble`,

- *continuous parts* (reference, posture error, actuator, plant, Table 3's
  integrators …): declarations integrated between samples;
- *discrete parts* (sensors, controllers): discrete declarations
  (``Declaration.discrete``, or :func:`~wmr_control.engine.discrete.discretize`
  of a continuous one), updated at every sample ``t_k = k Ts``;
- *held outputs*: the discrete outputs the continuous parts read
  (``tau_R_cmd, tau_L_cmd``), loop states whose rate is zero between
  samples (a zero-order hold), as in Drake, where a discrete update is an
  event of the one simulator, not a second loop.

Connections. A continuous input reads the continuous output of its name,
else the held output of a discrete block. A discrete input reads, in this
order, the output of another discrete block of its name, the output
``meas_<name>`` of a discrete block (a sensor; the sensor block itself reads
the truth), a *noise channel* when its name starts with ``noise_`` (a
standard normal number per sample, drawn from the loop's seed and the
sample index), or the continuous output of its name, sampled at ``t_k``
(with the held values of the previous sample). With ``delay=1`` the held
outputs take the values computed one sample earlier (states
``pending_<signal>``).

The discrete parts are assembled in two groups, the sensors (blocks with
``meas_*`` outputs) and then the controller (every other discrete block),
each on its own and renamed apart by a suffix that keeps SymPy's order of
operations (:data:`_APART`); a stage binds each group's inputs to their
sources. The controller's group is thus the assembly of its
:class:`~wmr_control.engine.discrete.DiscreteProgram` (and C library):
the loop's Python update and the C controller compute the same bits.

The loop's state is ``[continuous states, hold_<signal>, discrete states,
pending_<signal>]``. Four generated functions, all ``f(t, x, p, out) ->
status`` (:mod:`symbolic.program`), do the work, printed for Python and for
numba from the same stages:

- ``rhs``: the continuous rates (zero for the held and discrete entries);
- ``out``: the continuous outputs;
- ``update``: at ``t_k``, from the loop state and the noise: the new held
  values, the discrete states at ``t_(k+1)``, every discrete output and the
  sampled continuous signals;
- ``initial``: the discrete states at the first sample, from each block's
  declared initial values (``Declaration.initial_exprs``: a controller
  starts from what its sensors first report).

The driver is :func:`wmr_control.engine.integrators.run_sampled`: the same
RK45/RK4 segments, budgets, divergence checks and status codes as every
other loop.
"""

from __future__ import annotations

import threading
import types
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import sympy as sm

from symbolic.program import Guard, Program, Stage, program_source
from symbolic.staging import replace_symbols
from wmr_control.engine.assemble import assemble
from wmr_control.engine.declaration import SAMPLE_TIME_KEY, TIME, TS, Declaration

__all__ = ["HybridDefinition", "noise_table"]

FUNCTIONS = ("rhs", "out", "update", "initial")


def noise_table(seed: int, n_samples: int, channels: int) -> np.ndarray:
    """The standard normal numbers of the noise channels at samples ``0 ..
    n_samples``: a function of ``(seed, k)`` alone (channel 0 of sample k
    from ``numpy.random.default_rng([seed, k])``, channel j > 0 from
    ``default_rng([seed, k, j])``), so every path and every run with the
    same seed sees the same numbers."""
    table = np.zeros((n_samples + 1, channels))
    for k in range(n_samples + 1):
        if channels:
            table[k, 0] = np.random.default_rng([int(seed), k]).standard_normal()
        for j in range(1, channels):
            table[k, j] = np.random.default_rng([int(seed), k, j]).standard_normal()
    return table


def _renamed_inputs(decl: Declaration, mapping: dict) -> Declaration:
    if not mapping:
        return decl
    symbols = {k: v for k, v in decl.symbols.items() if k not in mapping}
    symbols.update({mapping[i]: decl.symbols[i] for i in mapping})
    return replace(decl, inputs=tuple(mapping.get(i, i) for i in decl.inputs), symbols=symbols)


def _initial_declaration(bname: str, decl: Declaration) -> Declaration:
    """The block at its first sample: its states replaced by their declared
    initial values (internals), which become outputs ``init_<block>_<state>``."""
    states = [decl.symbols[s] for s in decl.states]
    return Declaration(
        decl.name,
        inputs=decl.inputs,
        outputs=(*decl.outputs, *(f"init_{bname}_{s}" for s in decl.states)),
        output_exprs=(*decl.output_exprs, *states),
        symbols={n: decl.symbols[n] for n in decl.inputs},
        params=decl.params,
        internals=(*zip(states, decl.initial_exprs), *decl.internals),
        # no guards: a law that fails at the first sample fails in its first
        # update, with the time and the signal (and a batch run alone)
        discrete=True,
        equations=decl.equations,
    )


@dataclass(frozen=True)
class _Part:
    """An assembly's stages and signals with every symbol renamed apart."""

    stages: tuple
    states: tuple
    inputs: tuple
    rates: tuple
    outputs: tuple


#: Appended to a part's symbol names to keep them apart from the other parts'.
#: It sorts below every character of a signal's name (letters, digits, ``_``),
#: so a renamed name compares with every other name, renamed or not, as
#: before: SymPy orders the arguments of sums and products by the names, so
#: a prefix would change the order of the floating-point operations (and the
#: rounding), while this suffix keeps the loop's controller the very
#: arithmetic of its C library (:mod:`wmr_control.engine.ccode`).
_APART = "."


def _apart(asm, tag: str) -> _Part:
    """``asm`` with every signal, state and input symbol renamed
    ``<name>.<tag>`` (:data:`_APART`: the order of every sum and product,
    hence the generated arithmetic, is unchanged)."""
    syms = [*asm.states, *asm.inputs]
    for stage in asm.stages:
        syms += stage.targets
    mapping = {s: sm.Symbol(f"{s.name}{_APART}{tag}", real=True) for s in syms}

    def ren(e):
        return replace_symbols(sm.S.Zero + e, mapping) if isinstance(e, sm.Basic) else e

    stages = tuple(
        Stage(
            st.name,
            tuple(mapping[t] for t in st.targets),
            tuple(ren(e) for e in st.exprs),
            tuple(
                Guard(
                    ren(g.value),
                    g.message,
                    g.signal,
                    None if g.quantity is None else ren(g.quantity),
                )
                for g in st.guards
            ),
        )
        for st in asm.stages
    )
    return _Part(
        stages,
        tuple(mapping[s] for s in asm.states),
        tuple(mapping[s] for s in asm.inputs),
        tuple(mapping.get(s, s) for s in asm.rates),
        tuple(mapping.get(s, s) for s in asm.outputs),
    )


def _senses(decl: Declaration) -> bool:
    """A sensor: a discrete block with ``meas_*`` outputs (it reads the truth)."""
    return any(o.startswith("meas_") for o in decl.outputs)


def _pruned(stages: Sequence, needed: set) -> tuple:
    """The stages (and in them the targets) that ``needed`` symbols depend on."""
    needed = set(needed)
    kept = []
    for st in reversed(stages):
        if not needed & set(st.targets):
            continue
        for g in st.guards:
            needed |= g.value.free_symbols
            if g.quantity is not None:
                needed |= g.quantity.free_symbols
        pairs = [(t, e) for t, e in zip(st.targets, st.exprs) if t in needed]
        for _, e in pairs:
            needed |= e.free_symbols
        kept.append(
            Stage(st.name, tuple(t for t, _ in pairs), tuple(e for _, e in pairs), st.guards)
        )
    return tuple(reversed(kept))


def _merge_slots(*assemblies) -> tuple[list, list]:
    slots, params, seen = [], [], set()
    for asm in assemblies:
        for slot, sym in zip(asm.slots, asm.parameters):
            if tuple(slot) not in seen:
                seen.add(tuple(slot))
                slots.append(tuple(slot))
                params.append(sym)
    if (SAMPLE_TIME_KEY, None) not in seen:
        slots.append((SAMPLE_TIME_KEY, None))
        params.append(TS)
    return slots, params


class HybridDefinition:
    """A sampled-data loop of declarations (module doc).

    Parameters
    ----------
    continuous, discrete : sequence of (name, Declaration)
        Block names are unique across both. Discrete parts must be discrete
        declarations (:func:`~wmr_control.engine.discrete.discretize`).
    delay : {0, 1}
        Samples between the update that computes a held output and the one
        that applies it.

    Attributes
    ----------
    state_labels : list of str
        ``[continuous, hold_<signal>, discrete, pending_<signal>]``.
    n_continuous, n_held, n_discrete : int
    held : list of str
        The held signals.
    sampled : list of str
        The continuous outputs the discrete parts read.
    noise : list of str
        The noise channels (``noise_*`` inputs), in table column order.
    output_labels : list of str
        The continuous outputs (``out``).
    discrete_outputs : list of str
        Every discrete output (``update``'s results after the states).
    update_labels : list of str
        What ``update`` writes.
    roles : dict
        ``{state label: role}`` of the discrete states.
    switching_time_keys : tuple of str
    """

    def __init__(
        self,
        continuous: Sequence[tuple[str, Declaration]],
        discrete: Sequence[tuple[str, Declaration]],
        *,
        delay: int = 0,
        key=None,
        plant_outputs: Sequence[str] = (),
    ) -> None:
        if delay not in (0, 1) or isinstance(delay, bool):
            raise ValueError(f"delay = {delay!r} is invalid: allowed values are (0, 1) samples")
        names = [n for n, _ in (*continuous, *discrete)]
        if len(set(names)) != len(names):
            raise ValueError(f"block names must be unique across the parts, got {names}")
        for bname, decl in continuous:
            if decl.discrete:
                raise ValueError(f"block {bname!r} is discrete: put it among the discrete parts")
        for bname, decl in discrete:
            if not decl.discrete:
                raise ValueError(
                    f"block {bname!r} is continuous: discretize it (engine.discrete.discretize)"
                )
        self.delay = int(delay)
        cont_out = {o: b for b, d in continuous for o in d.outputs}
        disc_out = {o: b for b, d in discrete for o in d.outputs}
        held: list = []
        plant_outputs = list(plant_outputs)
        for bname, decl in continuous:
            for i in decl.inputs:
                if i in cont_out or i in held or i in plant_outputs:
                    continue
                if i not in disc_out:
                    raise ValueError(
                        f"input {i!r} of block {bname!r} is not connected: no continuous block "
                        f"outputs it, nor does a discrete one (held between samples); outputs: "
                        f"{sorted({**cont_out, **disc_out})}"
                    )
                held.append(i)
        renamed, sampled, noise, self._sources = [], [], [], {}
        for bname, decl in discrete:
            senses = _senses(decl)
            mapping = {}
            for i in decl.inputs:
                if disc_out.get(i, bname) != bname:
                    continue
                if not senses and f"meas_{i}" in disc_out:
                    mapping[i] = f"meas_{i}"
                elif i.startswith("noise_"):
                    noise += [] if i in noise else [i]
                elif i in cont_out or i in plant_outputs:
                    sampled += [] if i in sampled else [i]
                else:
                    raise ValueError(
                        f"input {i!r} of the discrete block {bname!r} is not connected: no block "
                        "of the loop outputs it (nor meas_" + i + ")"
                    )
            renamed.append((bname, _renamed_inputs(decl, mapping)))
            self._sources[bname] = mapping
        self.continuous = list(continuous)
        self.discrete = renamed
        # The sensors, then the controller, each assembled on its own: the
        # controller from its own declarations, inputs by their own names, as
        # discrete_program assembles its DiscreteProgram, so that the loop's
        # update runs the stages (and the arithmetic) of the controller's C
        # library; a stage binds each group's inputs to their sources.
        self._groups = [
            ("sensors", [(b, dd) for b, dd in discrete if _senses(dd)]),
            ("controller", [(b, dd) for b, dd in discrete if not _senses(dd)]),
        ]
        self.held, self.sampled, self.noise = held, sampled, noise
        self.plant_outputs = plant_outputs
        cont_states = [f"{b}_{s}" for b, d in continuous for s in d.states]
        disc_states = [f"{b}_{s}" for b, d in discrete for s in d.states]
        pending = [f"pending_{h}" for h in held] if self.delay else []
        plant = [f"plant_{n}" for n in plant_outputs]
        self.state_labels = [
            *cont_states,
            *(f"hold_{h}" for h in held),
            *plant,
            *disc_states,
            *pending,
        ]
        self.n_continuous, self.n_held = len(cont_states), len(held)
        self.n_plant = len(plant)
        self.n_discrete = len(disc_states) + len(pending)
        #: Where the discrete states start in the loop state, and the discrete
        #: outputs in what ``update`` writes.
        self.discrete_start = self.n_continuous + self.n_held + self.n_plant
        self.outputs_start = self.n_held + self.n_plant + self.n_discrete
        self.output_labels = [o for _, d in continuous for o in d.outputs] + plant_outputs
        self.discrete_outputs = [o for _, d in discrete for o in d.outputs]
        self.update_labels = [
            *(f"hold_{h}" for h in held),
            *plant,
            *(f"{s}[k+1]" for s in (*disc_states, *pending)),
            *self.discrete_outputs,
            *(f"sampled_{n}" for n in sampled),
        ]
        self.roles = {f"{b}_{s}": role for b, d in discrete for s, role in d.roles.items()}
        self.switching_time_keys = tuple(
            dict.fromkeys(k for _, d in continuous for k in d.switching_times)
        )
        self.key = key
        self._programs = None
        self._modules: dict = {}
        self._lock = threading.Lock()

    # -- the programs ------------------------------------------------------------------

    def programs(self) -> tuple[dict, list]:
        """``({function name: Program}, parameter slots)`` (built once)."""
        with self._lock:
            if self._programs is None:
                self._programs = self._build()
        return self._programs

    def _build(self):
        asm_c = assemble(self.continuous, external=[*self.held, *self.plant_outputs])
        externals = [*self.sampled, *self.noise]
        asm_i = assemble(
            [(b, _initial_declaration(b, d)) for b, d in self.discrete], external=externals
        )
        held_syms = tuple(asm_c.inputs)  # the held values, then the plant's outputs
        pending = tuple(sm.Symbol(f"x_pending_{h}", real=True) for h in self.held)[
            : len(self.held) * self.delay
        ]
        noise_syms = tuple(sm.Symbol(f"w_{n}", real=True) for n in self.noise)
        cont_out = dict(zip(asm_c.output_labels, asm_c.outputs))
        plant_syms = held_syms[len(self.held) :]
        cont_out.update(zip(self.plant_outputs, plant_syms))
        sampled_syms = [cont_out[n] for n in self.sampled]
        d, group_asms = self._discrete_part(
            {**dict(zip(self.sampled, sampled_syms)), **dict(zip(self.noise, noise_syms))}
        )
        slots, params = _merge_slots(asm_c, *group_asms, asm_i)
        i = _apart(asm_i, "i")
        y = (*asm_c.states, *held_syms, *d.states, *pending)
        zeros = (sm.S.Zero,) * (len(y) - len(asm_c.states))

        def bind(part: _Part, name: str) -> Stage:
            # the part's inputs: the sampled signals, and the noise (the
            # update's own noise inputs are the arguments themselves)
            pairs = [
                (a, b)
                for a, b in zip(part.inputs, (*sampled_syms, *noise_syms))
                if a is not b and a != b
            ]
            return Stage(name, tuple(a for a, _ in pairs), tuple(b for _, b in pairs))

        disc_out = dict(zip(self.discrete_outputs, d.outputs))
        new_held = [disc_out[h] for h in self.held]
        held_now = list(pending) if self.delay else new_held
        init_labels = [o for b, dd in self.discrete for o in _initial_declaration(b, dd).outputs]
        init_syms = dict(zip(init_labels, i.outputs))
        first = [init_syms[f"init_{b}_{s}"] for b, dd in self.discrete for s in dd.states]
        at_sample = _pruned(asm_c.stages, set(sampled_syms))

        def program(name, args, stages, results):
            return Program(name, TIME, tuple(args), tuple(params), tuple(stages), tuple(results))

        programs = {
            "rhs": program(
                "rhs", y, _pruned(asm_c.stages, set(asm_c.rates)), (*asm_c.rates, *zeros)
            ),
            "out": program(
                "out", y, _pruned(asm_c.stages, set(asm_c.outputs)), (*asm_c.outputs, *plant_syms)
            ),
            "update": program(
                "update",
                (*y, *noise_syms),
                (*at_sample, *d.stages),
                (
                    *held_now,
                    *plant_syms,  # unchanged: the plant steps them
                    *d.rates,
                    *(new_held if self.delay else ()),
                    *d.outputs,
                    *sampled_syms,
                ),
            ),
            "initial": program(
                "initial",
                (*y, *noise_syms),
                (*at_sample, bind(i, "the continuous signals at the first sample"), *i.stages),
                (*first, *((sm.S.Zero,) * len(pending))),
            ),
        }
        return programs, slots

    def _discrete_part(self, given: dict) -> tuple[_Part, list]:
        """The discrete parts as one :class:`_Part` (no inputs: each group's
        are bound by its first stage) and the groups' assemblies: each group
        (the sensors, then the controller) assembled alone and renamed apart
        (:func:`_apart`), its inputs read from ``given`` (``{name: symbol}``:
        the sampled continuous signals, the noise) or an earlier group's
        outputs."""
        known = dict(given)
        stages, states, rates, outputs, assemblies = [], {}, {}, {}, []
        for tag, blocks in self._groups:
            if not blocks:
                continue
            provided = {o for _, decl in blocks for o in decl.outputs}
            external = list(
                dict.fromkeys(i for _, decl in blocks for i in decl.inputs if i not in provided)
            )
            asm = assemble(blocks, external=external)
            part = _apart(asm, tag)
            sources = []
            for name in external:
                source = next(
                    self._sources[b].get(name, name) for b, dd in blocks if name in dd.inputs
                )
                if source not in known:
                    raise ValueError(
                        f"input {name!r} of the {tag} is the output {source!r} of a block that "
                        "is computed after it (the sensors read the plant, the controller the "
                        "sensors)"
                    )
                sources.append(known[source])
            stages += [Stage(f"the inputs of the {tag} at the sample", part.inputs, tuple(sources))]
            stages += part.stages
            known.update(zip(asm.output_labels, part.outputs))
            states.update(zip(asm.state_labels, part.states))
            rates.update(zip(asm.state_labels, part.rates))
            outputs.update(zip(asm.output_labels, part.outputs))
            assemblies.append(asm)
        labels = [f"{b}_{s}" for b, decl in self.discrete for s in decl.states]
        part = _Part(
            tuple(stages),
            tuple(states[lbl] for lbl in labels),
            (),
            tuple(rates[lbl] for lbl in labels),
            tuple(outputs[o] for o in self.discrete_outputs),
        )
        return part, assemblies

    def module(self, choices: tuple = (), flavour: str = "python", extra_source: str = ""):
        """The generated module (:meth:`source`), from the disk cache when the
        definition has a ``key`` (nothing is generated then), else addressed
        by its content; ``choices`` is unused (the declarations fix the
        options), kept for :func:`~wmr_control.engine.compiled.compiled_batch_module`."""
        from wmr_control.engine.generated import generated_module

        cache_key = (flavour, extra_source)
        found = self._modules.get(cache_key)
        if found is None:
            found = generated_module(
                ("hybrid", self.key, flavour, extra_source),
                lambda: self.source(flavour, extra_source),
                keyed=self.key is not None,
            )
            self._modules[cache_key] = found
        return found

    def source(self, flavour: str = "numba", extra: str = "") -> str:
        """The generated module: the four functions (module doc), their
        guards and stage names (``GUARDS_<fn>``, ``STAGES_<fn>``),
        ``PARAM_SLOTS`` and ``N_PARAMS``, then ``extra`` (the integrators)."""
        programs, slots = self.programs()
        python = flavour == "python"
        parts, meta = [], []
        for k, name in enumerate(FUNCTIONS):
            src = program_source(programs[name], catch_zero_division=python)
            parts.append(src if not k else src.split("import math\n", 1)[1])
            meta.append(
                f"GUARDS_{name} = {[(g.message, g.signal) for g in programs[name].guards]!r}"
            )
            meta.append(f"STAGES_{name} = {[s.name for s in programs[name].stages]!r}")
        meta.append(f"PARAM_SLOTS = {[tuple(s) for s in slots]!r}")
        meta.append(f"N_PARAMS = {len(slots)}")
        return "\n\n".join(parts) + "\n" + "\n".join(meta) + "\n" + extra


def function_view(module, name: str):
    """What :func:`wmr_control.engine.status.describe_status` reads of one
    of the module's functions (its guards and stages)."""
    return types.SimpleNamespace(
        GUARDS=getattr(module, f"GUARDS_{name}"), STAGES=getattr(module, f"STAGES_{name}")
    )
