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
    assert f"int wmr_{name}_step(" in header and f"int wmr_{name}_init(" in header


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
    np.testing.assert_array_equal(lib.init(defaults, m), dp.initial_state(py.params, meas))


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


# -- the parameters' checks ------------------------------------------------------------------

KIN_KEYS = [
    "kin_phi",
    "kin_Xi",
    "kin_sigma",
    "kin_varsigma",
    "kin_width",
    "kin_band",
    "kin_min_denominator",
]
NOMINAL_KEYS = ["nominal_I", "nominal_I_w", "nominal_M", "nominal_d", "nominal_l", "nominal_r"]
#: Every numeric parameter of each controller, in the order of its params struct
#: (test_the_key_lists_are_every_field checks that nothing is missing).
NUMERIC_KEYS = {
    "oasmc": [
        *KIN_KEYS,
        *(
            f"oasmc_{n}"
            for n in (
                "alpha",
                "beta",
                "lambda",
                "delta",
                "Xi",
                "sigma",
                "varsigma",
                "width",
                "band",
                "phi",
                "T_f",
                "Q",
                "R",
                "a",
            )
        ),
        *NOMINAL_KEYS,
        "sample_time",
    ],
    "asmc": [
        *KIN_KEYS,
        *(f"asmc_{n}" for n in ("k", "phi", "Xi", "sigma", "varsigma", "width", "band")),
        *NOMINAL_KEYS,
        "sample_time",
    ],
}
NAN, INF = float("nan"), float("inf")
#: What each parameter (or matrix entry) is set to, one at a time.
VALUES = (0.0, -1.0, NAN, INF, -INF, 0.5, 1.0, 2.0, 3.0, 1e-3, 1e3)
#: Which C rule a refusal of the Python validation stands for, by its message.
RULES_BY_MESSAGE = (
    (r"oasmc_alpha/oasmc_beta = .*eq \(13\)", "oasmc_alpha_beta"),
    (r"^oasmc_Q = .* must be symmetric", "oasmc_Q_symmetric"),
    (r"^oasmc_R = .* must be symmetric", "oasmc_R_symmetric"),
    (r"^oasmc_R = .* must be positive definite", "oasmc_R_definite"),
    (r"^oasmc_Q = .* must be positive semi-definite", "oasmc_Q_semidefinite"),
    (r"a h is singular|nominal model's input matrix h", "oasmc_a_h_condition"),
    (r"sdot='filter'", "sample_time_oasmc_T_f"),
)


@pytest.fixture(scope="module")
def checked(cache):
    """``{name: CController}`` of the OASMC, the ASMC and the OASMC with
    ``sdot="filter"`` (``c_controller``, Ts = 5 ms)."""
    from wmr_control.loop.sampled import c_controller

    return {
        "oasmc": c_controller("oasmc", sample_time=0.005),
        "asmc": c_controller("asmc", sample_time=0.005),
        "oasmc_filter": c_controller("oasmc", sample_time=0.005, sdot="filter"),
    }


def _python_verdict(dp, overrides):
    """What the Python side says of ``overrides`` (the oracle): ``("param",
    key)`` when ``Param.check`` refuses a value, ``("rule", message)`` when a
    declaration's ``validate`` (its constraints, the s'-filter bound among
    them) refuses the whole, else ``("ok", None)``."""
    for key, value in overrides.items():
        try:
            dp.param(key).check(key, value)
        except ValueError:
            return "param", key
    try:
        dp.defaults(overrides)  # the Param ranges, then every declaration's validate
    except ValueError as exc:
        return "rule", str(exc)
    return "ok", None


def _expected_code(lib, verdict) -> int:
    kind, what = verdict
    if kind == "param":
        return lib.param_codes[what]
    if kind == "rule":
        names = [name for pattern, name in RULES_BY_MESSAGE if re.search(pattern, what)]
        assert len(names) == 1, what
        return lib.rule_codes[names[0]]
    return 0


def _c_code(lib, overrides) -> int:
    return lib.check_params(lib.params({**lib.dp.defaults(), **overrides}))


def test_the_key_lists_are_every_field(checked):
    for name in ("oasmc", "asmc"):
        assert list(checked[name].shapes) == NUMERIC_KEYS[name]
        assert list(checked[name].param_codes) == NUMERIC_KEYS[name]


