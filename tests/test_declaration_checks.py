"""Declarations checked on entry (as sympy.physics.mechanics' System.add_*):
each mistake is a one-line ValueError naming the declaration and the symbol,
at construction, not a wrong simulation later; and in a loop (assemble),
signals and parameter keys with one meaning each."""

from __future__ import annotations

import pytest
import sympy as sm

from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.assemble import assemble
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.builder import Block
from wmr_control.engine.declaration import TIME, BlockSpec, Declaration, Guard, signal_symbols

P = ParamSet("c", [Param("k", 2.0, "-", "a gain"), Param("t1", 1.0, "s", "a time", "nonnegative")])
K, T1 = P.symbol("k"), P.symbol("t1")


def decl(**kw) -> Declaration:
    """A small declaration: input a, state x, output y, with overrides."""
    s = signal_symbols(["a", "x"])
    base = dict(
        inputs=("a",),
        states=("x",),
        outputs=("y",),
        output_exprs=(K * s["x"],),
        rate_exprs=(s["a"] - s["x"],),
        symbols=s,
        params=P,
    )
    base.update(kw)
    return Declaration("c", **base)


A, X = sm.Symbol("a", real=True), sm.Symbol("x", real=True)


def test_the_base_declaration_is_accepted():
    assert decl().outputs == ("y",)


# -- internals ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("sym", "what"),
    [(A, r"its input 'a'"), (X, r"its state 'x'"), (TIME, "the time t"), (K, "P_c_k")],
)
def test_an_internal_may_not_redefine_a_signal(sym, what):
    with pytest.raises(
        ValueError, match=rf"^declaration 'c': internal {sym} would redefine .*{what}"
    ):
        decl(internals=((sym, 2 * A),))


def test_an_internal_defined_twice_is_refused():
    e = sm.Symbol("e", real=True)
    with pytest.raises(
        ValueError, match=r"declaration 'c': internal e would redefine its internal e"
    ):
        decl(internals=((e, A), (e, 2 * A)))


def test_a_signal_whose_symbol_is_the_time_or_a_parameter_is_refused():
    with pytest.raises(ValueError, match=r"declaration 'c': the symbol of input 't' is the time t"):
        decl(inputs=("t",), symbols={"t": TIME, "x": X}, rate_exprs=(-X,))
    with pytest.raises(ValueError, match=r"the symbol of state 'x' is the parameter symbol P_c_k"):
        decl(symbols={"a": A, "x": K}, output_exprs=(A,), rate_exprs=(A,))


# -- guards ---------------------------------------------------------------------------


def test_a_constant_guard_that_holds_is_dropped():
    kept = Guard(A - 1, "a small", "y")
    d = decl(guards=(Guard(sm.Integer(1), "always", "y"), kept, Guard(sm.pi - 3, "pi", "y")))
    assert d.guards == (kept,)


@pytest.mark.parametrize("value", [sm.Integer(-1), sm.Float(-1e-9), sm.nan, sm.zoo, sm.I])
def test_a_constant_guard_that_fails_is_an_error_at_declaration(value):
    with pytest.raises(ValueError, match=r"^declaration 'c': guard 'never' has the constant value"):
        decl(guards=(Guard(value, "never", "y"),))


def test_a_boolean_guard_is_refused():
    with pytest.raises(
        ValueError, match=r"declaration 'c': guard 'big' has the boolean value a > 1"
    ):
        decl(guards=(Guard(A > 1, "big", "y"),))


def test_a_guard_in_the_parameters_only_is_kept():
    """Not a constant: it depends on the values given to the loop."""
    assert len(decl(guards=(Guard(K - 1, "k small", "y"),)).guards) == 1


