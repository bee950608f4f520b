"""A robot read from URDF through every loop: block and fused loops agree,
``run_batch`` equals single runs, a model error through ``nominal_robot``,
both controllers, and what ``closed_loop`` refuses.

The robot is ``tests/fixtures/urdf/mast_casters.urdf`` (20.3 kg: platform,
sensor mast, lidar, off-centre payload, two lumped casters, wheels with
mass): nothing in it is the paper's robot. Loops are built with
``compiled=False`` (generated Python, no numba) except where ``run_batch``
needs the machine code, which is compiled into the session's cache
(tests/conftest.py). The robot is read once per session (``mast_robot``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.evaluate import BlockLoop
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import simulate

URDF = Path(__file__).resolve().parent / "fixtures" / "urdf" / "mast_casters.urdf"
PLANT_STATE = SCENARIOS["sim1"].plant_state
TIGHT = dict(method="RK45", rtol=1e-9, atol=1e-11)


@pytest.fixture(scope="module")
def robot(mast_robot):
    return mast_robot


@pytest.fixture(scope="module")
def loops(robot):
    """The OASMC loop of Simulation I, fused (generated Python) and as blocks."""
    fused = closed_loop("sim1", robot=robot, fused=True, compiled=False)
    blocks = closed_loop("sim1", robot=robot, fused=False)
    return fused, blocks


def _tracking(result, after: float) -> float:
    """Largest posture error |q1|, |q2| (m), |q3| (rad) from ``after`` s on."""
    keep = result.t >= after
    return max(float(np.max(np.abs(result.signals[q][keep]))) for q in ("q1", "q2", "q3"))


def test_description_reaches_the_loop(robot, loops):
    fused, blocks = loops
    assert fused.state_labels == blocks.state_labels
    assert fused.output_labels == blocks.output_labels
    assert set(fused.params) == set(blocks.params)
    # the plant carries the description's numbers under its parameter names,
    # the controller's nominal model the same numbers (nominal_robot = robot)
    assert fused.params["plant_m_platform"] == pytest.approx(robot.platform.mass)
    payload = next(b for b in robot.bodies if b.name == "payload")
    assert fused.params["nominal_m_payload"] == pytest.approx(payload.mass)
    for name in ("m_platform", "Izz_platform", "m_wheel_R", "Ispin_L", "r_R", "d"):
        assert fused.params[f"plant_{name}"] == fused.params[f"nominal_{name}"], name
    assert fused.params["plant_d"] == pytest.approx(robot.half_track)


def test_fused_equals_block_loop_at_50_random_states(loops, rng):
    fused, blocks = loops
    rhs, out = BlockLoop(blocks).functions({})
    x0 = initial_state(blocks, PLANT_STATE)
    labels = fused.state_labels
    gains = [labels.index(k) for k in ("kin_K1", "kin_K2", "oasmc_mu")]
    empty = np.zeros(0)
    worst_rhs = worst_out = 0.0
    for _ in range(50):
        x = x0 + rng.normal(scale=0.3, size=x0.size)
        x[gains] = np.abs(x[gains]) + 0.01  # adaptive gains stay positive
        t = rng.uniform(0.0, 12.0)  # before and after the mass (5 s) and friction (8 s) events
        a, b = fused.updfcn(t, x, empty, fused.params), rhs(t, x)
        ya, yb = fused.outfcn(t, x, empty, fused.params), out(t, x)
        assert np.all(np.isfinite(b)) and np.all(np.isfinite(yb))
        worst_rhs = max(worst_rhs, np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-9)))
        worst_out = max(worst_out, np.max(np.abs(ya - yb) / np.maximum(np.abs(yb), 1e-9)))
    assert worst_rhs < 1e-9, worst_rhs
    assert worst_out < 1e-9, worst_out


def test_fused_and_block_loop_give_the_same_metrics(loops):
    """2 s of Simulation I, tolerances tight enough that the steps agree."""
    fused, blocks = loops
    a = simulate(fused, initial_state(fused, PLANT_STATE), 2.0, **TIGHT)
    b = simulate(blocks, initial_state(blocks, PLANT_STATE), 2.0, **TIGHT)
    assert a.success and b.success
    for key, value in b.metrics.items():
        assert np.isfinite(value) and value > 0, (key, value)
        assert a.metrics[key] == pytest.approx(value, rel=1e-7), key
    np.testing.assert_allclose(a.x[:, -1], b.x[:, -1], rtol=1e-7, atol=1e-9)


def test_nominal_robot_is_the_nominal_parameters(robot, loops):
    """A 20 % heavier nominal description gives the loop the description's
    numbers: the same rates as the nominal robot's loop with every
    ``nominal_`` mass and inertia scaled by 1.2 (same structure)."""
    _, blocks = loops
    heavy = robot.scaled(1.2)
    assert heavy.total_mass() == pytest.approx(1.2 * robot.total_mass())
    err = closed_loop("sim1", robot=robot, nominal_robot=heavy, fused=False)
    scaled = {
        k: 1.2 * v
        for k, v in blocks.params.items()
        if k.startswith("nominal_")
        and k.split("_", 1)[1].startswith(("m_", "Izz_", "Ispin_", "Idiam_"))
    }
    assert {"nominal_m_platform", "nominal_Izz_payload", "nominal_Ispin_R"} <= set(scaled)
    for key, value in scaled.items():
        assert err.params[key] == pytest.approx(value, rel=1e-12), key
    for key in ("plant_m_platform", "plant_Izz_platform", "nominal_x_payload", "nominal_d"):
        assert err.params[key] == blocks.params[key], key
    x = initial_state(err, PLANT_STATE)
    a = BlockLoop(err).functions({})[0](1.0, x)
    b = BlockLoop(blocks).functions(scaled)[0](1.0, x)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    c = BlockLoop(blocks).functions({})[0](1.0, x)
    assert not np.allclose(a, c)  # the nominal model matters to the controller


def test_model_error_changes_the_result_but_keeps_tracking(robot, loops):
    fused, _ = loops
    err = closed_loop(
        "sim1", robot=robot, nominal_robot=robot.scaled(1.2), fused=True, compiled=False
    )
    runs = {
        name: simulate(loop, initial_state(loop, PLANT_STATE), 10.0, method="RK45")
        for name, loop in (("exact", fused), ("error", err))
    }
    exact, error = runs["exact"].metrics, runs["error"].metrics
    assert all(r.success for r in runs.values())
    changed = max(abs(error[k] - exact[k]) / exact[k] for k in exact)
    assert changed > 0.01, (exact, error)
    for name, result in runs.items():
        assert all(np.isfinite(v) for v in result.metrics.values()), name
        # the start is off the path (errors up to 0.58); from 5 s on (through
        # the 25 % mass jump at 5 s and the friction at 8 s) they stay below 0.1
        assert _tracking(result, after=5.0) < min(0.1, 0.2 * _tracking(result, 0.0)), name


def test_asmc_runs_on_the_urdf_robot(robot):
    exact = closed_loop("sim1", controller="asmc", robot=robot, fused=True, compiled=False)
    err = closed_loop(
        "sim1",
        controller="asmc",
        robot=robot,
        nominal_robot=robot.scaled(1.2),
        fused=True,
        compiled=False,
    )
    assert exact.params["nominal_m_platform"] == pytest.approx(robot.platform.mass)
    assert err.params["nominal_m_platform"] == pytest.approx(1.2 * robot.platform.mass)
    results = [
        simulate(lp, initial_state(lp, PLANT_STATE), 10.0, method="RK45") for lp in (exact, err)
    ]
    for result in results:
        assert result.success
        assert all(np.isfinite(v) and v > 0 for v in result.metrics.values()), result.metrics
        assert _tracking(result, after=5.0) < min(0.1, 0.2 * _tracking(result, 0.0))
    assert results[0].metrics != results[1].metrics


@pytest.mark.slow
def test_run_batch_equals_single_runs(loops):
    """Two parameter sets (platform mass and payload -20 % / +20 %) in one
    batch (numba, compiled into the session's cache) against ``simulate``."""
    from wmr_control.studies.batch import run_batch

    fused, _ = loops
    base = fused.params
    sets = [
        {
            "plant_m_platform": base["plant_m_platform"] * f,
            "plant_m_payload": base["plant_m_payload"] * f,
        }
        for f in (0.8, 1.2)
    ]
    x0 = initial_state(fused, PLANT_STATE)
    batch = run_batch(fused, x0, sets, t_final=5.0, rtol=1e-8, atol=1e-10)
    assert batch.ok.all(), batch.messages
    singles = [
        simulate(fused, x0, 5.0, params=p, method="RK45", rtol=1e-8, atol=1e-10).metrics
        for p in sets
    ]
    for row, single in zip(batch.metrics_dicts(), singles):
        for key, value in single.items():
            assert row[key] == pytest.approx(value, rel=1e-3), key
    assert batch.metrics_dicts()[0] != batch.metrics_dicts()[1]


@pytest.mark.parametrize("bad", ["mast_casters.urdf", 3.0, {"m_platform": 12.0}])
@pytest.mark.parametrize("which", ["robot", "nominal_robot"])
def test_closed_loop_refuses_what_is_not_a_robot(bad, which):
    with pytest.raises(TypeError, match=r"WMRVariant or a Robot, got") as info:
        closed_loop("sim1", fused=False, **{which: bad})
    assert repr(bad) in str(info.value)


def test_docs_section_runs_as_written(loops, tmp_path, monkeypatch):
    """The ``py`` blocks of "Your robot through the loop" in docs/robots.md."""
    import re
    import shutil

    text = (Path(__file__).resolve().parents[1] / "docs" / "robots.md").read_text()
    section = text.split("## Your robot through the loop", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```py\n(.*?)```", section, re.S)
    assert len(blocks) == 3
    shutil.copy(URDF, tmp_path / "my_robot.urdf")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(blocks[0], scope)  # noqa: S102 - the project's own documentation
    first = scope["result"].metrics
    assert all(np.isfinite(v) and v > 0 for v in first.values())
    exec(blocks[1], scope)  # noqa: S102
    assert scope["wrong"].params["nominal_m_platform"] == pytest.approx(1.2 * 12.0)
    exec(blocks[2], scope)  # noqa: S102
    assert "Ispin_R" in scope["names"] and "m_payload" in scope["names"]
    assert scope["result"].metrics != first  # the heavier platform changed the run


def test_monte_carlo_samples_the_descriptions_masses_by_name(robot):
    """monte_carlo(robot=...) runs your robot and, by default, spreads its
    own masses and inertias (plant_m_platform …), not the paper's M, I, I_w."""
    from wmr_control.studies.montecarlo import monte_carlo

    # the OASMC: the batch kernel of this robot's loop that notebook 07 and the
    # slow batch test compile too (one compile per machine instead of two)
    table = monte_carlo("sim1", "oasmc", samples=4, t_final=1.0, seed=0, robot=robot)
    assert (table["status"] == "ok").all()
    assert "plant_m_platform" in table.columns and "plant_M" not in table.columns
    assert table["plant_m_platform"].nunique() == 4


def test_physical_limit_of_your_robot(robot):
    """The optimal-control bound runs on a URDF robot (its plant declaration,
    its own wheel friction): a finite value that its re-simulation reproduces,
    below what the ASMC reaches on the same robot over the same horizon."""
    from wmr_control.loop.simulate import run_scenario
    from wmr_control.studies.optimal import physical_limit

    res = physical_limit(
        "sim1", "int_q1_sq", horizon=1.0, variant=robot, n=10, max_n=20,
        guesses=("zero", "reference"), random_starts=1, refine=False,
    )  # fmt: skip
    assert res.solver_converged and np.isfinite(res.bound) and res.bound > 0
    assert res.resimulated == pytest.approx(res.bound, rel=1e-3)
    ours = run_scenario("sim1", "asmc", t_final=1.0, robot=robot, compiled=False)
    assert res.bound < ours.metrics["int_q1_sq"]