@pytest.mark.parametrize("name", ["oasmc", "asmc", "oasmc_filter"])
def test_the_defaults_pass_check_params(checked, name):
    lib = checked[name]
    assert lib.check_params(lib.default_params()) == 0
    assert lib.check_params(lib.params(lib.dp.defaults())) == 0
    assert lib.message(0) == "ok"


@pytest.mark.parametrize(
    "controller, key", [(c, k) for c, keys in NUMERIC_KEYS.items() for k in keys]
)
def test_check_params_refuses_exactly_what_python_refuses(checked, controller, key):
    """Every value Param.check refuses has the parameter's code; every value
    the whole Python validation accepts passes; a combination a declaration's
    validate refuses has that rule's code."""
    lib = checked[controller]
    default = lib.dp.defaults()[key]
    if lib.shapes[key] is None:
        tries = [{key: v} for v in (*VALUES, float(default))]
    else:
        tries = []
        for i, j in np.ndindex(*lib.shapes[key]):
            for v in VALUES:
                mat = np.array(default, dtype=float)
                mat[i, j] = v
                tries.append({key: mat})
    seen = set()
    for overrides in tries:
        verdict = _python_verdict(lib.dp, overrides)
        code = _c_code(lib, overrides)
        assert code == _expected_code(lib, verdict), (overrides, verdict, lib.message(code))
        seen.add(verdict[0])
        if verdict[0] == "param":
            assert lib.message(code).startswith(f"{key} must be")
    assert {"param", "ok"} <= seen


def test_status_messages_name_the_parameter_and_its_range(checked):
    lib = checked["oasmc"]
    codes = lib.param_codes
    assert lib.message(codes["oasmc_alpha"]) == "oasmc_alpha must be an odd positive integer"
    assert lib.message(codes["kin_phi"]) == "kin_phi must be finite and > 0 (m or rad)"
    assert lib.message(codes["nominal_l"]) == "nominal_l must be finite (m)"
    assert lib.message(codes["sample_time"]) == "sample_time must be finite and > 0 (s)"
    assert lib.message(codes["oasmc_Q"]) == "oasmc_Q must be a 2x2 matrix of finite numbers (-)"
    rules = lib.rule_codes
    assert lib.message(rules["oasmc_alpha_beta"]) == (
        "oasmc_alpha/oasmc_beta: eq (13) needs 1 < alpha/beta < 1.5"
    )
    assert "positive definite" in lib.message(rules["oasmc_R_definite"])
    assert "condition number < 1e+12" in lib.message(rules["oasmc_a_h_condition"])
    assert lib.message(codes["oasmc_alpha"] + 10_000) == "unknown code"


def test_the_header_names_every_code(checked, cache):
    from wmr_control.loop.sampled import c_source

    for name, options in (("oasmc", {}), ("asmc", {}), ("oasmc_filter", {"sdot": "filter"})):
        lib = checked[name]
        header, source, _, prefix = c_source(name.split("_")[0], **options)
        up = prefix.upper()
        found = dict(
            (m, int(v)) for m, v in re.findall(rf"#define {up}_BAD_PARAM_(\w+) (\d+)", header)
        )
        assert found == {k.upper(): c for k, c in lib.param_codes.items()}
        rules = dict(
            (m, int(v)) for m, v in re.findall(rf"#define {up}_BAD_RULE_(\w+) (\d+)", header)
        )
        assert rules == {k.upper(): c for k, c in lib.rule_codes.items()}
        assert f"int {prefix}_check_params(const {prefix}_params *p);" in header
        assert "Not checked by _check_params" in header
        assert f"#define {up}_PARAM_CODE_BASE 1000" in header
        assert f"#define {up}_RULE_CODE_BASE 2000" in header
    assert set(checked["oasmc"].rule_codes) == {
        "oasmc_alpha_beta",
        "oasmc_Q_symmetric",
        "oasmc_R_symmetric",
        "oasmc_R_definite",
        "oasmc_Q_semidefinite",
        "oasmc_a_h_condition",
    }
    assert set(checked["oasmc_filter"].rule_codes) == {
        *checked["oasmc"].rule_codes,
        "sample_time_oasmc_T_f",
    }
    assert checked["asmc"].rule_codes == {}


