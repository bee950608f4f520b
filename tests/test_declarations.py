"""One definition per block: the block loop and the fused loop from the same
declarations, blocks that can be reused and shared, a user's declared
controller everywhere, algebraic loops named at construction."""

from __future__ import annotations

import ast
import itertools
import pathlib
import threading

import control as ct
import numpy as np
import pytest
import sympy as sm

from wmr_control.core.errors import SimulationError
from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.assemble import AlgebraicLoopError, assemble
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.declaration import BlockSpec, Declaration, Guard, signal_symbols
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.evaluate import BlockLoop
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import simulate

ROOT = pathlib.Path(__file__).resolve().parent.parent


# -- a user's controller, declared in about ten lines ------------------------

PD = ParamSet(
    "pd",
    [
        Param("kv", 30.0, "N s", "gain on the speed error"),
        Param("kw", 2.0, "N m s", "gain on the yaw-rate error"),
    ],
)


def _pd(**_):
    s = signal_symbols(["v", "psidot", "v_d", "psidot_d", "v_d_dot"])
    U1 = PD.symbol("kv") * (s["v_d"] - s["v"]) + 6.64 * s["v_d_dot"] * 0.08
    U2 = PD.symbol("kw") * (s["psidot_d"] - s["psidot"])
    return Declaration(
        "pd",
        inputs=("v", "psidot", "v_d", "psidot_d", "v_d_dot"),
        outputs=("tau_R_cmd", "tau_L_cmd"),
        output_exprs=((U1 + U2) / 2, (U1 - U2) / 2),
        symbols=s,
        params=PD,
    )


PD_SPEC = BlockSpec("pd", PD, _pd)


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-9)))


# -- equal by construction -----------------------------------------------------

OASMC_SHAPES = list(itertools.product(("feedforward", "sontag"), ("measured", "filter")))
OPTIONS = list(
    itertools.product(("smooth", "linear"), ("exact", "none"), ("force", "wheel_torque", "none"))
)


def _random_states(loop, rng, n):
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    states = [x0 + rng.normal(scale=0.3, size=x0.size) for _ in range(n)]
    return x0, states


def _compare(fused, blocks, options, rng, n=200):
    params = dict(zip(("kin_saturation", "kin_derivative", "plant_friction_mode"), options))
    rhs_b, out_b = BlockLoop(blocks).functions(params)
    empty = np.zeros(0)
    merged = {**fused.params, **params}
    x0, states = _random_states(blocks, rng, n)
    heading = blocks.state_labels.index("reference_psir_int")
    worst = 0.0
    for k, x in enumerate(states):
        t = float(rng.uniform(0.0, 20.0))  # before and after both events
        if k % 10 == 0:  # exactly at a tie of the psir branch: psir_int - psir = pi
            wrapped = blocks.blocks["reference"].output(t, [0.0], [])[2]
            x[heading] = wrapped + np.pi + 2 * np.pi * (k % 3 - 1)
        for fused_fn, block_fn in ((fused.updfcn, rhs_b), (fused.outfcn, out_b)):
            try:
                a = fused_fn(t, x, empty, merged)
            except SimulationError as err:  # then the block loop fails the same way
                with pytest.raises(SimulationError) as same:
                    block_fn(t, x)
                assert (same.value.signal, same.value.time) == (err.signal, err.time)
                continue
            worst = max(worst, _rel(a, block_fn(t, x)))
    return worst


@pytest.mark.parametrize("tracking,sdot", OASMC_SHAPES[:1])
@pytest.mark.parametrize("options", OPTIONS[:2] + OPTIONS[-1:])
def test_fused_equals_block_loop_oasmc_some_options(tracking, sdot, options, rng):
    fused = closed_loop("sim1", tracking=tracking, sdot=sdot, fused=True, compiled=False)
    blocks = closed_loop("sim1", tracking=tracking, sdot=sdot, fused=False)
    assert _compare(fused, blocks, options, rng) < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("tracking,sdot", OASMC_SHAPES)
def test_fused_equals_block_loop_oasmc_every_option(tracking, sdot, rng):
    fused = closed_loop("sim1", tracking=tracking, sdot=sdot, fused=True, compiled=False)
    blocks = closed_loop("sim1", tracking=tracking, sdot=sdot, fused=False)
    for options in OPTIONS:
        assert _compare(fused, blocks, options, rng) < 1e-9, options


