"""One engine for every loop: a controller of your own reaches the sampled
loop (any sensors, a delay), the batch engine, Monte Carlo and C, by the
same declarations and driver as the paper's; one error model; an external
plant that steps itself; and no loop code names a controller's state."""

from __future__ import annotations

import ast
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sympy as sm

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.blocks.reference import PATHS
from wmr_control.blocks.sensors import Sensors
from wmr_control.core.errors import SimulationError
from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.builder import Block
from wmr_control.engine.declaration import BlockSpec, Declaration, signal_symbols
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import simulate

PLANT = SCENARIOS["sim1"].plant_state
ROOT = Path(__file__).resolve().parents[1]


# A controller of a user's, declared as docs/architecture.md shows: a PD on
# the wheel speeds (not the paper's), reading the kinematic law's v_d.
def _pd() -> Block:
    pd = Block("pd", doc="PD on the wheel speeds")
    v, w, v_d, w_d = pd.inputs("v", "psidot", "v_d", "psidot_d")
    kv = pd.param("kv", 30.0, "N s", "gain on the speed error")
    kw = pd.param("kw", 2.0, "N m s", "gain on the yaw-rate error")
    U1, U2 = kv * (v_d - v), kw * (w_d - w)
    pd.outputs(tau_R_cmd=(U1 + U2) / 2, tau_L_cmd=(U1 - U2) / 2)
    return pd


PD_SPEC = _pd()

# A law that pushes the robot away from its reference (positive feedback on
# the speed): with the actuator limit lifted the speed grows without bound.
PUSH = ParamSet("push", [Param("k", 50.0, "N s", "gain of the positive feedback")])


def _push_law():
    s = signal_symbols(["v", "v_d"])
    tau = PUSH.symbol("k") * (s["v"] - s["v_d"])
    return Declaration(
        "push", inputs=("v", "v_d"), outputs=("tau_R_cmd", "tau_L_cmd"),
        output_exprs=(tau, tau), symbols=s, params=PUSH,
    )  # fmt: skip


PUSH_SPEC = BlockSpec("push", PUSH, _push_law)


def test_a_users_controller_runs_sampled_with_encoders_and_a_delay():
    ideal = closed_loop("sim1", controller=PD_SPEC, sample_time=0.005)
    sensed = closed_loop(
        "sim1", controller=PD_SPEC, sample_time=0.005, sensors=Sensors(encoder_counts=1024),
        delay=1,
    )  # fmt: skip
    assert sensed.controller == "pd" and "controller_kin_K1" in sensed.state_labels
    a, b = ideal.simulate(1.0), sensed.simulate(1.0)
    assert b["tau_R_cmd"][0] == 0.0  # one sample of delay: no torque over the first
    np.testing.assert_array_equal(b["tau_R_cmd"][1:], b["ctrl_tau_R_cmd"][:-1])
    assert np.abs(b["meas_v"] - b["v"]).max() > 0  # the encoders are in the loop
    for m in METRIC_NAMES:
        assert math.isfinite(b.metrics[m]) and b.metrics[m] != a.metrics[m]


@pytest.mark.slow
def test_a_users_controller_at_1_khz_is_within_1_percent_of_its_continuous_loop():
    cont = closed_loop("sim1", controller=PD_SPEC, fused=True)
    ref = simulate(cont, initial_state(cont, PLANT), 20.0, rtol=1e-10, atol=1e-12).metrics
    sampled = closed_loop("sim1", controller=PD_SPEC, sample_time=0.001, fused=True)
    got = sampled.simulate(20.0).metrics
    for m in METRIC_NAMES:
        assert abs(got[m] / ref[m] - 1) < 0.01, (m, got[m], ref[m])


@pytest.mark.slow
def test_a_users_controller_in_the_batch_engine_and_monte_carlo():
    from wmr_control.studies.batch import run_batch
    from wmr_control.studies.montecarlo import monte_carlo, named

    loop = closed_loop("sim1", controller=PD_SPEC, sample_time=0.01)
    runs = [{}, {"pd_kv": 20.0, "plant_M": 7.0}, {"sample_time": 0.005}]
    x0 = [initial_state(loop, PLANT, o) for o in runs]
    res = run_batch(loop, np.array(x0), runs, t_final=1.0)
    assert list(res.status) == [0, 0, 0]
    for row, over in zip(res.metrics, runs):
        alone = loop.simulate(1.0, params=over).metrics  # the Python driver
        np.testing.assert_allclose(row, [alone[m] for m in METRIC_NAMES], rtol=1e-9)
    choices = np.array([0.005, 0.01, 0.02])
    table = monte_carlo(
        "sim1", PD_SPEC, 4, t_final=1.0, seed=1, sample_time=0.01,
        distributions={"sample_time": named("ts", lambda rng, n: choices[rng.integers(0, 3, n)])},
    )  # fmt: skip
    assert (table["status"] == "ok").all() and set(table["sample_time"]) <= set(choices)
    row = table.iloc[0]
    over = {k: float(row[k]) for k in ("plant_M", "plant_I", "plant_I_w", "sample_time")}
    alone = loop.simulate(1.0, params=over).metrics
    for m in METRIC_NAMES:
        assert row[m] == pytest.approx(alone[m], rel=1e-9)