@pytest.mark.parametrize(
    "alpha, beta", [(9, 7), (13, 9), (15, 11), (3, 3), (3, 1), (11, 7), (7, 5), (5, 7), (1, 1)]
)
def test_the_exponent_rule_of_eq_13(checked, alpha, beta):
    lib = checked["oasmc"]
    overrides = {"oasmc_alpha": alpha, "oasmc_beta": beta}
    verdict = _python_verdict(lib.dp, overrides)
    assert _c_code(lib, overrides) == _expected_code(lib, verdict)
    assert (verdict[0] == "ok") == (1 < alpha / beta < 1.5)


@pytest.mark.parametrize(
    "overrides",
    [
        {"oasmc_Q": [[1.0, 2.0], [2.0, 1.0]]},  # symmetric, eigenvalue -1
        {"oasmc_Q": [[1.0, 1e-7], [0.0, 1.0]]},  # not symmetric (1e-7 > atol 1e-8)
        {"oasmc_Q": [[1.0, 1e-9], [0.0, 1.0]]},  # symmetric to numpy.allclose's atol
        {"oasmc_R": [[10.0, 1.000001], [1.0, 10.0]]},  # and to its rtol
        {"oasmc_R": [[10.0, 1.0001], [1.0, 10.0]]},  # not
        {"oasmc_Q": [[0.0, 0.0], [0.0, 0.0]]},  # semi-definite
        {"oasmc_R": [[1.0, 2.0], [2.0, 1.0]]},  # not definite
        {"oasmc_R": [[1.0, 0.9], [0.9, 1.0]]},
        {"oasmc_a": [[1.0, 1.0], [1.0, 1.0]]},  # a h singular
        {"oasmc_a": [[1e-11, 0.0], [0.0, 1.0]]},  # cond(a h) = 1.03e12
        {"oasmc_a": [[1e-10, 0.0], [0.0, 1.0]]},  # 1.03e11
        {"oasmc_a": [[0.0, 1.0], [1.0, 0.0]]},
        {"nominal_M": 1e300},  # h tiny, a h well conditioned
        {"nominal_l": 1e3},
    ],
)
def test_the_matrix_rules_of_the_composite_law(checked, overrides):
    lib = checked["oasmc"]
    overrides = {k: np.asarray(v, dtype=float) for k, v in overrides.items()}
    verdict = _python_verdict(lib.dp, overrides)
    assert _c_code(lib, overrides) == _expected_code(lib, verdict), verdict


def test_random_design_matrices_agree_with_python(checked, rng):
    lib = checked["oasmc"]
    verdicts = {}
    for _ in range(300):
        overrides = {}
        for key in ("oasmc_Q", "oasmc_R", "oasmc_a"):
            m = rng.normal(0.0, 2.0, (2, 2))
            if key != "oasmc_a" and rng.uniform() < 0.8:
                m = 0.5 * (m + m.T)
                if rng.uniform() < 0.5:
                    m = m @ m.T  # semi-definite
            overrides[key] = m
        verdict = _python_verdict(lib.dp, overrides)
        assert _c_code(lib, overrides) == _expected_code(lib, verdict), (overrides, verdict)
        verdicts[verdict[0]] = verdicts.get(verdict[0], 0) + 1
    assert verdicts.get("ok", 0) > 20 and verdicts.get("rule", 0) > 20


def test_extreme_design_matrices_agree_with_python(checked, rng):
    """Entries from the smallest denormal to the largest double: the
    eigenvalue and condition rules overflow or underflow on both sides
    alike (one definition, engine.rules), so C refuses what Python refuses."""
    lib = checked["oasmc"]
    extreme = (5e-324, 1e-300, 1e-160, 1e-8, 1.0, 1e8, 1e160, 1e300, 1.7e308)
    verdicts = {}
    for k in range(300):
        overrides = {}
        for key in ("oasmc_Q", "oasmc_R", "oasmc_a"):
            m = rng.normal(0.0, 1.0, (2, 2)) * rng.choice(extreme, (2, 2))
            if key != "oasmc_a" and rng.uniform() < 0.7:
                m[0, 1] = m[1, 0]
            if k % 3 == 0:  # every third draw near a valid design (Q, R > 0)
                b = rng.normal(0.0, 1.0, (2, 2))
                m = b @ b.T + 0.1 * np.eye(2) if key != "oasmc_a" else b + 2.0 * np.eye(2)
                m = m * rng.choice(extreme)
            overrides[key] = m
        verdict = _python_verdict(lib.dp, overrides)
        assert _c_code(lib, overrides) == _expected_code(lib, verdict), (overrides, verdict)
        verdicts[verdict[0]] = verdicts.get(verdict[0], 0) + 1
    assert verdicts.get("ok", 0) > 5 and verdicts.get("rule", 0) > 50, verdicts