# -- booleans -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "expr", [A > 1, sm.And(A > 1, X < 2), sm.Eq(A, 0), sm.true, sm.Or(A > 0, X > 0)]
)
def test_a_boolean_output_or_rate_is_refused(expr):
    with pytest.raises(ValueError, match=r"^declaration 'c': output 'y' is the condition"):
        decl(output_exprs=(expr,))
    with pytest.raises(
        ValueError, match=r"^declaration 'c': the rate of state 'x' is the condition"
    ):
        decl(rate_exprs=(expr,))
    with pytest.raises(ValueError, match=r"^declaration 'c': internal e is the condition"):
        decl(internals=((sm.Symbol("e", real=True), expr),))
    with pytest.raises(ValueError, match=r"initial value of state 'x' is the condition"):
        decl(initial_exprs=(expr,))


def test_a_boolean_update_of_a_discrete_block_is_named_as_an_update():
    with pytest.raises(ValueError, match=r"the update of state 'x' is the condition"):
        decl(rate_exprs=(X > 1,), discrete=True)


def test_a_zero_one_signal_through_piecewise_is_accepted():
    d = decl(output_exprs=(sm.Piecewise((1, A > 1), (0, True)),))
    assert d.outputs == ("y",)


# -- jumps in time --------------------------------------------------------------------


@pytest.mark.parametrize(
    "expr",
    [
        sm.Piecewise((2 * A, TIME >= T1), (A, True)),
        sm.Piecewise((2 * A, TIME >= 3), (A, True)),
        A * sm.Heaviside(TIME - T1),
        sm.Piecewise((A, sm.And(TIME > 1, TIME < 2)), (0, True)),
    ],
)
def test_a_jump_in_time_needs_switching_times(expr):
    with pytest.raises(ValueError, match=r"^declaration 'c': output 'y' jumps in time at"):
        decl(output_exprs=(expr,))
    with pytest.raises(ValueError, match=r"^declaration 'c': the rate of state 'x' jumps in time"):
        decl(rate_exprs=(expr,))
    with pytest.raises(ValueError, match=r"^declaration 'c': internal e jumps in time"):
        decl(internals=((sm.Symbol("e", real=True), expr),))
    assert decl(output_exprs=(expr,), switching_times=("c_t1",)).outputs == ("y",)


def test_a_switch_on_a_signal_and_the_time_is_a_state_event_and_passes():
    """A condition that reads a signal is not a time event (no switching
    time could name it): accepted, as the reference's heading branch."""
    expr = sm.Piecewise((A, X > sm.sin(TIME)), (0, True))
    assert decl(output_exprs=(expr,)).outputs == ("y",)
    assert decl(output_exprs=(sm.sin(TIME) * A,)).outputs == ("y",)  # smooth in t


# -- outputs and inputs ----------------------------------------------------------------


def test_an_output_that_is_an_input_is_refused():
    with pytest.raises(ValueError, match=r"^declaration 'c': output 'a' is also one of its inputs"):
        decl(outputs=("a",))


# -- in a loop: assemble ------------------------------------------------------------------


def _source(name, outputs, *, params=None, states=(), inputs=()) -> Declaration:
    s = signal_symbols([*inputs, *states])
    return Declaration(
        name,
        inputs=inputs,
        states=states,
        outputs=outputs,
        output_exprs=tuple(sm.Integer(k + 1) for k in range(len(outputs))),
        rate_exprs=tuple(sm.S.Zero for _ in states),
        symbols=s,
        params=params or ParamSet(name, []),
    )


def test_assemble_refuses_a_repeated_output():
    with pytest.raises(ValueError, match=r"output 'v' of block 'b' is also an output of block 'a'"):
        assemble([("a", _source("a", ("v",))), ("b", _source("b", ("v",)))])


def test_assemble_refuses_an_output_that_is_an_external_input():
    with pytest.raises(
        ValueError, match=r"^output 'v' of block 'a' is also an external input of this program"
    ):
        assemble(
            [("a", _source("a", ("v",))), ("b", _source("b", ("y",), inputs=("v",)))],
            external=("v",),
        )