@pytest.mark.slow
@pytest.mark.parametrize("switching", ("sat", "sgn"))
def test_fused_equals_block_loop_asmc_every_option(switching, rng):
    kwargs = dict(controller="asmc", switching=switching)
    fused = closed_loop("sim2", fused=True, compiled=False, **kwargs)
    blocks = closed_loop("sim2", fused=False, **kwargs)
    for options in OPTIONS:
        assert _compare(fused, blocks, options, rng) < 1e-9, options


def test_block_loop_evaluation_equals_python_control(rng):
    """BlockLoop (what simulate uses) against python-control's own passes."""
    blocks = closed_loop("sim1")
    rhs, out = BlockLoop(blocks).functions({})
    _, states = _random_states(blocks, rng, 30)
    for x in states:
        t = float(rng.uniform(0, 20))
        assert _rel(rhs(t, x), blocks.dynamics(t, x, [])) < 1e-12
        assert _rel(out(t, x), blocks.output(t, x, [])) < 1e-12


# -- reusable, shareable blocks ----------------------------------------------------


def test_one_block_loop_from_two_threads_equals_separate_runs():
    loop = closed_loop("sim1", controller="asmc")
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    cases = [
        {"plant_uncertainty_time": 0.5, "plant_uncertainty_scale": 0.75},
        {"plant_uncertainty_time": 0.5, "plant_uncertainty_scale": 1.6},
    ]

    def states(params):
        res = simulate(loop, x0, 1.0, params=params, method="rk4")
        return np.array([res.states[lbl] for lbl in loop.state_labels])

    alone = [states(p) for p in cases]
    together: list = [None, None]

    def run(k):
        together[k] = states(cases[k])

    for _ in range(2):
        threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        for a, b in zip(alone, together):
            assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(a)))
    assert not np.allclose(alone[0], alone[1])  # the two cases really differ


def _pi_block():
    def out(t, x, u, p):
        e_v, e_w = u[2] - u[0], u[3] - u[1]
        U1 = p["pi_kp"] * e_v + p["pi_ki"] * x[0]
        U2 = p["pi_kp"] / 10 * e_w + p["pi_ki"] / 10 * x[1]
        return [(U1 + U2) / 2, (U1 - U2) / 2]

    return ct.nlsys(
        lambda t, x, u, p: [u[2] - u[0], u[3] - u[1]],
        out,
        inputs=["v", "psidot", "v_d", "psidot_d"],
        outputs=["tau_R_cmd", "tau_L_cmd"],
        states=["iv", "iw"],
        name="pi",
        params={"pi_kp": 20.0, "pi_ki": 5.0},
    )


def test_blocks_taken_from_a_loop_work_in_another_diagram():
    taken = closed_loop("sim1").blocks
    blocks = [taken[n] for n in ("reference", "kin", "act", "plant", "metrics")]
    blocks.insert(2, _pi_block())
    outputs = [o for b in blocks for o in b.output_labels]
    sys = ct.interconnect(blocks, inplist=[], outlist=outputs, outputs=outputs)
    x0 = np.zeros(sys.nstates)
    idx = {lbl: i for i, lbl in enumerate(sys.state_labels)}
    x0[idx["reference_psir_int"]] = taken["reference"].initial_heading
    x0[idx["kin_K1"]] = x0[idx["kin_K2"]] = 0.8
    x0[idx["plant_v"]] = 1.0
    ours = simulate(sys, x0, 1.0, params={"pi_kp": 25.0})
    theirs = ct.input_output_response(sys, ours.time, 0, x0, params={"pi_kp": 25.0})
    i = sys.output_labels.index("q1")
    assert np.max(np.abs(ours.outputs[i] - theirs.outputs[i])) < 1e-3
    assert np.all(np.isfinite(ours.outputs))


# -- algebraic loops -------------------------------------------------------------


def test_algebraic_loop_is_refused_at_construction_naming_its_signals():
    d_term = ct.nlsys(
        None,
        lambda t, x, u, p: [-0.5 * u[0] + u[1], -0.5 * u[0] - u[1]],
        inputs=["v_dot", "psidot_d"],
        outputs=["tau_R_cmd", "tau_L_cmd"],
        name="d_term",
    )
    with pytest.raises(AlgebraicLoopError, match="algebraic loop") as err:
        closed_loop("sim1", controller=d_term)
    for signal in ("tau_R_cmd", "tau_R", "v_dot"):
        assert f"{signal} ->" in str(err.value) or f"-> {signal}" in str(err.value)