def test_an_overflowing_nominal_model_is_refused_in_c(checked):
    # h of r = 1e300 overflows: C refuses it as a h singular (r^2 = inf, h = 0);
    # Python's validate raises OverflowError there (math.pow), not a ValueError.
    lib = checked["oasmc"]
    assert _c_code(lib, {"nominal_r": 1e300}) == lib.rule_codes["oasmc_a_h_condition"]


@pytest.mark.parametrize(
    "ts, tf",
    [(0.005, 0.01), (0.0199, 0.01), (0.02, 0.01), (0.03, 0.01), (0.005, 0.0025), (0.005, 0.0026)],
)
def test_the_sample_time_rule_of_the_s_filter(checked, ts, tf):
    overrides = {"sample_time": ts, "oasmc_T_f": tf}
    lib = checked["oasmc_filter"]
    verdict = _python_verdict(lib.dp, overrides)
    assert (verdict[0] == "ok") == (ts < 2 * tf)
    code = _c_code(lib, overrides)
    assert code == _expected_code(lib, verdict)
    if code:
        assert code == lib.rule_codes["sample_time_oasmc_T_f"]
        assert lib.message(code).startswith("sample_time/oasmc_T_f: forward Euler")
        assert "needs sample_time < 2 oasmc_T_f" in lib.message(code)
    # The differencing OASMC has no filter: any T_f goes.
    assert _python_verdict(checked["oasmc"].dp, overrides) == ("ok", None)
    assert _c_code(checked["oasmc"], overrides) == 0


@pytest.mark.parametrize(
    "name, field, value, rule",
    [
        ("oasmc", "oasmc_alpha", -1.0, None),
        ("oasmc", "sample_time", 0.0, None),
        ("oasmc", "nominal_l", NAN, None),
        ("oasmc", "oasmc_alpha", 11.0, "oasmc_alpha_beta"),
        ("asmc", "asmc_k", INF, None),
        ("oasmc_filter", "sample_time", 0.05, "sample_time_oasmc_T_f"),
    ],
)
def test_init_returns_the_code_and_leaves_the_state(checked, name, field, value, rule):
    import ctypes

    from wmr_control.engine.ccode import CParameterError

    lib = checked[name]
    p = lib.default_params()
    setattr(p, field, value)
    expected = lib.rule_codes[rule] if rule else lib.param_codes[field]
    assert lib.check_params(p) == expected
    m = lib.Measurements(0.1, -0.2, 0.3, 0.9, -0.4)
    s = lib.State(*[7.25 + k for k in range(len(lib.dp.state_labels))])
    before = [getattr(s, n) for n in lib.dp.state_labels]
    assert lib._init(ctypes.byref(p), ctypes.byref(s), ctypes.byref(m)) == expected
    assert [getattr(s, n) for n in lib.dp.state_labels] == before
    with pytest.raises(CParameterError, match=rf"{lib.prefix}_init refused .*{field}") as info:
        lib.init(p, m)
    assert info.value.code == expected and isinstance(info.value, ValueError)
    with pytest.raises(CParameterError, match=rf"code {expected}\)"):
        lib.check_params(p, raise_error=True)
    # With good parameters init returns 0 and sets the state.
    good = lib.default_params()
    assert lib._init(ctypes.byref(good), ctypes.byref(s), ctypes.byref(m)) == 0
    assert [getattr(s, n) for n in lib.dp.state_labels] != before


# -- every kind of parameter, on a toy program -----------------------------------------------


