"""The controllers as C: compiled with -Werror, equal to the Python discrete
controller at random inputs, guards as return codes, a closed loop with the
C step equal to the Python one."""

from __future__ import annotations

import re

import numpy as np
import pytest

from wmr_control.engine.ccode import CFLAGS, CompilerNotFound, c_compiler, compile_library

pytestmark = pytest.mark.skipif(
    c_compiler() is None, reason="no C compiler on this machine ($CC, cc, gcc or clang)"
)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    folder = tmp_path_factory.getbasetemp() / "wmr_sampled_cache"
    mp.setenv("WMR_CONTROL_CACHE", str(folder))
    yield folder
    mp.undo()


@pytest.fixture(scope="module", params=["oasmc", "asmc"])
def built(request, cache, tmp_path_factory):
    """(controller, CController, python discrete block, folder) for Ts = 5 ms."""
    from wmr_control.engine.ccode import CController
    from wmr_control.loop.sampled import (
        MEASUREMENTS,
        REFERENCE,
        controller_program,
        discrete_controller,
        export_c,
    )

    name = request.param
    out = tmp_path_factory.mktemp(f"c_{name}")
    h, c = export_c(name, out, sample_time=0.005)
    so = compile_library(c, out / f"lib{name}.so")
    dp = controller_program(name)
    lib = CController(so, dp, f"wmr_{name}", MEASUREMENTS, REFERENCE)
    py = discrete_controller(name, sample_time=0.005)
    return name, lib, py, out


def _random_sample(rng, dp):
    """A plausible state and input (so that most guards hold)."""
    x = []
    for label in dp.state_labels:
        if label.endswith(("K1", "K2", "_mu", "K_v", "K_psidot")):
            x.append(rng.uniform(0.8, 3.0))
        elif "u2_" in label:
            x.append(rng.uniform(-5, 5))
        elif "psidot" in label:
            x.append(rng.uniform(-2, 2))
        else:
            x.append(rng.uniform(-0.2, 1.5))
    ref = {
        "xr": rng.uniform(-1, 1),
        "yr": rng.uniform(-1, 1),
        "psir": rng.uniform(-4, 4),
        "vr": rng.uniform(0.2, 1.5),
        "vr_dot": rng.uniform(-1, 1),
        "psidot_r": rng.uniform(-2, 2),
        "vr_ddot": rng.uniform(-2, 2),
        "psidot_r_dot": rng.uniform(-3, 3),
    }
    meas = {
        "x": ref["xr"] + rng.normal(0, 0.2),
        "y": ref["yr"] + rng.normal(0, 0.2),
        "psi": ref["psir"] + rng.normal(0, 0.5),
        "v": rng.uniform(0.0, 1.5),
        "psidot": rng.uniform(-2, 2),
    }
    u = [{**ref, **meas}[n] for n in dp.input_labels]
    return np.array(x), np.array(u)


def test_compiles_with_the_strict_flags_and_uses_only_math_h(built):
    name, _, _, out = built
    assert CFLAGS == ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
    header = (out / f"wmr_{name}.h").read_text()
    source = (out / f"wmr_{name}.c").read_text()
    includes = re.findall(r"#include\s*(\S+)", header + source)
    assert sorted(includes) == sorted(["<math.h>", f'"wmr_{name}.h"'])
    for word in ("malloc", "calloc", "free(", "static ", "M_PI"):
        assert word not in source, word
    # No variable at file scope: every line outside a function is a
    # declaration of a function, a comment, a directive or blank.
    depth = 0
    for line in source.splitlines():
        if depth == 0 and line.strip() and not line.startswith(("/*", "#", "}", "{", " ")):
            assert "(" in line or line.endswith(","), line
        depth += line.count("{") - line.count("}")
    assert f"int wmr_{name}_step(" in header and f"void wmr_{name}_init(" in header


def test_a_compile_error_is_reported(tmp_path):
    bad = tmp_path / "bad.c"
    bad.write_text("int f(void) { int unused; return 0; }\n")
    with pytest.raises(RuntimeError, match="unused"):
        compile_library(bad, tmp_path / "libbad.so")


def test_c_equals_python_at_random_inputs(built, rng):
    name, lib, py, _ = built
    dp = py.program
    params = lib.params(py.params)
    vector = dp.vector(py.params)
    fn = py.step_function
    n_res = dp.n_outputs + len(dp.state_labels)
    compared = worst = 0
    for _ in range(1500):
        x, u = _random_sample(rng, dp)
        status, out, nxt = lib.evaluate(params, x, u)
        ref = [0.0] * n_res
        expected = fn(0.0, [*x, *u], vector, ref)
        assert status == expected
        if status:
            continue
        got, ref = np.concatenate([out, nxt]), np.array(ref)
        scale = np.maximum(np.abs(ref), 1e-300)
        worst = max(worst, float(np.max(np.abs(got - ref) / scale)))
        compared += 1
    assert compared >= 1000
    assert worst <= 1e-12