def test_assemble_names_a_cycle_of_declared_signals():
    s = signal_symbols(["a", "b"])
    one = Declaration("one", inputs=("b",), outputs=("a",), output_exprs=(2 * s["b"],), symbols=s)
    two = Declaration("two", inputs=("a",), outputs=("b",), output_exprs=(s["a"] + 1,), symbols=s)
    with pytest.raises(AlgebraicLoopError, match=r"a -> b -> a|b -> a -> b"):
        assemble([("one", one), ("two", two)])


def test_unconnected_input_is_named():
    s = signal_symbols(["a"])
    one = Declaration("one", inputs=("a",), outputs=("y",), output_exprs=(s["a"],), symbols=s)
    with pytest.raises(ValueError, match=r"input 'a' of block 'one' is not connected"):
        assemble([("one", one)])


def test_declaration_refuses_a_stranger_symbol():
    s = signal_symbols(["a"])
    with pytest.raises(ValueError, match=r"output 'y' uses \['k'\]"):
        Declaration(
            "one", inputs=("a",), outputs=("y",), output_exprs=(s["a"] * sm.Symbol("k"),), symbols=s
        )


def test_guard_protects_what_follows_it():
    """The guard is checked before the division it protects: its message, not
    a division by zero."""
    s = signal_symbols(["a"])
    d = sm.Symbol("d", real=True)
    spec = BlockSpec(
        "g",
        ParamSet("g", []),
        lambda: Declaration(
            "g",
            inputs=("a",),
            outputs=("y",),
            output_exprs=(1 / d,),
            symbols=s,
            internals=((d, s["a"] - 1),),
            guards=(Guard(sm.Abs(d) - 1e-3, "d = {value:.3g} too small", "y", d),),
        ),
    )
    blk = declared_block(spec)
    assert blk.output(0.0, [], [3.0])[0] == pytest.approx(0.5)
    with pytest.raises(SimulationError, match=r"d = 0 too small .*'y'"):
        blk.output(0.0, [], [1.0])


# -- a user's declared controller everywhere ------------------------------------


def test_user_declared_controller_runs_in_block_and_fused_loops():
    pd = declared_block(PD_SPEC)
    blocks = closed_loop("sim1", controller=pd, fused=False)
    fused = closed_loop("sim1", controller=pd, fused=True, compiled=False)
    x0 = initial_state(blocks, SCENARIOS["sim1"].plant_state)
    a = simulate(blocks, x0, 3.0, params={"pd_kv": 25.0}).metrics
    b = simulate(fused, x0, 3.0, params={"pd_kv": 25.0}).metrics
    for key in a:
        assert b[key] == pytest.approx(a[key], rel=1e-3), key
    # its parameter is really used
    c = simulate(fused, x0, 3.0, params={"pd_kv": 5.0}).metrics
    assert c["int_q1_sq"] != pytest.approx(b["int_q1_sq"], rel=1e-3)
    assert closed_loop("sim1", controller=pd, fused=None).__class__.__name__ == "FusedLoop"


def test_user_declared_controller_in_the_batch_engine(tmp_path, monkeypatch):
    from wmr_control.studies.batch import run_batch

    pd = declared_block(PD_SPEC)
    fused = closed_loop("sim1", controller=pd, fused=True, compiled=False)
    x0 = initial_state(fused, SCENARIOS["sim1"].plant_state)
    res = run_batch(fused, x0, [{"pd_kv": 25.0}, {"pd_kv": 5.0}], t_final=2.0)
    assert list(res.status) == [0, 0]
    single = simulate(fused, x0, 2.0, params={"pd_kv": 25.0}, method="RK45").metrics
    assert res.metrics_dicts()[0]["int_q1_sq"] == pytest.approx(single["int_q1_sq"], rel=1e-3)
    assert res.metrics[0, 0] != pytest.approx(res.metrics[1, 0], rel=1e-3)


# -- the layout: imports run one way ----------------------------------------------