def _toy_validate(values):
    if values["toy_offset"] == 1234.5:
        raise ValueError("toy_offset = 1234.5 is invalid: a rule C does not know")


def _toy_spec():
    import sympy as sm

    from wmr_control.core.parameters import Param, ParamSet
    from wmr_control.engine.declaration import BlockSpec, Declaration, signal_symbols

    pset = ParamSet(
        "toy",
        [
            Param("gain", 2.0, "1/s", "positive"),
            Param("floor", 0.0, "m", "nonnegative", "nonnegative"),
            Param("offset", -1.0, "m", "real", "real"),
            Param("share", 0.25, "-", "fraction", "fraction"),
            Param("factor", 1.5, "-", "scale", "scale"),
            Param("order", 3, "-", "odd", "odd"),
            Param("W", np.eye(2), "-", "matrix", "matrix"),
            Param("mode", "a", "-", "an option", "choice", ("a", "b")),
        ],
    )

    def build(mode):
        s = signal_symbols(["y", "r", "i"])
        P = pset.symbol
        total = sum((P(n) for n in ("gain", "floor", "offset", "share", "factor", "order")), 0)
        u = total * (s["r"] - s["y"]) + sum(P("W")) * s["i"] * (2 if mode == "b" else 1)
        return Declaration(
            "toy",
            inputs=("y", "r"),
            states=("i",),
            outputs=("u", "w"),
            output_exprs=(u, sm.S.Zero + s["i"]),
            rate_exprs=(s["r"] - s["y"],),
            symbols=s,
            params=pset,
            validate=_toy_validate,
        )

    return BlockSpec("toy", pset, build)


def test_every_kind_of_parameter_is_checked_as_param_check(tmp_path):
    from wmr_control.engine.ccode import CController, c_library, write_c_library
    from wmr_control.engine.discrete import discrete_program

    dp = discrete_program([("toy", _toy_spec(), None)], external=["y", "r"], name="toy")
    header, source = c_library(
        dp, prefix="toy", measurements=["y"], reference=["r"], torques=("u", "w")
    )
    assert "_toy_validate) has no C form" in " ".join(header.split())
    assert "toy_mode" not in source
    _, c = write_c_library(tmp_path, "toy", header, source)
    lib = CController(compile_library(c, tmp_path / "libtoy.so"), dp, "toy", ["y"], ["r"])
    assert lib.rule_codes == {}
    base = dp.defaults()
    assert lib.check_params(lib.params(base)) == 0
    values = (
        *VALUES,
        -0.0,
        0.999999,
        5e-324,
        1e-300,
        1e300,
        9.0,
        9007199254740991.0,  # 2**53 - 1: odd
        9007199254740992.0,
        -3.0,
    )
    seen = {}
    for key, param in ((k, dp.param(k)) for k in lib.shapes):
        if lib.shapes[key] is None:
            tries = [(v, v) for v in values]
        else:
            tries = []
            for v in values:
                mat = np.eye(2)
                mat[1, 0] = v
                tries.append((mat, mat))
        for value, given in tries:
            try:
                param.check(key, value)
                expected = 0
            except ValueError:
                expected = lib.param_codes[key]
            code = lib.check_params(lib.params({**base, key: given}))
            assert code == expected, (key, value, lib.message(code))
            seen.setdefault(param.kind, set()).add(bool(code))
    assert set(seen) == {"positive", "nonnegative", "real", "fraction", "scale", "odd", "matrix"}
    assert all(v == {True, False} for v in seen.values()), seen
    # The hook C does not know: Python refuses, C accepts (the header says so).
    with pytest.raises(ValueError, match="a rule C does not know"):
        dp.defaults({"toy_offset": 1234.5})
    assert lib.check_params(lib.params({**base, "toy_offset": 1234.5})) == 0


def test_a_kind_without_a_c_test_is_refused():
    from wmr_control.core.parameters import _RANGES
    from wmr_control.engine.ccode import _KIND_TESTS, _kind_check

    assert set(_RANGES) <= set(_KIND_TESTS)

    class Odd:
        kind, unit = "prime", "-"

    with pytest.raises(ValueError, match="kind 'prime', which has no C test"):
        _kind_check("toy_p", Odd(), None)