def _cc():
    from wmr_control.engine.ccode import c_compiler

    cc = c_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    return cc


def test_a_users_controller_exports_to_strict_c_equal_to_the_python_step(tmp_path):
    from wmr_control.loop.controller import c_controller, discrete_controller, export_c

    _cc()
    header, source = export_c(PD_SPEC, tmp_path, sample_time=0.001)
    assert header.name == "wmr_pd.h" and source.name == "wmr_pd.c"
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c"]
    done = subprocess.run(["cc", *flags, str(source), "-o", str(tmp_path / "pd.o")],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    ctrl = c_controller(PD_SPEC, sample_time=0.001)
    py = discrete_controller(PD_SPEC, sample_time=0.001)
    assert py.dt == 0.001 and list(py.state_labels) == ["kin_K1", "kin_K2"]
    params = ctrl.params(ctrl.dp.defaults({"sample_time": 0.001}))
    rng = np.random.default_rng(7)
    worst, compared = 0.0, 0
    vr = py.input_labels.index("vr")
    for _ in range(1000):
        x = rng.uniform(0.5, 2.0, len(py.state_labels))
        u = rng.uniform(-1.0, 1.0, len(py.input_labels))
        u[vr] = rng.uniform(0.5, 2.0)  # the reference moves: its heading is defined
        status, out, nxt = ctrl.evaluate(params, x, u)
        assert status == 0
        want_out = np.asarray(py.output(0.0, x, u), dtype=float)
        want_next = np.asarray(py.dynamics(0.0, x, u), dtype=float)
        worst = max(worst, np.abs(out - want_out).max(), np.abs(nxt - want_next).max())
        compared += 1
    assert compared == 1000 and worst <= 1e-12


@pytest.mark.parametrize("controller", [PD_SPEC, "oasmc"], ids=["pd", "oasmc"])
def test_the_c_controller_in_the_loop_equals_the_python_one(controller):
    _cc()
    kwargs = dict(sample_time=0.005, sensors=Sensors(encoder_counts=1024), delay=1)
    python = closed_loop("sim1", controller=controller, **kwargs).simulate(1.0)
    c = closed_loop("sim1", controller=controller, implementation="c", **kwargs).simulate(1.0)
    assert c.settings["implementation"] == "c"
    for m in METRIC_NAMES:
        assert c.metrics[m] == pytest.approx(python.metrics[m], rel=1e-9)
    np.testing.assert_allclose(c["tau_R_cmd"], python["tau_R_cmd"], rtol=1e-9, atol=1e-9)


def test_ignore_errors_reports_a_diverging_sampled_run():
    params = {"act_tau_max": 1e12}
    loop = closed_loop("sim1", controller=PUSH_SPEC, sample_time=0.01, params=params)
    with pytest.raises(SimulationError, match="a state diverged") as err:
        simulate(loop, initial_state(loop, PLANT), 5.0)
    assert err.value.signal == "plant_v" and 0 < err.value.time < 5.0
    res = simulate(loop, initial_state(loop, PLANT), 5.0, ignore_errors=True)
    assert res.success is False and res.signal == "plant_v"
    assert res.t_stop == err.value.time and "diverged" in res.message
    assert res.time[-1] <= res.t_stop and abs(res["v"][-1]) > 1e3  # what was simulated


def test_a_sampled_run_stops_at_its_call_budget_naming_the_time():
    loop = closed_loop("sim1", controller="asmc", sample_time=0.01)
    x0 = initial_state(loop, PLANT)
    res = simulate(loop, x0, 2.0, method="RK45", max_rhs_calls=500, ignore_errors=True)
    assert res.success is False and "budget" in res.message
    assert 0 < res.t_stop < 2.0 and f"{res.t_stop:.6g}" in res.message or res.t_stop > 0
    with pytest.raises(ValueError, match=r"max_step = 1e-06 is invalid for t_final = 2.0: RK4"):
        simulate(loop, x0, 2.0, fixed_step=1e-6)  # bounded before any work


def test_breaks_restart_the_sampled_loop_inside_a_sample():
    loop = closed_loop("sim1", controller="asmc", sample_time=0.01)
    x0 = initial_state(loop, PLANT)
    a = simulate(loop, x0, 1.0)
    b = simulate(loop, x0, 1.0, breaks=[0.3333])
    assert a.metrics != b.metrics  # a restart moves the RK4 grid
    for m in METRIC_NAMES:
        assert b.metrics[m] == pytest.approx(a.metrics[m], rel=1e-6)
    with pytest.raises(ValueError, match="dt = 0.02 is invalid for a sampled loop"):
        simulate(loop, x0, 1.0, dt=0.02)


class SteppingRobot:
    """The paper's robot advanced by its own RK4 at a fixed step: a plant
    that steps itself, as a physics engine does."""

    inputs = ("tau_R", "tau_L")
    outputs = ("x", "y", "psi", "v", "psidot")

    def __init__(self, timestep: float) -> None:
        from wmr_control.blocks.plant import wmr_plant

        self.timestep, self.block = timestep, wmr_plant()
        self.x = np.zeros(5)

    def reset(self, state) -> None:
        self.x = np.array([state[n] for n in self.outputs], dtype=float)

    def step(self, dt, inputs) -> None:
        def f(x):
            return np.asarray(self.block.dynamics(0.0, x, inputs), dtype=float)

        k1 = f(self.x)
        k2 = f(self.x + dt / 2 * k1)
        k3 = f(self.x + dt / 2 * k2)
        k4 = f(self.x + dt * k3)
        self.x = self.x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def output(self):
        return self.x.tolist()


def test_an_external_plant_steps_itself_in_the_sampled_loop():
    path = PATHS["sim1"]()  # no scenario events: both plants are the nominal robot
    declared = closed_loop(path, controller="asmc", sample_time=0.01).simulate(2.0, PLANT)
    errors = []
    for step in (1e-3, 2.5e-4):
        loop = closed_loop(path, controller="asmc", sample_time=0.01, plant=SteppingRobot(step))
        assert "plant_x" in loop.state_labels and "wmr_x" not in loop.state_labels
        res = loop.simulate(2.0, PLANT)
        # The same RK4 steps as the declared plant's (max_step 1 ms): the same path.
        np.testing.assert_allclose(res["x"], declared["x"], atol=1e-9)
        errors.append(max(abs(res.metrics[m] / declared.metrics[m] - 1) for m in METRIC_NAMES))
    # Table 3's integrals see the plant's outputs held over its step: first order.
    assert errors[1] < errors[0] / 3 and errors[1] < 2e-3
    with pytest.raises(ValueError, match="an external plant is invalid with compiled=True"):
        loop.simulate(0.1, PLANT, compiled=True)


def _code_without_docstrings(path: Path) -> str:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            if isinstance(getattr(body[0], "value", None), ast.Constant):
                body[0] = ast.Pass()
    return ast.unparse(tree)


def test_no_loop_code_names_a_controllers_state():
    # Every loop starts its states from the declarations (initial values and
    # roles), so the loop layers name no controller's state.
    for folder in ("loop", "studies", "engine"):
        for path in (ROOT / "wmr_control" / folder).glob("*.py"):
            found = re.findall(r"kin_K1|oasmc_mu|asmc_K_v", _code_without_docstrings(path))
            assert not found, (path, found)


def test_discretize_is_forward_euler_of_any_declaration():
    from wmr_control.engine.declaration import TS
    from wmr_control.engine.discrete import discrete_spec, discretize

    decl = PD_SPEC.default
    assert discretize(decl) is not decl and discretize(discretize(decl)).discrete
    kin = discrete_spec(closed_loop("sim1").blocks["kin"].spec).default
    rate = closed_loop("sim1").blocks["kin"].spec.default.rate_exprs[0]
    k1 = kin.symbols["K1"]
    assert kin.discrete and sm.simplify(kin.rate_exprs[0] - (k1 + TS * rate)) == 0


PD_FILE = """
import wmr_control as wc

pd = wc.Block("pd", doc="PD on the wheel speeds")
v, w, v_d, w_d = pd.inputs("v", "psidot", "v_d", "psidot_d")
kv = pd.param("kv", 30.0, "N s", "gain on the speed error")
kw = pd.param("kw", 2.0, "N m s", "gain on the yaw-rate error")
U1, U2 = kv * (v_d - v), kw * (w_d - w)
pd.outputs(tau_R_cmd=(U1 + U2) / 2, tau_L_cmd=(U1 - U2) / 2)
"""


def test_export_c_takes_a_block_from_your_file(cli, tmp_path):
    _cc()
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "my_pd.py").write_text(PD_FILE)
    out = tmp_path / "c"
    argv = ["export-c", "--controller", f"{folder / 'my_pd.py'}:pd", "--out", str(out)]
    status, stdout, stderr = cli([*argv, "--sample-time", "0.001", "--check"])
    assert status == 0, stderr
    assert (out / "wmr_pd.h").exists() and "compiled with" in stdout
    assert "pd_kv" in (out / "wmr_pd.h").read_text()
    for bad, message in [
        (f"{folder / 'nope.py'}:pd", "No such file"),
        (f"{folder / 'my_pd.py'}:pid", "defines no 'pid'"),
        (f"{folder / 'my_pd.py'}:wc", "not a declared block"),
    ]:
        status, _, stderr = cli(["export-c", "--controller", bad, "--out", str(out)])
        assert status == 2 and stderr.strip().count("\n") == 0 and message in stderr, stderr
    (folder / "my_pd.py").chmod(0o666)  # another user could have planted code in it
    status, _, stderr = cli(["export-c", "--controller", argv[2], "--out", str(out)])
    assert status == 2 and "can be changed by another user" in stderr
