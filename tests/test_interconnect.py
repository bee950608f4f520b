"""SortedInterconnectedSystem equals python-control's InterconnectedSystem.

Each comparison builds the same diagram twice and turns the second copy back
into the stock class (``sys.__class__ = control.InterconnectedSystem``), so the
two differ only in how the static signals are found.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from wmr_control.blocks.reference import reference_generator
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.interconnect import (
    SortedInterconnectedSystem,
    has_feedthrough,
    sorted_interconnect,
)
from wmr_control.loop.scenarios import SCENARIOS


def _pair(build):
    """The same diagram as a sorted and as a stock InterconnectedSystem."""
    fast, stock = build(), build()
    assert type(fast) is SortedInterconnectedSystem
    stock.__class__ = ct.InterconnectedSystem
    fast._update_params({})
    stock._update_params({})
    return fast, stock


def _random_loop_states(sys, rng, n):
    """States around the scenario's start, the pose near the reference at a random time."""
    x0 = initial_state(sys, SCENARIOS["sim1"].plant_state)
    index = {lbl: i for i, lbl in enumerate(sys.state_labels)}
    ref = reference_generator("sim1")
    out = []
    for _ in range(n):
        t = rng.uniform(0.0, 15.0)
        yr = ref.output(t, [0.0], [])
        x = x0 + rng.normal(scale=0.3, size=x0.size)
        x[index["wmr_x"]] = yr[0] + rng.uniform(-0.3, 0.3)
        x[index["wmr_y"]] = yr[1] + rng.uniform(-0.3, 0.3)
        x[index["wmr_psi"]] = yr[2] + rng.uniform(-0.8, 0.8)
        x[index["reference_psir_int"]] = yr[2] + rng.uniform(-0.5, 0.5)
        for lbl in sys.state_labels:
            if lbl.endswith(("_K1", "_K2", "_mu", "_K_v", "_K_psidot")):
                x[index[lbl]] = rng.uniform(0.8, 3.0)
        out.append((t, x))
    return out


@pytest.mark.parametrize("controller", ["oasmc", "asmc"])
def test_closed_loop_rhs_and_out_equal_stock(controller, rng):
    fast, stock = _pair(lambda: closed_loop("sim1", controller=controller, horizon=20.0))
    assert fast.state_labels == stock.state_labels
    assert fast.output_labels == stock.output_labels
    empty = np.zeros(0)
    for t, x in _random_loop_states(fast, rng, 25):
        np.testing.assert_array_equal(fast._rhs(t, x, empty), stock._rhs(t, x, empty))
        np.testing.assert_array_equal(fast._out(t, x, empty), stock._out(t, x, empty))


def test_closed_loop_with_parameter_overrides_equals_stock(rng):
    params = {"oasmc_lambda": 0.8, "kin_phi": 0.1, "plant_uncertainty_scale": 0.75}
    fast, stock = _pair(lambda: closed_loop("sim2", horizon=20.0))
    fast._update_params(params)
    stock._update_params(params)
    empty = np.zeros(0)
    for t, x in _random_loop_states(fast, rng, 10):
        t = t + 6.0  # after the uncertainty switch
        np.testing.assert_array_equal(fast._rhs(t, x, empty), stock._rhs(t, x, empty))


def test_closed_loop_responses_equal_stock():
    fast, stock = _pair(lambda: closed_loop("sim1", horizon=20.0))
    x0 = initial_state(fast, SCENARIOS["sim1"].plant_state)
    times = np.linspace(0.0, 0.2, 21)
    a = ct.input_output_response(fast, times, 0, x0, solve_ivp_kwargs={"rtol": 1e-6})
    b = ct.input_output_response(stock, times, 0, x0, solve_ivp_kwargs={"rtol": 1e-6})
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.outputs, b.outputs)


def test_sorted_evaluates_each_block_fewer_times(rng):
    """The point of sorting: fewer output calls per right-hand side than stock."""
    fast, stock = _pair(lambda: closed_loop("sim1", horizon=20.0))
    counts = {}

    def counting(sys, key):
        for blk in sys.syslist:
            original = blk._out

            def wrapped(t, x, u, _o=original, _n=blk.name):
                counts[(key, _n)] = counts.get((key, _n), 0) + 1
                return _o(t, x, u)

            blk._out = wrapped

    counting(fast, "fast")
    counting(stock, "stock")
    t, x = _random_loop_states(fast, rng, 1)[0]
    fast._rhs(t, x, np.zeros(0))
    stock._rhs(t, x, np.zeros(0))
    total_fast = sum(v for (k, _), v in counts.items() if k == "fast")
    total_stock = sum(v for (k, _), v in counts.items() if k == "stock")
    assert total_fast < total_stock
    assert max(v for (k, _), v in counts.items() if k == "fast") <= 2


