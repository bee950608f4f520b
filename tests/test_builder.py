"""Block: a block declared call by call, each call returning its symbol; the
short form gives the same declaration (and the same loops) as the long form
with Declaration and BlockSpec."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sm

import wmr_control as wc
from wmr_control.core.errors import SimulationError
from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.builder import Block, BoundedParam
from wmr_control.engine.declaration import TIME, TS, BlockSpec, Declaration, signal_symbols
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import simulate

# -- the PD of docs/architecture.md, both ways --------------------------------------


def long_pd() -> BlockSpec:
    """The long form (docs/architecture.md before Block)."""
    PD = ParamSet(
        "pd",
        [
            Param("kv", 30.0, "N s", "gain on the speed error"),
            Param("kw", 2.0, "N m s", "gain on the yaw-rate error"),
        ],
    )

    def pd_law(**options):
        s = signal_symbols(["v", "psidot", "v_d", "psidot_d"])
        U1 = PD.symbol("kv") * (s["v_d"] - s["v"])
        U2 = PD.symbol("kw") * (s["psidot_d"] - s["psidot"])
        return Declaration(
            "pd",
            inputs=("v", "psidot", "v_d", "psidot_d"),
            outputs=("tau_R_cmd", "tau_L_cmd"),
            output_exprs=((U1 + U2) / 2, (U1 - U2) / 2),
            symbols=s,
            params=PD,
        )

    return BlockSpec("pd", PD, pd_law)


def short_pd() -> Block:
    """The short form, as in docs/architecture.md."""
    pd = wc.Block("pd", doc="PD on the wheel speeds")
    v, w, v_d, w_d = pd.inputs("v", "psidot", "v_d", "psidot_d")
    kv = pd.param("kv", 30.0, "N s", "gain on the speed error")
    kw = pd.param("kw", 2.0, "N m s", "gain on the yaw-rate error")
    U1, U2 = kv * (v_d - v), kw * (w_d - w)
    pd.outputs(tau_R_cmd=(U1 + U2) / 2, tau_L_cmd=(U1 - U2) / 2)
    return pd


FIELDS = (
    "name",
    "inputs",
    "states",
    "outputs",
    "output_exprs",
    "rate_exprs",
    "internals",
    "guards",
    "switching_times",
    "equations",
    "constraints",
    "discrete",
    "initial_exprs",
    "units",
    "roles",
)


def _content(decl: Declaration) -> dict:
    out = {f: getattr(decl, f) for f in FIELDS}
    out["symbols"] = dict(decl.symbols)
    out["params"] = (decl.params.prefix, decl.params.table(), decl.params.params)
    out["validate"] = decl.validate
    return out


def test_block_is_exported_lazily_and_is_a_blockspec():
    assert wc.Block is Block
    assert "Block" in dir(wc)
    pd = short_pd()
    assert isinstance(pd, BlockSpec)
    assert pd.key is None and pd.options == () and pd.doc == "PD on the wheel speeds"
    assert Block("pd2", key=("pd2", 1)).key == ("pd2", 1)
    assert "inputs=['v', 'psidot', 'v_d', 'psidot_d']" in repr(pd)


def test_short_form_gives_the_long_forms_declaration():
    short, long = short_pd(), long_pd()
    assert _content(short.build()) == _content(long.default)
    assert short.build() is short.default  # built once
    assert short.params.keys() == ("pd_kv", "pd_kw")
    assert short.check({"kv": 3.0}) == {"pd_kv": 3.0, "pd_kw": 2.0}


@pytest.fixture(scope="module")
def loops():
    return {
        "short": closed_loop("sim1", controller=declared_block(short_pd()), fused=True),
        "long": closed_loop("sim1", controller=declared_block(long_pd()), fused=True),
    }


def test_fused_loops_have_the_same_rates_and_outputs_at_random_states(loops):
    short, long = loops["short"], loops["long"]
    assert short.state_labels == long.state_labels
    assert short.output_labels == long.output_labels
    assert short.params.keys() == long.params.keys()
    rng = np.random.default_rng(7)
    x0 = initial_state(long, SCENARIOS["sim1"].plant_state)
    empty = np.zeros(0)
    for _ in range(50):
        x = x0 + rng.normal(scale=0.3, size=x0.size)
        t = float(rng.uniform(0.0, 20.0))
        params = {**long.params, "pd_kv": float(rng.uniform(5.0, 50.0))}
        np.testing.assert_array_equal(
            short.updfcn(t, x, empty, params), long.updfcn(t, x, empty, params)
        )
        np.testing.assert_array_equal(
            short.outfcn(t, x, empty, params), long.outfcn(t, x, empty, params)
        )


def test_fused_loops_give_the_same_table3_metrics(loops):
    x0 = initial_state(loops["long"], SCENARIOS["sim1"].plant_state)
    a = simulate(loops["short"], x0, 2.0, params={"pd_kv": 25.0}).metrics
    b = simulate(loops["long"], x0, 2.0, params={"pd_kv": 25.0}).metrics
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == pytest.approx(b[key], rel=1e-12, abs=1e-12), key


def test_block_runs_in_the_block_loop_too(loops):
    blocks = closed_loop("sim1", controller=declared_block(short_pd()), fused=False)
    x0 = initial_state(blocks, SCENARIOS["sim1"].plant_state)
    a = simulate(blocks, x0, 2.0, params={"pd_kv": 25.0}).metrics
    b = simulate(loops["short"], x0, 2.0, params={"pd_kv": 25.0}).metrics
    for key in a:
        assert b[key] == pytest.approx(a[key], rel=1e-3), key


# -- states, internals, guards, parameters --------------------------------------------


def _pi_block() -> Block:
    """A PI on the speed with an integral state, an internal and a guard."""
    pi = Block("pi")
    v, w, v_d, w_d = pi.inputs("v", "psidot", "v_d", "psidot_d", units={"v": "m/s"})
    kv = pi.param("kv", 30.0, "N s", "proportional gain")
    ki = pi.param("ki", 5.0, "N", "integral gain", low=0.0, high=100.0)
    kw = pi.param("kw", 2.0, "N m s")
    z = pi.state("z", initial=v_d, unit="m", role="integral")
    e = pi.internal("e", v_d - v)
    pi.rate(z, e)
    pi.guard(10.0 - sm.Abs(e), "speed error {value:.3g} m/s too large", "tau_R_cmd", e)
    U1, U2 = kv * e + ki * (z - v_d), kw * (w_d - w)
    pi.outputs(z, e=e, tau_R_cmd=(U1 + U2) / 2, tau_L_cmd=(U1 - U2) / 2, units={"z": "m"})
    return pi


def test_state_initial_unit_and_role_reach_the_declaration():
    pi = _pi_block()
    decl = pi.build()
    v_d = decl.symbols["v_d"]
    assert decl.states == ("z",)
    assert decl.initial_exprs == (v_d,)
    assert decl.roles == {"z": "integral"}
    assert decl.units == {"v": "m/s", "z": "m"}
    assert decl.outputs == ("z", "e", "tau_R_cmd", "tau_L_cmd")
    assert decl.output_exprs[0] == decl.symbols["z"]
    assert [s.name for s, _ in decl.internals] == ["e"]
    assert len(decl.guards) == 1 and not decl.discrete
    gain = Block("g")
    x = gain.input("x")
    k = gain.state("k", initial=1.5, role="gain")
    gain.rate(k, x**2)
    gain.outputs(k)
    assert gain.build().roles == {"k": "gain"}
    assert gain.build().initial_exprs == (sm.Float(1.5),)


def test_block_with_a_state_runs_in_both_loops():
    pi = _pi_block()
    sys = declared_block(pi)
    assert sys.state_labels == ["z"]
    fused = closed_loop("sim1", controller=sys, fused=True, compiled=False)
    blocks = closed_loop("sim1", controller=sys, fused=False)
    assert "pi_z" in fused.state_labels and "pi_ki" in fused.params
    x0 = initial_state(fused, SCENARIOS["sim1"].plant_state)
    a = simulate(fused, x0, 1.0).metrics
    b = simulate(blocks, initial_state(blocks, SCENARIOS["sim1"].plant_state), 1.0).metrics
    for key in a:
        assert a[key] == pytest.approx(b[key], rel=1e-3), key


def test_guard_of_a_block_fails_with_its_message():
    pi = _pi_block()
    blk = declared_block(pi)
    assert np.isfinite(blk.output(0.0, [0.0], [0.0, 0.0, 1.0, 0.0])).all()
    with pytest.raises(SimulationError, match=r"speed error 20 m/s too large"):
        blk.output(0.0, [0.0], [0.0, 0.0, 20.0, 0.0])


def test_bounded_and_matrix_parameters():
    b = Block("m")
    x, y = b.inputs("x", "y")
    K = b.param("K", [[1.0, 0.5], [0.0, 2.0]], "-", "gain matrix")
    c = b.param("c", 0.5, "-", "a bounded number", low=0.0, high=1.0)
    assert isinstance(K, sm.MatrixBase) and K.shape == (2, 2)
    out = K * sm.Matrix([x, y])
    b.outputs(u1=c * out[0], u2=out[1])
    assert b.params.param("K").kind == "matrix"
    assert isinstance(b.params.param("c"), BoundedParam) and b.params.param("c").kind == "real"
    with pytest.raises(ValueError, match=r"m_c = 1.5 is invalid: must be in \[0, 1\]"):
        b.check({"c": 1.5})
    sys = declared_block(b, {"K": np.eye(2)})
    assert sys.output(0.0, [], [2.0, 3.0]) == pytest.approx([1.0, 3.0])
    with pytest.raises(ValueError, match=r"block 'm2': the default of parameter m2_c = 2.0"):
        Block("m2").param("c", 2.0, low=0.0, high=1.0)
    with pytest.raises(ValueError, match=r"m3_k = -1.0 is invalid: must be > 0"):
        Block("m3").param("k", -1.0)
    assert Block("m4").param("k", -1.0, kind="real") == sm.Symbol("P_m4_k", real=True)
    with pytest.raises(ValueError, match=r"no option of kind 'choice'"):
        Block("m5").param("mode", "a", kind="choice")
    with pytest.raises(ValueError, match=r"kind = 'wide'"):
        Block("m6").param("k", 1.0, kind="wide")


def test_switching_time_parameter_allows_a_jump_in_time():
    b = Block("step")
    x = b.input("x")
    t_on = b.param("t_on", 1.0, "s", "when the gain steps", switching=True)
    b.outputs(y=sm.Piecewise((2 * x, b.time >= t_on), (x, True)))
    decl = b.build()
    assert decl.switching_times == ("step_t_on",)
    assert b.params.param("t_on").kind == "nonnegative"
    sys = declared_block(b)
    assert sys.output(2.0, [], [1.5]) == pytest.approx([3.0])
    c = Block("nostep")
    x = c.input("x")
    t_on = c.param("t_on", 1.0, "s")
    c.outputs(y=sm.Piecewise((2 * x, c.time >= t_on), (x, True)))
    with pytest.raises(ValueError, match=r"'nostep': output 'y' jumps in time"):
        c.build()


def test_discrete_block():
    d = Block("dpi", discrete=True)
    v, v_d = d.inputs("v", "v_d")
    ki = d.param("ki", 5.0, "N")
    z = d.state("z")
    d.update(z, z + d.sample_time * (v_d - v))
    d.outputs(tau_R_cmd=ki * z, tau_L_cmd=ki * z)
    decl = d.build()
    assert decl.discrete is True
    assert TS in decl.rate_exprs[0].free_symbols
    with pytest.raises(ValueError, match=r"block 'c' is continuous: .*rate\(state, expr\)"):
        c = Block("c")
        c.update(c.state("z"), 0)
    with pytest.raises(ValueError, match=r"block 'e' is discrete: .*update\(state, expr\)"):
        e = Block("e", discrete=True)
        e.rate(e.state("z"), 0)
    with pytest.raises(ValueError, match=r"block 'f' is continuous: it has no sample time"):
        Block("f").sample_time  # noqa: B018
    assert Block("f").time is TIME


# -- errors, each naming the block and the name ---------------------------------------


def test_repeated_name_is_refused():
    b = Block("b")
    b.input("v")
    with pytest.raises(ValueError, match=r"^block 'b': state name 'v' is already an input$"):
        b.state("v")
    with pytest.raises(ValueError, match=r"block 'b': input name 'v' is already an input"):
        b.input("v")
    with pytest.raises(ValueError, match=r"block 'b': parameter name 'v' is already an input"):
        b.param("v", 1.0)
    b.outputs(y=2 * sm.Symbol("v", real=True))
    with pytest.raises(ValueError, match=r"block 'b': output 'y' is declared twice"):
        b.outputs(y=1.0)
    with pytest.raises(ValueError, match=r"block 'b': internal name 'y' is already an output"):
        b.internal("y", 1.0)


def test_output_that_is_an_input_is_refused():
    b = Block("b")
    v = b.input("v")
    with pytest.raises(ValueError, match=r"block 'b': output 'v' is also an input"):
        b.outputs(v=2 * v)
    z = b.state("z")
    with pytest.raises(ValueError, match=r"block 'b': output 'z' is already a state"):
        b.outputs(z=2 * z)
    with pytest.raises(ValueError, match=r"positional output is a state or an internal"):
        b.outputs(v)


def test_name_that_is_not_an_identifier_is_refused():
    with pytest.raises(ValueError, match=r"Block 'my pd': the block's name must be an identifier"):
        Block("my pd")
    b = Block("b")
    with pytest.raises(ValueError, match=r"block 'b': input name 'v-d' is not an identifier"):
        b.input("v-d")
    with pytest.raises(ValueError, match=r"block 'b': state name 'class' is not an identifier"):
        b.state("class")
    with pytest.raises(ValueError, match=r"block 'b': output name '2x' is not an identifier"):
        b.outputs(**{"2x": 1.0})
    with pytest.raises(ValueError, match=r"block 'b': input name 't' is the time"):
        b.input("t")


def test_declaring_after_the_block_was_built_is_refused():
    pd = short_pd()
    declared_block(pd)
    for call in (
        lambda: pd.input("x"),
        lambda: pd.param("k", 1.0),
        lambda: pd.state("z"),
        lambda: pd.outputs(y=1.0),
        lambda: pd.internal("e", 1.0),
        lambda: pd.guard(sm.Symbol("v", real=True), "m", "v"),
    ):
        with pytest.raises(ValueError, match=r"block 'pd' is already built"):
            call()


def test_expressions_are_checked_at_the_call():
    b = Block("b")
    v = b.input("v")
    with pytest.raises(ValueError, match=r"block 'b': output 'y' uses \['k'\], not declared"):
        b.outputs(y=v * sm.Symbol("k"))
    with pytest.raises(ValueError, match=r"block 'b': output 'y' is the condition v > 1"):
        b.outputs(y=v > 1)
    with pytest.raises(ValueError, match=r"the sample time is a discrete block's"):
        b.outputs(y=v * TS)
    with pytest.raises(TypeError, match=r"must be a SymPy expression or a number"):
        b.outputs(y="v + 1")
    with pytest.raises(ValueError, match=r"initial value of state 'z' uses \['q'\]"):
        b.state("z", initial=sm.Symbol("q"))
    with pytest.raises(ValueError, match=r"role = 'speed'"):
        b.state("z", role="speed")
    z = b.state("z")
    with pytest.raises(ValueError, match=r"block 'b': state 'z' has no rate"):
        b.build()
    b.rate(z, -z)
    with pytest.raises(ValueError, match=r"the rate of state 'z' is given twice"):
        b.rate(z, z)
    with pytest.raises(ValueError, match=r"rate\('v'\): not a state"):
        b.rate("v", 1.0)
    assert b.build().states == ("z",)


def test_constant_guards():
    b = Block("b")
    v = b.input("v")
    b.guard(sm.Integer(1), "always holds", "v")  # dropped, no effect
    with pytest.raises(ValueError, match=r"block 'b': guard 'never holds' has the constant"):
        b.guard(-1.0, "never holds", "v")
    with pytest.raises(ValueError, match=r"block 'b': guard 'bool' has the boolean value v > 1"):
        b.guard(v > 1, "bool", "v")
    b.outputs(y=v)
    assert b.build().guards == ()


def test_the_architecture_docs_block_is_the_long_forms_declaration():
    import pathlib
    import re

    text = (pathlib.Path(__file__).parent.parent / "docs" / "architecture.md").read_text()
    section = text[text.index("### Declaring your own block") :]
    code = re.findall(r"```python\n(.*?)```", section, flags=re.S)[0]
    assert len(code.strip().splitlines()) <= 12
    namespace: dict = {}
    exec(compile(code, "architecture.md", "exec"), namespace)  # noqa: S102 - our own docs
    assert _content(namespace["pd"].build()) == _content(long_pd().default)
