"""The naming rule (a block's name is its parameter prefix) and the old names."""

from __future__ import annotations

import numpy as np
import pytest

from wmr_control.core.names import (
    RENAMED_BLOCKS,
    current_block_name,
    current_choice,
    current_label,
)
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.output.response import SimulationResponse


@pytest.fixture(scope="module")
def loop():
    return closed_loop("sim1", fused=False)


def test_each_paper_block_is_named_by_its_parameter_prefix(loop):
    for name, block in loop.blocks.items():
        prefix = block.spec.params.prefix
        assert prefix in (name, ""), (name, prefix)  # '': a union (the OASMC's)
        # every key is the block's own, or the controllers' shared nominal model
        assert all(k.startswith((f"{name}_", "nominal_")) for k in block.params), name
        assert all(s.startswith(f"{name}_") for s in loop.state_labels if s.startswith(name))
    assert {"kin_K1", "kin_K2", "plant_x", "oasmc_mu"} <= set(loop.state_labels)
    assert not any(s.startswith(tuple(f"{o}_" for o in RENAMED_BLOCKS)) for s in loop.state_labels)


@pytest.mark.parametrize(("old", "new"), sorted(RENAMED_BLOCKS.items()))
def test_an_old_block_name_finds_its_block_with_a_deprecation(loop, old, new):
    with pytest.warns(DeprecationWarning, match=rf"'{old}' is now '{new}'"):
        assert loop.blocks[old] is loop.blocks[new]
    with pytest.warns(DeprecationWarning):
        assert old in loop.blocks
    assert loop.blocks.get("nothing") is None and "nothing" not in loop.blocks


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("wmr_x", "plant_x"),
        ("kinematic_K1", "kin_K1"),
        ("controller_kinematic_K2", "controller_kin_K2"),
        ("actuator_tau", "act_tau"),
    ],
)
def test_an_old_label_maps_to_the_new_with_a_deprecation(old, new):
    with pytest.warns(DeprecationWarning, match=rf"'{old}' is now '{new}'"):
        assert current_label(old) == new


def test_a_label_that_exists_or_is_not_old_is_left_alone(recwarn):
    assert current_label("wmr_x", known=("wmr_x",)) == "wmr_x"  # a user's own label
    assert current_label("plant_x") == "plant_x"
    assert current_label("kinematics_x") == "kinematics_x"  # not 'kinematic_'
    assert current_block_name("oasmc") == "oasmc"
    assert not [w for w in recwarn if issubclass(w.category, DeprecationWarning)]


def test_a_response_finds_a_state_by_its_old_label():
    t = np.linspace(0.0, 1.0, 3)
    res = SimulationResponse(t, {"q1": t}, {"plant_x": t + 1.0, "kin_K1": 2 * t})
    with pytest.warns(DeprecationWarning, match="'wmr_x' is now 'plant_x'"):
        np.testing.assert_array_equal(res["wmr_x"], t + 1.0)
    with pytest.warns(DeprecationWarning, match="'kinematic_K1' is now 'kin_K1'"):
        np.testing.assert_array_equal(res.states["kinematic_K1"], 2 * t)
    with pytest.raises(KeyError, match="no signal 'wmr_q'"):
        res["wmr_q"]


def test_a_hand_built_loop_with_the_old_block_names_gets_its_initial_state(loop):
    import control as ct

    import wmr_control as wc

    old = {
        "kin": wc.kinematic_controller(name="kinematic"),
        "act": wc.actuator_saturation(name="actuator"),
        "plant": wc.wmr_plant(name="wmr"),
    }
    blocks = [old.get(name, blk) for name, blk in loop.blocks.items()]
    outputs = [o for b in blocks for o in b.output_labels]
    by_hand = ct.interconnect(blocks, inplist=[], outlist=outputs, outputs=outputs)
    by_hand.params = dict(loop.params)
    assert "wmr_x" in by_hand.state_labels and "kinematic_K1" in by_hand.state_labels
    start = [0.1, -0.2, 0.3, 0.5, 0.05]
    with pytest.warns(DeprecationWarning):
        x0 = initial_state(by_hand, start)
    np.testing.assert_array_equal(x0, initial_state(loop, start))


def test_sdot_has_one_name_and_the_sampled_difference_is_its_old_one():
    assert current_choice("sdot", "measured") == "measured"
    assert current_choice("sdot", "filter") == "filter"
    with pytest.warns(DeprecationWarning, match="sdot='difference'.*sdot='measured'"):
        assert current_choice("sdot", "difference") == "measured"
    from wmr_control.loop.controller import controller_parts

    with pytest.warns(DeprecationWarning):
        old = controller_parts("oasmc", sdot="difference")
    new = controller_parts("oasmc", sdot="measured")
    assert [n for n, _ in old] == [n for n, _ in new] == ["kin", "oasmc", "diff"]
    assert [s.key for _, s in old] == [s.key for _, s in new]