def test_assemble_refuses_two_states_with_one_label():
    with pytest.raises(
        ValueError,
        match=r"^state 'x' of block 'a_b' is labelled 'a_b_x', the label of a state of block 'a'",
    ):
        assemble(
            [
                ("a", _source("a", ("y",), states=("b_x",))),
                ("a_b", _source("a_b", ("z",), states=("x",))),
            ]
        )


def test_assemble_refuses_a_state_label_that_is_another_blocks_output():
    with pytest.raises(
        ValueError,
        match=r"^state 'x' of block 'p' is labelled 'p_x', which is an output of block 'q'",
    ):
        assemble([("p", _source("p", ("y",), states=("x",))), ("q", _source("q", ("p_x",)))])


def test_a_block_may_output_its_own_state():
    """The plant's x, y, psi ... (labels plant_x, outputs x)."""
    s = signal_symbols(["x"])
    own = Declaration(
        "w",
        states=("x",),
        outputs=("x",),
        output_exprs=(s["x"],),
        rate_exprs=(sm.S.One,),
        symbols=s,
    )
    assert assemble([("w", own)]).state_labels == ["w_x"]


def test_assemble_refuses_one_key_for_two_parameters():
    mine = ParamSet("kin", [Param("phi", 0.9, "-", "my own phi")])
    theirs = ParamSet("kin", [Param("phi", 0.5, "-", "the kinematic law's phi")])
    with pytest.raises(
        ValueError,
        match=r"^parameter 'kin_phi' of block 'pd' is another parameter than 'kin_phi' of block "
        r"'kinematic'",
    ):
        assemble(
            [
                ("kinematic", _source("k", ("a",), params=theirs)),
                ("pd", _source("pd", ("b",), params=mine)),
            ]
        )


def test_assemble_accepts_a_shared_parameter_set_and_a_union_holding_it():
    nominal = ParamSet("nominal", [Param("M", 6.64, "kg", "mass")])
    union = ParamSet.union(ParamSet("ctl", [Param("k", 1.0, "-", "gain")]), nominal)
    asm = assemble(
        [
            ("a", _source("a", ("u",), params=nominal)),
            ("b", _source("b", ("w",), params=nominal)),
            ("c", _source("c", ("z",), params=union)),
        ]
    )
    assert asm.outputs  # accepted


def test_a_users_block_with_a_key_of_another_block_is_refused_in_the_fused_loop():
    from wmr_control.loop.closed_loop import closed_loop

    # its keys would be plant_<name> (plant_M is the robot's mass); a block's
    # name is its parameter prefix, so the name is taken by the robot's block
    plant = Block("plant")
    v, v_d = plant.inputs("v", "v_d")
    m = plant.param("M", 1.0, "kg", "not the robot's mass")
    plant.outputs(tau_R_cmd=m * (v_d - v), tau_L_cmd=m * (v_d - v))
    with pytest.raises(ValueError, match=r"block names must be unique.*'plant'.*'plant'"):
        closed_loop("sim1", controller=declared_block(plant), fused=True, compiled=False)
    # its own, non-colliding keys are fine under its own name
    own = Block("mine")
    v, v_d = own.inputs("v", "v_d")
    g = own.param("M", 1.0, "kg")
    own.outputs(tau_R_cmd=g * (v_d - v), tau_L_cmd=g * (v_d - v))
    loop = closed_loop("sim1", controller=declared_block(own), fused=True, compiled=False)
    assert "mine_M" in loop.params


def test_the_spec_of_a_long_form_block_is_checked_the_same_way():
    spec = BlockSpec(
        "bad",
        ParamSet("bad", []),
        lambda: Declaration(
            "bad",
            inputs=("v",),
            outputs=("y",),
            output_exprs=(sm.Symbol("v", real=True) > 0,),
            symbols=signal_symbols(["v"]),
        ),
    )
    with pytest.raises(ValueError, match=r"declaration 'bad': output 'y'"):
        declared_block(spec)