def _import_graph():
    """``{module: the project's modules it imports}``, from every import in the
    file (lazy ones inside functions too: the whole syntax tree is walked).

    ``from package import name`` imports the module ``package.name`` when there
    is one (and the package itself): both are named, and each dotted name is
    resolved to the longest module of the project it starts with (a function
    or a constant of a module resolves to that module). Relative imports are
    resolved against the importing module's package. Imports of other
    distributions (numpy, control …) are left out.
    """
    files = {}
    for top in ("wmr_control", "symbolic"):
        for path in (ROOT / top).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            files[name] = path

    def resolve(dotted):
        while dotted and dotted not in files:
            dotted = dotted.rpartition(".")[0]
        return dotted

    mods = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                named = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                    base = f"{anchor}.{base}" if base else anchor
                named = [base] + [f"{base}.{a.name}" for a in node.names if a.name != "*"]
            else:
                continue
            deps.update(m for m in map(resolve, named) if m and m != name)
        mods[name] = deps
    return mods


def test_import_graph_reads_from_package_import_module():
    """The graph sees ``from wmr_control.output import plots`` (and lazy
    imports) as importing the module ``wmr_control.output.plots``."""
    mods = _import_graph()
    assert "wmr_control.output.plots" in mods["wmr_control.output.animate"]
    assert "wmr_control.blocks.actuator" in mods["wmr_control.output.plots"]  # inside a function
    assert "wmr_control.core.signals" in mods["wmr_control.output.plots"]  # a constant's module


def _import_cycles(mods) -> list[list[str]]:
    """One cycle (``[a, b, …, a]``) through each group of modules that import
    each other, directly or not (the strongly connected components).

    A module's import of a package that contains it is left out: Python
    initialises the package before any module in it, so that edge orders nothing.
    """
    graph = {m: {d for d in ds if not m.startswith(d + ".")} for m, ds in mods.items()}
    index, low, stack, on_stack, groups = {}, {}, [], set(), []

    def visit(v):  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.add(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            visit(v)

    cycles = []
    for group in groups:
        start = min(group)
        paths, seen = [[start]], {start}
        while paths:  # breadth first: a shortest way back to start, inside the group
            path = paths.pop(0)
            nxt = sorted(graph[path[-1]] & group)
            if start in nxt:
                cycles.append(path + [start])
                break
            for w in nxt:
                if w not in seen:
                    seen.add(w)
                    paths.append(path + [w])
    return sorted(cycles)


def test_no_import_cycles():
    cycles = _import_cycles(_import_graph())
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_the_cycle_finder_finds_a_cycle_through_a_from_import():
    mods = {"p": set(), "p.a": {"p", "p.b"}, "p.b": {"p", "p.c"}, "p.c": {"p.a"}, "p.d": {"p.a"}}
    assert _import_cycles(mods) == [["p.a", "p.b", "p.c", "p.a"]]


LAYERS = ["core", "engine", "blocks", "output", "loop", "physics", "studies", "cli"]


def test_layers_import_only_downwards():
    """docs/architecture.md, "Layers": ``symbolic`` imports nothing of
    ``wmr_control``; a module of a layer imports only its own layer and the
    ones below it."""
    wrong = []
    for mod, deps in sorted(_import_graph().items()):
        parts = mod.split(".")
        if parts[0] == "symbolic":
            wrong += [f"{mod} imports {d}" for d in sorted(deps) if d.startswith("wmr_control")]
        if parts[0] != "wmr_control" or len(parts) < 2:
            continue
        mine = LAYERS.index(parts[1])
        for dep in sorted(deps):
            dparts = dep.split(".")
            if dparts[0] == "wmr_control" and len(dparts) > 1 and LAYERS.index(dparts[1]) > mine:
                wrong.append(f"{mod} imports {dep} (a higher layer)")
    assert not wrong, "\n".join(wrong)


def test_architecture_doc_example_runs_as_written():
    import re

    text = (ROOT / "docs" / "architecture.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "docs/architecture.md has no python example"
    namespace: dict = {}
    # the declaration (the sampled and C example after it runs 20 s loops and
    # writes files: tests/test_one_engine.py runs the same calls)
    for code in blocks[:1]:
        exec(compile(code, "architecture.md", "exec"), namespace)  # noqa: S102 - our own docs
    loop = namespace["loop"]
    assert loop.__class__.__name__ == "FusedLoop"
    assert "pd_kv" in loop.params and "tau_R_cmd" in loop.output_labels