def test_default_params_and_init_match_python(built):
    from wmr_control.loop.sampled import controller_initial_state

    name, lib, py, _ = built
    dp = py.program
    defaults = lib.default_params()
    for key, shape in lib.shapes.items():
        if shape is None:
            assert getattr(defaults, key) == pytest.approx(float(py.params[key]), abs=0), key
        else:
            got = np.array(
                [[getattr(defaults, key)[i][j] for j in range(shape[1])] for i in range(shape[0])]
            )
            np.testing.assert_array_equal(got, np.asarray(py.params[key], dtype=float))
    meas = dict(x=0.1, y=-0.2, psi=0.3, v=0.9, psidot=-0.4)
    m = lib.Measurements(*[meas[k] for k in lib.measurements])
    np.testing.assert_array_equal(
        lib.init(defaults, m), controller_initial_state(dp, py.params, meas)
    )


def test_guard_of_eq_60_is_a_return_code_and_step_changes_nothing(built):
    import ctypes

    name, lib, py, _ = built
    dp = py.program
    # q2 = 0 and q1 = -1/vr: the denominator 1 + vr q1/(1 + (q2 vr)^2) of (60) is 0.
    vr = 0.5
    ref = dict(
        xr=0.0, yr=0.0, psir=0.0, vr=vr, vr_dot=0.0, psidot_r=0.0, vr_ddot=0.0, psidot_r_dot=0.0
    )
    meas = dict(x=1.0 / vr, y=0.0, psi=0.0, v=0.5, psidot=0.0)
    u = [{**ref, **meas}[n] for n in dp.input_labels]
    params = lib.default_params()
    m, r = lib.inputs(u)
    state = lib.State()
    lib._init(ctypes.byref(params), ctypes.byref(state), ctypes.byref(m))
    before = [getattr(state, n) for n in dp.state_labels]
    torques = (ctypes.c_double * 2)(123.0, 456.0)
    code = lib._step(
        ctypes.byref(params), ctypes.byref(state), ctypes.byref(m), ctypes.byref(r), torques
    )
    assert code == 1
    assert "(60)" in lib.message(code)
    assert [getattr(state, n) for n in dp.state_labels] == before
    assert list(torques) == [123.0, 456.0]
    # The Python block fails at the same guard, naming it.
    from wmr_control.core.errors import SimulationError

    with pytest.raises(SimulationError, match=r"\(60\)"):
        py.output(0.0, before, u)
    # A NaN measurement is refused too (by a guard or the finiteness check).
    bad = list(u)
    bad[dp.input_labels.index("v")] = float("nan")
    status, _, _ = lib.evaluate(params, before, bad)
    assert status != 0


def test_step_advances_the_state_as_evaluate_says(built, rng):
    import ctypes

    name, lib, py, _ = built
    dp = py.program
    params = lib.params(py.params)
    for _ in range(20):
        x, u = _random_sample(rng, dp)
        status, out, nxt = lib.evaluate(params, x, u)
        if status:
            continue
        s = lib.state(x)
        m, r = lib.inputs(u)
        torques = (ctypes.c_double * 2)()
        assert (
            lib._step(
                ctypes.byref(params), ctypes.byref(s), ctypes.byref(m), ctypes.byref(r), torques
            )
            == 0
        )
        assert [getattr(s, n) for n in dp.state_labels] == nxt.tolist()
        i = [dp.output_labels.index(t) for t in ("tau_R_cmd", "tau_L_cmd")]
        assert list(torques) == [out[i[0]], out[i[1]]]


def _loops(controller, t_final):
    from wmr_control.loop.sampled import sampled_loop

    runs = {}
    for impl in ("python", "c"):
        loop = sampled_loop("sim1", controller=controller, sample_time=0.005, implementation=impl)
        runs[impl] = loop.simulate(t_final)
    return runs


def _assert_same_run(runs):
    py, c = runs["python"], runs["c"]
    for key in py.metrics:
        assert c.metrics[key] == pytest.approx(py.metrics[key], rel=1e-9)
    for name in ("x", "y", "psi", "v", "psidot", "tau_R_cmd", "tau_L_cmd"):
        np.testing.assert_allclose(c[name], py[name], rtol=1e-9, atol=1e-9)


def test_sampled_loop_with_the_c_controller_equals_python_short(cache):
    _assert_same_run(_loops("oasmc", 2.0))


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["oasmc", "asmc"])
def test_sampled_sim1_20s_with_the_c_controller_equals_python(cache, controller):
    _assert_same_run(_loops(controller, 20.0))


def test_no_compiler_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "")
    monkeypatch.setenv("PATH", str(tmp_path))
    assert c_compiler() is None
    with pytest.raises(CompilerNotFound, match="no C compiler"):
        compile_library(tmp_path / "x.c")