# --------------------------------------------------------------------------- hand-made
def _chain_blocks():
    """plant x' = -x + u (state output); ctrl u = k (r - y) (feed-through);
    gain z = 3 u + y (feed-through, fed by ctrl): listed against the data flow."""
    plant = ct.nlsys(
        lambda t, x, u, p: [-x[0] + u[0] + 0.1 * math.sin(t)],
        None,
        inputs=["u"],
        outputs=["y"],
        states=["x"],
        name="plant",
    )
    ctrl = ct.nlsys(
        None,
        lambda t, x, u, p: [p["k"] * (u[0] - u[1])],
        inputs=["r", "y"],
        outputs=["u"],
        name="ctrl",
        params={"k": 2.5},
    )
    gain = ct.nlsys(
        None,
        lambda t, x, u, p: [3.0 * u[0] + u[1] ** 2],
        inputs=["u", "y"],
        outputs=["z"],
        name="gain",
    )
    filt = ct.nlsys(
        lambda t, x, u, p: [u[0] - x[0]],
        lambda t, x, u, p: [x[0] + 0.5 * u[0]],
        inputs=["z"],
        outputs=["w"],
        states=["xf"],
        name="filt",
    )
    return [filt, gain, ctrl, plant]


@pytest.mark.parametrize("order", ["reversed", "forward"])
def test_hand_made_interconnect_equals_stock(order, rng):
    def build():
        blocks = _chain_blocks()
        if order == "forward":
            blocks = blocks[::-1]
        return sorted_interconnect(
            blocks,
            inplist=["r"],
            outlist=["y", "u", "z", "w"],
            inputs=["r"],
            outputs=["y", "u", "z", "w"],
        )

    fast, stock = _pair(build)
    for _ in range(20):
        t = rng.uniform(0, 5)
        x = rng.normal(size=fast.nstates)
        u = rng.normal(size=1)
        np.testing.assert_array_equal(fast._rhs(t, x, u), stock._rhs(t, x, u))
        out = fast._out(t, x, u)
        np.testing.assert_array_equal(out, stock._out(t, x, u))
        # and by hand: y = x_plant, u = k (r - y), z = 3u + y^2, w = xf + z/2
        idx = {lbl: i for i, lbl in enumerate(fast.state_labels)}
        y = x[idx["plant_x"]]
        uc = 2.5 * (u[0] - y)
        z = 3 * uc + y**2
        np.testing.assert_allclose(out, [y, uc, z, x[idx["filt_xf"]] + 0.5 * z], rtol=1e-14)
    times = np.linspace(0, 2, 11)
    a = ct.input_output_response(fast, times, np.sin(times), [0.1, 0.2])
    b = ct.input_output_response(stock, times, np.sin(times), [0.1, 0.2])
    np.testing.assert_array_equal(a.outputs, b.outputs)


def test_direct_feedthrough_attribute():
    blocks = _chain_blocks()
    filt, gain, ctrl, plant = blocks
    assert not has_feedthrough(plant)  # outfcn None
    assert has_feedthrough(ctrl) and has_feedthrough(filt)
    filt.direct_feedthrough = True
    assert has_feedthrough(filt)
    src = ct.nlsys(
        lambda t, x, u, p: [1.0],
        lambda t, x, u, p: [x[0]],
        inputs=0,
        outputs=["r"],
        states=1,
        name="src",
    )
    assert not has_feedthrough(src)  # no inputs


def test_algebraic_loop_raises_like_stock():
    """Two static feed-through blocks in a loop (y1 = y2 + 1, y2 = 0.5 y1): RuntimeError."""

    def build():
        a = ct.nlsys(None, lambda t, x, u, p: [u[0] + 1.0], inputs=["b"], outputs=["a"], name="A")
        b = ct.nlsys(None, lambda t, x, u, p: [0.5 * u[0]], inputs=["a"], outputs=["b"], name="B")
        integ = ct.nlsys(
            lambda t, x, u, p: [u[0]], None, inputs=["a"], outputs=["q"], states=1, name="integ"
        )
        return sorted_interconnect([a, b, integ], inplist=[], outlist=["q"], outputs=["q"])

    fast, stock = _pair(build)
    for sys in (fast, stock):
        with pytest.raises(RuntimeError, match="algebraic loop"):
            sys._rhs(0.0, np.zeros(1), np.zeros(0))
        with pytest.raises(RuntimeError, match="algebraic loop"):
            sys._out(0.0, np.zeros(1), np.zeros(0))


def test_sorted_interconnect_keeps_params_and_signals():
    sys = closed_loop("sim1", horizon=20.0)
    stock_built = ct.interconnect(
        list(sys.syslist), inplist=[], outlist=sys.output_labels, outputs=sys.output_labels
    )
    assert sys.params == stock_built.params
    assert sys.state_labels == stock_built.state_labels
    np.testing.assert_array_equal(sys.connect_map, stock_built.connect_map)