def test_export_c_command(capsys, tmp_path, cache):
    from wmr_control.cli.main import main

    out = tmp_path / "lib"
    assert main(["export-c", "--controller", "asmc", "--out", str(out), "--check"]) == 0
    text = capsys.readouterr().out
    assert (out / "wmr_asmc.h").exists() and (out / "wmr_asmc.c").exists()
    assert "compiled with -std=c99 -O2 -Wall -Wextra -Werror -pedantic" in text
    assert "p->sample_time = 0.005;" in (out / "wmr_asmc.c").read_text()
    assert (
        main(["export-c", "--controller", "asmc", "--out", str(out), "--sample-time", "0.01"]) == 0
    )
    assert "p->sample_time = 0.01;" in (out / "wmr_asmc.c").read_text()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--controller", "pid"], "--controller pid: allowed names are oasmc, asmc"),
        (["--controller", "oasmc", "--sample-time", "0"], "--sample-time 0: must be a finite"),
        (["--controller", "oasmc", "--sample-time", "x"], "--sample-time x: not a number"),
        (["--controller", "oasmc", "--sdot", "exact"], "--sdot exact: allowed values"),
        (["--controller", "asmc", "--sdot", "filter"], "only the OASMC has an s' filter"),
        (
            ["--controller", "oasmc", "--sdot", "filter", "--sample-time", "0.05"],
            "needs sample_time < 2 oasmc_T_f",
        ),
    ],
)
def test_export_c_usage_errors(args, message, capsys, tmp_path):
    from wmr_control.cli.main import main

    out = tmp_path / "lib"
    assert main(["export-c", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not out.exists()


def test_reference_in_c_equals_the_loops_reference(cache, tmp_path):
    import ctypes

    from wmr_control.loop.sampled import REFERENCE, export_reference_c, sampled_loop

    h, c = export_reference_c("sim1", tmp_path)
    lib = ctypes.CDLL(str(compile_library(c, tmp_path / "libref.so")))
    Ref = type("Ref", (ctypes.Structure,), {"_fields_": [(n, ctypes.c_double) for n in REFERENCE]})
    fn = lib.wmr_reference_sim1
    fn.argtypes = [ctypes.c_double, ctypes.POINTER(Ref), ctypes.POINTER(Ref)]
    fn.restype = ctypes.c_int
    res = sampled_loop("sim1", controller="asmc", sample_time=0.05).simulate(20.0)
    prev = None
    for k, t in enumerate(res.time):
        out = Ref()
        assert (
            fn(float(t), ctypes.byref(prev) if prev is not None else None, ctypes.byref(out)) == 0
        )
        for name in REFERENCE:
            expected = float(res[name][k])
            assert getattr(out, name) == pytest.approx(expected, rel=1e-12, abs=1e-12), (t, name)
        prev = out
    # psir sweeps most of a turn and stays continuous from sample to sample.
    assert np.ptp(res["psir"]) > np.pi
    assert np.abs(np.diff(res["psir"])).max() < 0.5


def test_export_c_writes_the_reference_too(capsys, tmp_path, cache):
    from wmr_control.cli.main import main

    out = tmp_path / "fw"
    argv = ["export-c", "--controller", "asmc", "--out", str(out), "--reference", "sim2", "--check"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert (out / "wmr_reference_sim2.c").exists() and "wmr_reference_sim2.c compiled" in text
    assert main(["export-c", "--controller", "asmc", "--out", str(out), "--reference", "x"]) == 2
    assert "--reference x: allowed paths are sim1, sim2" in capsys.readouterr().err


@pytest.mark.parametrize(
    "controller, options",
    [
        ("oasmc", {"sdot": "filter"}),
        ("oasmc", {"tracking": "sontag"}),
        ("oasmc", {"kin_saturation": "linear", "kin_derivative": "none"}),
        ("asmc", {"switching": "sgn"}),
    ],
)
def test_every_option_compiles_and_equals_python(cache, rng, controller, options):
    from wmr_control.loop.sampled import c_controller, discrete_controller

    lib = c_controller(controller, sample_time=0.005, **options)
    kin = {k: v for k, v in options.items() if k.startswith("kin_")}
    other = {k: v for k, v in options.items() if not k.startswith("kin_")}
    py = discrete_controller(controller, sample_time=0.005, params=kin, **other)
    dp = py.program
    for key, value in kin.items():
        assert py.params[key] == value
    params, vector = lib.params(py.params), dp.vector(py.params)
    compared = 0
    for _ in range(200):
        x, u = _random_sample(rng, dp)
        status, out, nxt = lib.evaluate(params, x, u)
        ref = [0.0] * (dp.n_outputs + len(dp.state_labels))
        assert status == py.step_function(0.0, [*x, *u], vector, ref)
        if status == 0:
            compared += 1
            np.testing.assert_allclose(np.concatenate([out, nxt]), ref, rtol=1e-12, atol=0)
    assert compared >= 100
