"""The reliability catalogue's rows, checked against the tests and the doc.

``docs/reliability.md`` is generated from :data:`rows` and a pytest run of
every file the rows name (:func:`run_files`; the slow tests included)::

    python -m pytest tests/test_reliability.py tests/test_reliability_spec.py \\
        tests/test_safe_expr.py tests/test_reliability_files.py tests/test_cli.py \\
        tests/test_properties.py tests/test_cache.py tests/test_batch.py \\
        tests/test_montecarlo.py tests/test_cluster.py tests/test_bound_cli.py \\
        tests/test_c_security.py tests/test_urdf_numbers.py tests/test_processes.py \\
        tests/test_batch_checks.py tests/test_sensor_limits.py \\
        tests/test_cluster_handshake.py tests/test_montecarlo_format.py \\
        tests/test_c_python_agree.py \\
        -q -p no:warnings -rA | grep -E "^(PASSED|FAILED|ERROR) " > run.txt
    python tests/test_reliability_catalogue.py run.txt docs/reliability.md

The second command writes the doc atomically, and only if ``run.txt`` has a
PASSED, FAILED or ERROR line for every row's test; otherwise it names the first
missing test on one line, exits 2 and leaves the doc as it was. (Without the
second argument it prints the doc.)

The tests below check that every row names an existing test case, that the
command above lists every file the rows name, and that the doc lists every row.
"""

# ruff: noqa: E501  (a table of catalogue rows)
from __future__ import annotations

import re
import sys
from collections import Counter, OrderedDict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

R, A, S, C, W, P, N = (
    "refused, names the argument",
    "accepted and applied",
    "SimulationError with time and signal",
    "CLI: one line on stderr, exit 2, before any work",
    "previous or new complete result",
    "property holds",
    "spec: not met yet",
)

TR, TF, TS, TX, TP, TC = (
    "test_reliability.py",
    "test_reliability_files.py",
    "test_reliability_spec.py",
    "test_safe_expr.py",
    "test_properties.py",
    "test_cli.py",
)

rows = []  # (group, input, what happens, outcome, test)


def row(g, inp, what, out, test):
    rows.append((g, inp, what, out, test))


G1 = "Parameters"
bad = {
    "negative-mass": (
        "`plant_M = -1`",
        "ValueError: `plant_M = -1.0 is invalid: must be > 0 (kg)`",
    ),
    "zero-mass": ("`plant_M = 0`", "ValueError naming `plant_M`, `> 0`"),
    "nan-mass": ("`plant_M = nan`", "ValueError: must be finite (not NaN or inf)"),
    "inf-mass": ("`plant_M = inf`", "ValueError: must be finite"),
    "string-mass": ("`plant_M = 'heavy'`", "ValueError: must be a real number, not a string"),
    "bool-mass": (
        "`plant_M = True`",
        "ValueError: must be a real number, not a bool (was silently 1.0)",
    ),
    "list-mass": ("`plant_M = [1, 2]`", "ValueError: must be a real number"),
    "misspelt-prefix": (
        "`plnt_M = 7` at simulation time",
        "ValueError: unknown parameter 'plnt_M': no block of this loop has it; did you mean 'plant_M'? (was silently ignored)",
    ),
    "misspelt-name": (
        "`plant_Mass = 7`",
        "ValueError naming the key and the nearest known `plant_M`",
    ),
    "unknown-key": (
        "`foo = 1` at simulation time",
        "ValueError: no block of this loop has it, with the known keys (was silently ignored)",
    ),
    "bare-name": ("bare `M = 7` (no block has it)", "ValueError naming the nearest prefixed key"),
    "zero-boundary-layer": ("`kin_phi = 0`", "ValueError: must be > 0"),
    "negative-rate": ("`kin_Xi = -0.5`", "ValueError naming `kin_Xi` and its range"),
    "bad-choice": ("`plant_friction_mode = 'sticky'`", "ValueError listing the allowed values"),
    "matrix-shape": (
        "`oasmc_Q` 3 x 3",
        "ValueError: must be a finite array of shape (2, 2) (value on one line)",
    ),
    "matrix-nan": ("`oasmc_Q` with NaN", "ValueError: finite array"),
    "matrix-asymmetric": ("`oasmc_R` not symmetric", "ValueError: must be symmetric"),
    "matrix-indefinite": ("`oasmc_R` indefinite", "ValueError: must be positive definite"),
    "even-alpha": ("`oasmc_alpha = 8`", "ValueError: must be an odd positive integer"),
    "fractional-alpha": ("`oasmc_alpha = 2.5`", "ValueError: must be an odd positive integer"),
    "exponent-out-of-range": (
        "`oasmc_alpha/beta = 11/7`",
        "ValueError: eq (13) needs 1 < alpha/beta < 1.5",
    ),
    "negative-scale": ("`plant_uncertainty_scale = -1`", "ValueError: must be > 0 (a factor)"),
}
for k, (i, w) in bad.items():
    row(G1, i, w, R, f"{TR}::test_bad_parameter_at_simulation_time_is_refused[{k}]")
good = {
    "numpy-float32": "`plant_M = np.float32(7)`",
    "numpy-int64": "`plant_M = np.int64(7)`",
    "numpy-int-odd": "`oasmc_alpha = np.int64(9)`",
    "matrix-as-lists": "`oasmc_Q` as nested lists",
}
for k, i in good.items():
    row(
        G1,
        i,
        "accepted; the value changes the result",
        A,
        f"{TR}::test_good_parameter_forms_are_applied[{k}]",
    )
row(
    G1,
    "`closed_loop(params={'plnt_M': 7})`",
    "ValueError naming `plnt_M` and the block prefixes",
    R,
    f"{TR}::test_unknown_key_at_closed_loop_is_refused",
)
row(
    G1,
    "a block loop simulated with any of its blocks' keys, or `kin_phii`",
    "the union of the blocks' keys accepted; `kin_phii` refused for the loop: did you mean 'kin_phi'",
    A,
    f"{TR}::test_a_block_loop_knows_the_union_of_its_blocks_keys",
)
row(
    G1,
    "`asmc_k` / `asmc_kk` given to an OASMC loop",
    "`asmc_k` checked and not used (one dict for both controllers), `asmc_kk` refused: did you mean 'asmc_k'",
    A,
    f"{TR}::test_one_params_dict_serves_both_controllers",
)
row(
    G1,
    "a user block with its own bare key `phi` in the loop",
    "accepted by the other blocks once bound (refused before: 'needs its block prefix'); `phii` refused with 'did you mean phi'",
    A,
    f"{TR}::test_user_block_bare_key_passes_when_a_block_of_the_loop_has_it",
)
row(
    G1,
    "nearest-key suggestions (`plnt_M`, bare `M`, unrelated `zzz`)",
    "`plant_M`, `plant_M`, none",
    A,
    f"{TR}::test_nearest_key",
)
row(
    G1,
    "scalars `np.float32(0.01)`, `np.int64(2)`, `True`, `'1'`, `None`, NaN, 1e400",
    "NumPy scalars accepted; the rest refused naming the key",
    R,
    f"{TR}::test_check_scalar_accepts_numbers_and_numpy_scalars_only",
)
row(
    G1,
    "`closed_loop(controller=wmr_oasmc(), params={'oasmc_delta': 40})`",
    "applied: metrics differ from delta = 2 (were identical)",
    A,
    f"{TS}::test_params_given_to_closed_loop_with_a_built_controller_are_applied",
)
row(
    G1,
    "`simulate(closed_loop(...), params={'plnt_M': 7})` without binding by hand",
    "ValueError naming `plnt_M` and the nearest key (`closed_loop` binds the loop's keys)",
    R,
    f"{TS}::test_unknown_key_at_simulation_time_is_refused_without_binding_by_hand",
)

G2 = "States and time grids"
runs = {
    "t_final-zero": "`t_final = 0`",
    "t_final-negative": "`t_final = -1`",
    "t_final-nan": "`t_final = nan`",
    "t_final-inf": "`t_final = inf`",
    "t_final-string": "`t_final = '1'`",
    "dt-zero": "`dt = 0`",
    "dt-beyond-t_final": "`dt = 1 > t_final`",
    "rtol-zero": "`rtol = 0`",
    "atol-negative": "`atol = -1e-9`",
    "budget-zero": "`max_rhs_calls = 0`",
    "budget-float": "`max_rhs_calls = 2.5`",
}
for k, i in runs.items():
    row(
        G2,
        i,
        "ValueError naming the argument, its value and the allowed range",
        R,
        f"{TR}::test_bad_run_settings_are_refused[{k}]",
    )
row(
    G2,
    "`x0` with 3 entries for 18 states",
    "ValueError listing the 18 state names",
    R,
    f"{TR}::test_bad_run_settings_are_refused[x0-wrong-length]",
)
row(
    G2,
    "`x0` with a NaN",
    "SimulationError: non-finite state at t = 0, naming the state",
    S,
    f"{TR}::test_bad_run_settings_are_refused[x0-nan]",
)
row(
    G2,
    "robot state of 3 values",
    "ValueError: plant_state: need 5 finite values (x, y, psi, v, psidot)",
    R,
    f"{TR}::test_bad_initial_robot_state_is_refused[plant-state-short]",
)
row(
    G2,
    "robot state with NaN speed",
    "ValueError: need 5 finite values",
    R,
    f"{TR}::test_bad_initial_robot_state_is_refused[plant-state-nan]",
)
row(
    G2,
    "the same run twice",
    "bit-for-bit identical signals",
    A,
    f"{TR}::test_the_paper_s_run_is_bit_for_bit_deterministic",
)
row(
    G2,
    "`method='rk4'`, `fixed_step` 0.005 and 0.01/3, `dt = 0.01`",
    "outputs at their stated times (within 1e-4 of a 1e-10 LSODA run)",
    A,
    f"{TS}::test_rk4_outputs_are_at_their_stated_times",
)
for k, i in {
    "step-not-dividing-dt": "`fixed_step = 0.004`, `dt = 0.01`",
    "step-larger-than-dt": "`fixed_step = 0.02 > dt`",
    "step-larger-than-t_final": "`fixed_step = 10`, `t_final = 0.2`",
}.items():
    row(
        G2,
        i,
        "ValueError naming `fixed_step` and `dt` (was: outputs silently taken at the nearest step)",
        R,
        f"{TS}::test_a_fixed_step_that_does_not_fit_the_output_grid_is_refused[{k}]",
    )
for k in ("t_final", "rtol", "atol", "fixed_step"):
    row(
        G2, f"`{k}` as a NumPy scalar", "accepted", A, f"{TS}::test_numpy_scalars_are_accepted[{k}]"
    )
row(
    G2,
    "`dt = np.float32(0.01)`",
    "accepted (t_final/dt = 10.0000002 is a whole number within 1e-6)",
    A,
    f"{TS}::test_numpy_scalars_are_accepted[dt]",
)
row(
    G2,
    "`method='foo'`",
    "ValueError listing the solvers, 'rk4' included (was SciPy's raw message without 'rk4')",
    R,
    f"{TS}::test_unknown_solver_lists_the_allowed_ones_including_rk4",
)

G3 = "Paths and expressions"
inj = [
    "asmc_law f",
    "composite_controller f",
    "composite_controller h",
    "composite_law f",
    "composite_law h",
    "generate",
    "lie_derivatives V",
    "lie_derivatives f",
    "reference_expressions xr",
    "reference_expressions yr",
    "reference_generator",
    "sontag_law R",
]
for k in inj:
    row(
        G3,
        f"`\"__import__('os').system(...)\"` given to {k.split()[0]} ({' '.join(k.split()[1:]) or 'path'})",
        "ValueError: a call of ... is not allowed in an expression (allowed: ...); nothing runs (was: the command ran)",
        R,
        f"{TX}::test_no_public_entry_point_runs_code_from_a_string[{k}]",
    )
row(
    G3,
    "any library module calling sympify/parse_expr/eval/exec",
    "none may (source grep of symbolic/ and wmr_control/)",
    R,
    f"{TX}::test_no_module_calls_sympify_parse_expr_or_eval",
)
cons = {
    "__import__('os').system('echo PWNED')": "call of a non-allowed function",
    "x.__class__": "attribute",
    "(lambda: 1)()": "call of a lambda",
    "lambda: 1": "lambda",
    "x[0]": "subscript",
    "'abc'": "string constant",
    "x if y else 1": "conditional",
    "x < y": "comparison",
    "x and y": "boolean operator",
    "open('f')": "`open`",
    "eval('1')": "`eval`",
    "sin(x, **{})": "keyword arguments",
    "sin(*[x])": "star arguments",
    "_x + 1": "name starting with _",
    "x ^ 2": "`^` (use `**`)",
    "x % 2": "`%`",
    "x // 2": "`//`",
    "True": "bool constant",
    "1j": "complex constant",
    "[x for x in y]": "comprehension",
    "9**9**9": "a power with ~3.7e8 digits (would hang)",
    "sin": "function name without a call",
    "f(x)": "unknown function",
    "sin(x)(y)": "call of a call",
}
for k, w in cons.items():
    row(
        G3,
        f"expression string `{k}`",
        f"ValueError naming the argument and the construct: {w}",
        R,
        f"{TX}::test_refused_constructs_name_argument_and_construct[{k}-",
    )
row(
    G3,
    "`'x +'`, a 20 000-character string, 450 nested signs, a 3000-term sum",
    "ValueError: not an expression / longer than 10 000 / nesting deeper than 400 (no RecursionError)",
    R,
    f"{TX}::test_syntax_error_and_length_limit",
)
row(
    G3,
    "True, np.bool_, 1+2j, object(), None, bytes as an expression",
    "refused naming the argument",
    R,
    f"{TX}::test_other_objects_refused",
)
row(
    G3,
    "NaN or inf as an expression",
    "ValueError: must be finite",
    R,
    f"{TX}::test_non_finite_numbers_refused",
)
row(
    G3,
    "np.int64(2), np.float32(0.5) as expressions",
    "SymPy numbers",
    A,
    f"{TX}::test_numbers_and_sympy_objects_accepted",
)
row(
    G3,
    "matrices as strings, lists, NumPy object arrays, ImmutableMatrix",
    "a new Matrix; a string entry parsed safely",
    A,
    f"{TX}::test_safe_matrix_forms",
)
row(
    G3,
    "strings where expressions are expected (`generate`, `lie_derivatives`)",
    "parsed safely and correct",
    A,
    f"{TX}::test_strings_still_work_where_expressions_are_expected",
)
row(
    G3,
    "a path in the user's own `Symbol('t')` (no assumptions)",
    "accepted, matched by name; same signals as the library's t (was refused)",
    A,
    f"{TR}::test_user_symbol_t_without_assumptions_is_time",
)
row(
    G3,
    "a path given as strings `('sin(0.6*t)', 'sin(1.2*t)')`",
    "parsed safely; the same as Simulation I",
    A,
    f"{TR}::test_path_given_as_strings_is_parsed_safely",
)
row(
    G3,
    "`reference_expressions(sin(t), t)` with plain t and as strings",
    "the same expressions, in the library's t",
    A,
    f"{TR}::test_symbolic_reference_expressions_accept_plain_t_and_strings",
)
paths = {
    "abs-path": (
        "`xr = Abs(sin(t))`",
        "ValueError: Abs is not smooth; needs three continuous derivatives (was NameError: DiracDelta)",
    ),
    "sign-path": ("`xr = sign(t-1) t`", "ValueError: sign is not smooth"),
    "max-path": ("`xr = 'Max(t, 1)'`", "ValueError: Max is not smooth"),
    "extra-symbol": ("`xr = a t`", "ValueError: may depend on t only, found ['a']"),
    "nan-path": (
        "`xr = sqrt(t - 1)`",
        "ValueError: reference signal xr is NaN (undefined) at t = 0 s (was: 'speed vanishes')",
    ),
    "overflowing-path": (
        "`xr = exp(100 t)`",
        "ValueError: ... infinite or NaN (overflow) at t = 2.29 s (was: 'speed vanishes')",
    ),
    "stationary-path": ("`(0, 0)`", "ValueError: the reference speed vanishes at t = 0"),
    "stop-mid-path": (
        "`xr = (t-1)^3`, `yr = 0`",
        "ValueError: speed vanishes at t = 1.000 s (found between samples)",
    ),
    "complex-infinity": ("`yr = 'zoo*t'`", "ValueError: it contains zoo"),
    "undefined-function-string": ("`yr = 'x(t)'`", "ValueError: a call of 'x' is not allowed"),
}
for k, (i, w) in paths.items():
    row(G3, i, w, R, f"{TR}::test_bad_path_is_refused_with_its_reason[{k}]")
row(
    G3,
    "a 300-term sum as a string",
    "accepted (not too deep)",
    A,
    f"{TX}::test_a_long_sum_is_not_too_deep",
)
row(
    G3,
    "NumPy scalars in a path and as `horizon`, `min_speed`",
    "accepted",
    A,
    f"{TR}::test_reference_options_accept_numpy_scalars",
)
for k, i in {
    "dict-path": "a dict",
    "three-coordinates": "three coordinates",
    "object-path": "an object",
}.items():
    row(
        G3,
        f"path given as {i}",
        "TypeError listing the accepted forms",
        R,
        f"{TR}::test_path_of_the_wrong_kind_lists_the_allowed_forms[{k}]",
    )
for k, (i, w) in {
    "negative-horizon": ("`horizon = -1`", "ValueError naming horizon"),
    "zero-min-speed": ("`min_speed = 0`", "ValueError naming min_speed"),
    "unknown-path": ("`path = 'sim3'`", "ValueError listing the built-in paths"),
}.items():
    row(G3, i, w, R, f"{TR}::test_bad_reference_options[{k}]")

G4 = "Command line and files"
cli = {
    "out-unwritable": "`reproduce --out /proc/wmr-out` (unwritable, even as root)",
    "out-is-a-file": "`--out` an existing file",
    "out-under-a-file": "`--out file/sub`",
    "out-name-too-long": "`--out` with a 300-byte name",
    "json-missing-folder": "`--json missing/t.json`",
    "json-is-a-folder": "`--json` an existing folder",
    "json-name-too-long": "`--json` with a 300-byte name",
    "json-inside-out-name-too-long": "`--json` inside `--out` with a 300-byte name",
    "latex-missing-folder": "`derive --latex missing/eom.tex`",
    "latex-name-too-long": "`--latex` with a 300-byte name",
    "latex-unwritable": "`--latex /proc/eom.tex`",
    "signals-bad-suffix": "`--signals s.txt`",
    "signals-missing-folder": "`--signals missing/s.csv`",
    "t-final-negative": "`--t-final -1`",
    "t-final-nan": "`--t-final nan`",
    "max-rhs-calls-zero": "`--max-rhs-calls 0`",
    "variant-unknown": "`derive --variant wings`",
    "sensitivity-json-missing-folder": "`sensitivity --json missing/s.json`",
    "sensitivity-only-unknown": "`sensitivity --only nope`",
}
for k, i in cli.items():
    row(
        G4,
        i,
        "one line naming the option and the path, exit 2, nothing simulated or derived, nothing created (was: a traceback, mostly after all simulations)",
        C,
        f"{TF}::test_cli_output_errors_before_any_work[{k}]",
    )
row(
    G4,
    "`reproduce --out DIR` while another writer holds DIR",
    "one line 'another wmr-control process is writing...', exit 2, before any work",
    C,
    f"{TF}::test_cli_second_writer_into_one_folder_is_refused_before_any_work",
)
row(
    G4,
    "disk full (OSError) during the run",
    "one line with the file and the reason, exit 2, no traceback",
    C,
    f"{TF}::test_cli_unforeseen_file_error_is_one_line",
)
row(
    G4,
    "a simulation fails",
    "one line 'a simulation failed: ... t = 1.5 ...', exit 1",
    S,
    f"{TF}::test_cli_failed_simulation_is_one_line_and_exit_1",
)
row(
    G4,
    "`reproduce --t-final 5`",
    "a warning line: not the paper's 20 s, the comparison is not like-for-like",
    A,
    f"{TF}::test_cli_t_final_other_than_the_paper_s_warns",
)
row(G4, "`reproduce --t-final 20`", "no warning", A, f"{TF}::test_cli_t_final_20_does_not_warn")
row(
    G4,
    "`wmr-control derive | head` (reader gone)",
    "no BrokenPipeError traceback; exit 0 or 141",
    A,
    f"{TF}::test_cli_derive_into_a_closed_pipe_has_no_traceback",
)
row(
    G4,
    "`reproduce --out R --json R/table3.json --signals s.csv --t-final 0.1`",
    "a committed folder (manifest with files, settings, versions), the JSON, every signal in CSV",
    A,
    f"{TF}::test_cli_reproduce_end_to_end_writes_a_committed_folder",
)
row(
    G4,
    "`derive --variant Payload` (and 2 more)",
    "one line, exit 2, nothing derived",
    C,
    f"{TC}::test_bad_variant_exits_with_an_error",
)
row(
    G4,
    "`reproduce --max-rhs-calls 1234`",
    "passed to every `run_scenario` as `max_rhs_calls`; a failed run commits nothing",
    A,
    f"{TF}::test_cli_max_rhs_calls_reaches_run_scenario",
)
row(
    G4,
    "`--signals` inside `--out`",
    "written into the stage: listed in the manifest, committed with the figures",
    W,
    f"{TF}::test_signals_inside_the_folder_are_part_of_the_commit",
)
row(G4, "`--version`", "prints `wmr-control 0.1.0`", A, f"{TC}::test_version")
for k, i in {
    "file-no-folder": "a file in a missing folder",
    "file-is-folder": "a folder given as a file",
    "file-too-long": "a 300-byte name",
    "file-unwritable": "`/proc/x.json`",
    "empty-path": "an empty path",
    "folder-unwritable": "a folder under `/proc`",
}.items():
    row(
        G4,
        f"`check_output_path`: {i}",
        "UsageError, one line",
        C,
        f"{TF}::test_check_output_path_refuses[{k}]",
    )
row(
    G4,
    "`check_output_path` on good paths",
    "returns the path, creates nothing",
    A,
    f"{TF}::test_check_output_path_accepts_and_creates_nothing",
)
row(
    G4,
    "`check_output_path(kind='dir')`",
    "ValueError listing the kinds",
    R,
    f"{TF}::test_check_output_path_refuses_a_bad_kind",
)
row(
    G4,
    "`os.replace` fails during an atomic write",
    "the old file is intact, no temporary file left",
    W,
    f"{TF}::test_atomic_write_failure_keeps_the_old_file",
)
row(
    G4,
    "atomic write of a new and of an existing file",
    "mode 0666 & ~umask, or the existing file's mode",
    A,
    f"{TF}::test_atomic_write_keeps_the_file_mode",
)
row(
    G4,
    "an exception in a ResultFolder before the commit",
    "previous result intact, stage removed",
    W,
    f"{TF}::test_result_folder_exception_before_commit_keeps_the_previous_result",
)
row(
    G4,
    "a staged file never written, or empty (0 bytes)",
    "IncompleteResultError, nothing committed",
    R,
    f"{TF}::test_result_folder_refuses_empty_or_missing_staged_files",
)
for k in ("../escape.txt", "/abs.txt", "manifest.json"):
    row(
        G4,
        f"ResultFolder file name `{k}`",
        "ValueError: must be a relative path in the folder / reserved",
        R,
        f"{TF}::test_result_folder_refuses_names_outside_or_reserved[{k}]",
    )
row(
    G4,
    "a result file changed after the commit",
    "read_results: IncompleteResultError 'does not match the manifest'",
    R,
    f"{TF}::test_read_results_detects_a_file_changed_after_the_commit",
)

G5 = "Numerical faults"
row(
    G5,
    "a right-hand side that turns NaN (LSODA)",
    "SimulationError naming the state and the time",
    S,
    f"{TR}::test_nan_right_hand_side_is_a_simulation_error_with_time_and_signal",
)
row(
    G5,
    "a right-hand side that turns NaN (rk4)",
    "SimulationError: non-finite",
    S,
    f"{TR}::test_nan_right_hand_side_under_rk4_is_a_simulation_error",
)
row(
    G5,
    "`max_rhs_calls = 10`",
    "SimulationError naming `max_rhs_calls = 10`",
    S,
    f"{TR}::test_exhausted_budget_is_a_simulation_error_naming_the_budget",
)
row(
    G5,
    "budget exceeded",
    "the message says the budget was exceeded, not 'step collapsed'",
    S,
    f"{TS}::test_budget_exceeded_message_says_budget_not_collapse",
)
row(
    G5,
    "`max_rhs_calls` default",
    "None: proportional to t_final (was fixed 400 000)",
    A,
    f"{TS}::test_budget_default_scales_with_t_final",
)
row(
    G5,
    "`run_scenario(max_rhs_calls=20)`",
    "exposed; SimulationError says 'budget'",
    S,
    f"{TS}::test_run_scenario_exposes_the_budget",
)
row(
    G5,
    "map coordinates ~1e7 m (path and robot)",
    "not 'diverging' at t = 0: divergence is judged on errors and velocities",
    A,
    f"{TS}::test_large_map_coordinates_are_not_divergence",
)
row(
    G5,
    "`oasmc_a = 1e-7 I` (well conditioned, det 3e-13)",
    "accepted: judged by the condition number of a h, not |det| > 1e-12",
    N,
    f"{TS}::test_a_small_but_well_conditioned_a_is_accepted",
)
row(
    G5,
    "`oasmc_a` singular",
    "ValueError naming `oasmc_a`",
    R,
    f"{TS}::test_a_singular_a_names_oasmc_a",
)
row(
    G5,
    "`nominal_r = 1e9` (a h badly scaled, not singular)",
    "accepted, or refused naming `nominal_r` (not `oasmc_a`)",
    N,
    f"{TS}::test_a_badly_scaled_nominal_model_is_not_blamed_on_oasmc_a",
)
row(
    G5,
    "a path leaving its domain after the checked horizon",
    "SimulationError: cannot be evaluated (domain/overflow), with the time",
    S,
    f"{TR}::test_path_leaving_its_domain_after_the_horizon_is_a_simulation_error",
)
row(
    G5,
    "the reference speed vanishing during a run",
    "SimulationError on `vr`",
    S,
    f"{TR}::test_reference_speed_vanishing_during_a_run_is_a_simulation_error",
)
row(G5, "a closed-loop result", "no NaN in any signal", A, f"{TR}::test_a_result_holds_no_nan")
row(
    G5,
    "unforced robot, random M, I, I_w, l, d, r and speeds (hypothesis)",
    "kinetic energy from the model's mass matrix conserved to 1e-7 over 1 s",
    P,
    f"{TP}::test_unforced_plant_conserves_kinetic_energy",
)
row(
    G5,
    "Sontag's law, random L_f V, L_h V, r >= 0, R > 0, m = 1..3 (hypothesis)",
    "V' <= 0, and V' = -sqrt(m^2 + r n^T R^-1 n)",
    P,
    f"{TP}::test_sontag_law_gives_a_nonpositive_vdot",
)
row(
    G5,
    "Sontag's law on lie_derivatives of a random 2-state, 2-input system (hypothesis)",
    "V' <= 0 at random states",
    P,
    f"{TP}::test_sontag_law_on_lie_derivatives_of_a_system_gives_a_nonpositive_vdot",
)
row(
    G5,
    "the kinematic law outside its boundary layer, random states (hypothesis)",
    "eq (63): V' = -K1|s1| - K2|s2|, both saturations",
    P,
    f"{TP}::test_eq_63_identity",
)
row(
    G5,
    "random plant parameters, gains and initial poses, both controllers (hypothesis)",
    "a result has no NaN, or a SimulationError with its time is raised",
    P,
    f"{TP}::test_a_result_never_holds_a_nan_without_an_error",
)

G6 = "Concurrency and caches"
row(
    G6,
    "a params dict changed in place (value, new key) between calls",
    "`by_params` recomputes (was: stale value)",
    A,
    f"{TR}::test_by_params_sees_a_dict_changed_in_place",
)
row(
    G6,
    "an array or nested list in params changed in place",
    "`by_params` recomputes",
    A,
    f"{TR}::test_by_params_sees_an_array_changed_in_place",
)
row(
    G6,
    "a declared block called again with its params dict changed in place",
    "a miss: the new values are used (was: stale hit)",
    A,
    f"{TR}::test_a_declared_block_misses_its_last_evaluation_after_an_in_place_change",
)
row(
    G6,
    "`ParamSet.resolver` with a dict made invalid in place",
    "ValueError (was: the old validated values)",
    R,
    f"{TR}::test_resolver_validates_a_dict_changed_in_place",
)
row(
    G6,
    "a block's `updfcn` called with a kept dict whose `plant_M` changes",
    "the new mass is used",
    A,
    f"{TR}::test_block_update_with_a_kept_dict_changed_in_place",
)
row(
    G6,
    "writing into the cached model's `mass_matrix`, `forcing`, `velocity_dynamics` f, h",
    "TypeError (ImmutableMatrix); later blocks unaffected",
    R,
    f"{TR}::test_cached_model_matrices_cannot_be_poisoned",
)
row(
    G6,
    "one loop simulated, then another loop built and simulated",
    "the other loop is unaffected",
    A,
    f"{TR}::test_bound_blocks_do_not_affect_other_loops",
)
row(
    G6,
    "two ResultFolder writers into one folder (one process)",
    "ConcurrentWriterError for the second; free again after",
    R,
    f"{TF}::test_two_result_folders_in_one_process_do_not_interleave",
)
row(
    G6,
    "two `reproduce` processes into one folder",
    "the second is refused at once (exit 2); the folder holds the first's complete result",
    W,
    f"{TF}::test_two_processes_writing_one_folder_do_not_interleave",
)
for k in ("simulated", "figure sim1_fig0.png", "figure sim2_fig1.png", "json", "before commit"):
    row(
        G6,
        f"`reproduce` interrupted (exception) at '{k}'",
        "the previous complete result (manifest and hashes check)",
        W,
        f"{TF}::test_reproduce_interrupted_before_the_commit_keeps_the_previous_result[{k}]",
    )
for k in ("1", "3", "6"):
    row(
        G6,
        f"`reproduce` interrupted during the commit after {k} move(s)",
        "the new complete result (finished from the journal)",
        W,
        f"{TF}::test_reproduce_interrupted_during_the_commit_completes_to_the_new_result[{k}]",
    )
row(
    G6,
    "a commit interrupted with no clean-up at all",
    "the next reader finishes it: the new complete result",
    W,
    f"{TF}::test_an_interrupted_commit_is_finished_by_the_next_reader",
)
for k, e in (
    ("figure sim1_fig2.png", "previous"),
    ("before commit", "previous"),
    ("rename4", "new"),
    ("committed", "new"),
):
    row(
        G6,
        f"`reproduce` killed by SIGKILL at '{k}'",
        f"the {e} complete result, never a mix or a 0-byte file",
        W,
        f"{TF}::test_reproduce_killed_by_sigkill_leaves_a_complete_result[{k}-",
    )


# -- issue 16: trust at scale ------------------------------------------------
K, F, H, I, U = (
    "not run: regenerated or compiled in memory, with a warning",
    "that run's status, time and signal; the others exact",
    "one line within the timeout; finished chunks kept, resumes",
    "interrupted: exit 130 within a second, nothing written",
    "no bound: converged false, bound null, exit 1",
)
TK, TB, TM, TL, TO = (
    "test_cache.py",
    "test_batch.py",
    "test_montecarlo.py",
    "test_cluster.py",
    "test_bound_cli.py",
)
G7 = "Trust at scale: code cache, batch engine, Monte Carlo, clusters, bound"
for inp, what, out, test in (
    (
        "the fused loop's source generated under PYTHONHASHSEED 0, 1, 12345 (OASMC, ASMC)",
        "one source (same SHA-256)",
        A,
        f"{TK}::test_generated_source_is_the_same_under_every_hash_seed",
    ),
    (
        "`source_digest` in two processes with other hash seeds",
        "the same digest",
        A,
        f"{TK}::test_source_digest_is_stable_across_processes",
    ),
    (
        "an upgrade of the integrators, batch engine, plant, fused loop or symbolic code; another Python, numba, llvmlite, LLVM, NumPy, SymPy",
        "all in the cache key (`code_key`)",
        A,
        f"{TK}::test_code_key_covers_integrators_plant_and_versions",
    ),
    (
        "`NUMBA_OPT=0` (a numba option)",
        "another cache key",
        A,
        f"{TK}::test_code_key_changes_with_a_numba_option",
    ),
    (
        "a keyed module loaded twice",
        "written once with its SHA-256 sidecar, not generated again; no `.pyc` written or read",
        A,
        f"{TK}::test_keyed_module_is_written_once_with_its_sidecar",
    ),
    (
        "a cached module edited after it was written",
        "CacheWarning 'does not match its recorded SHA-256'; regenerated",
        K,
        f"{TK}::test_an_edited_keyed_module_is_regenerated_with_a_warning",
    ),
    (
        "a cached module of another code version",
        "regenerated (was: the old code kept running)",
        K,
        f"{TK}::test_a_module_of_another_code_version_is_regenerated",
    ),
    (
        "a module planted under a predictable cache name (no sidecar)",
        "not run; regenerated with a warning",
        K,
        f"{TK}::test_a_planted_module_without_sidecar_is_not_run",
    ),
    (
        "a content-addressed module whose file differs from its source",
        "rewritten with a warning; the verified source runs",
        K,
        f"{TK}::test_content_addressed_file_that_differs_is_rewritten",
    ),
    (
        "a corrupted (non-UTF-8) cache file",
        "regenerated once with a warning, then healthy (was: failed on every run)",
        K,
        f"{TK}::test_a_corrupted_file_does_not_fail_forever",
    ),
    (
        "a generated module that raises on import",
        "its file removed (never left to fail again)",
        K,
        f"{TK}::test_a_module_that_does_not_import_is_removed",
    ),
    (
        "a shared cache folder of mode 1777 with a planted module",
        "never imported from: warning naming the folder and mode 0o1777; compiled in memory, numba's cache off",
        K,
        f"{TK}::test_a_folder_others_can_write_is_never_imported_from",
    ),
    (
        "a cache folder owned by another user",
        "warning 'owned by uid 65534'; not used",
        K,
        f"{TK}::test_a_folder_of_another_user_is_refused",
    ),
    (
        "a cache file of mode 0666",
        "warning 'lets other users change it'; rewritten privately",
        K,
        f"{TK}::test_a_file_of_another_user_or_writable_by_others_is_not_used",
    ),
    (
        "a folder above the cache of mode 0777 (not sticky)",
        "UnsafeCacheError naming that folder and its mode",
        R,
        f"{TK}::test_a_parent_folder_others_can_write_is_refused",
    ),
    (
        "numba `.nbi` (a pickle) writable by others; numba's cache folder of mode 0777",
        "the file removed; the folder not used (compiled in memory)",
        K,
        f"{TK}::test_numba_cache_files_of_others_are_removed",
    ),
    (
        "numba's machine code in the cache corrupted (`.nbc` overwritten)",
        "warning 'did not load'; removed and compiled in memory; the next process compiles it to disk again",
        K,
        f"{TK}::test_a_corrupted_numba_cache_file_is_removed_and_compiled_in_memory",
    ),
    (
        "a read-only or broken cache folder",
        "one warning, compiled in memory",
        K,
        f"{TK}::test_a_read_only_or_broken_cache_compiles_in_memory",
    ),
    (
        "`run_scenario` with a broken cache folder",
        "runs (was: failed)",
        A,
        f"{TK}::test_run_scenario_works_with_a_broken_cache",
    ),
    (
        "three processes compiling one entry at once",
        "one lock per entry: every process runs the one file written",
        A,
        f"{TK}::test_concurrent_compilers_agree_on_one_entry",
    ),
    (
        "a cache file written",
        "temporary name, fsync, rename; folder mode 0o700; no temporary file left",
        A,
        f"{TK}::test_write_atomically_leaves_no_temporary_file",
    ),
    (
        "`wmr-control cache info`, `prune`, `clear`",
        "entries, stale entries (edited or of another version) and sizes; prune removes the stale ones",
        A,
        f"{TK}::test_cache_info_clear_prune",
    ),
    (
        "`wmr-control cache info|prune|clear` on the command line",
        "the folder, its entries; files removed",
        A,
        f"{TK}::test_cache_command",
    ),
    (
        "`cache prune --older-than -1`, `nan`; `cache explode`",
        "one line, exit 2",
        C,
        f"{TK}::test_cache_command_usage_errors",
    ),
    (
        "a run whose right-hand side is finite but enormous at t = 0 (`kin_sigma = 1e150`), at every position of a batch, 1 and 2 threads",
        "that run: 'step size' at t = 0 s with the signal; every other run equal to its single run, bit for bit (was: SystemError, or zeros marked ok)",
        F,
        f"{TB}::test_an_extreme_run_at_any_position_leaves_the_others_exact",
    ),
    (
        "a run that ends before t_final with status 0",
        "reported 'stopped before its final time' (never ok)",
        F,
        f"{TB}::test_no_run_is_ok_before_its_final_time",
    ),
    (
        "an exception inside the compiled parallel loop",
        "each run repeated on its own; only the one that raises gets 'exception inside the compiled loop'",
        F,
        f"{TB}::test_an_exception_inside_the_compiled_loop_is_that_run_s_status",
    ),
    (
        "the integrators in plain Python (RK45 and RK4, with a switching time)",
        "exponential decay to 1e-7",
        A,
        f"{TB}::test_python_integrators_solve_exponential_decay",
    ),
    (
        "an underflowing first RK45 step (plain Python)",
        "STEP_TOO_SMALL at t = 0 (no division by zero)",
        F,
        f"{TB}::test_python_integrators_refuse_an_underflowing_first_step",
    ),
    (
        "a NaN rate, a guard, an exhausted budget (plain Python)",
        "their own status and time",
        F,
        f"{TB}::test_python_integrators_report_nonfinite_budget_and_rhs_status",
    ),
    (
        "a run with no segment",
        "STEP_TOO_SMALL, not ok",
        F,
        f"{TB}::test_python_integrators_refuse_a_run_without_segments",
    ),
    (
        "`samples=True`, `seed=-1`, `seed='1'`, `t_final=inf`, spreads and distributions given bools or strings, a relative spread of a key whose default is 0, a key in both",
        "ValueError naming the setting and value, before any run",
        R,
        f"{TM}::test_bad_settings_are_refused_before_any_run",
    ),
    (
        "an invalid sample in the last chunk",
        "ValueError naming the sample, its values and the range, before the first run (was: after the other chunks)",
        R,
        f"{TM}::test_every_sample_is_validated_before_the_first_run_and_named",
    ),
    (
        "a checkpointed study with a callable distribution",
        "a lambda refused (needs a stable name); a module-level function or `named(...)` resumes",
        A,
        f"{TM}::test_callables_resume_with_a_stable_name",
    ),
    (
        "resuming after a code change; a saved chunk whose samples differ",
        "the study records the code key: chunks of another version recomputed, a mismatched chunk recomputed, never mixed; another seed refused naming it",
        A,
        f"{TM}::test_resume_checks_code_version_and_chunks",
    ),
    (
        "a checkpoint of an earlier format, or a broken `study.json`",
        "its chunks removed with a warning and computed again (never mixed, never failing forever)",
        A,
        f"{TM}::test_a_checkpoint_of_an_earlier_format_or_a_broken_stamp_is_recomputed",
    ),
    (
        "`montecarlo --controller oasmc,oasmc`, `--seed -1`, `--t-final inf`, a bad `--scheduler`, …",
        "one line, exit 2, no chunk run",
        C,
        f"{TM}::test_command_usage_errors_are_one_line_exit_2_before_any_run",
    ),
    (
        "`montecarlo` into the folder of another study",
        "one line 'another study' naming the setting, exit 2",
        C,
        f"{TM}::test_command_another_study_in_the_folder_is_one_line",
    ),
    (
        "two writers into one `--out`",
        "the second refused at once, one line, exit 2",
        C,
        f"{TM}::test_command_refuses_a_second_writer_into_out",
    ),
    (
        "a second run with another `--format`",
        "the previous run's table removed; manifest with hashes, settings and code version",
        W,
        f"{TM}::test_command_removes_files_of_a_previous_run",
    ),
    (
        "Monte Carlo histograms of two controllers",
        "one x-axis per metric; log scale when the ranges differ x10",
        A,
        f"{TM}::test_histograms_share_an_axis_per_metric_with_log_when_ranges_differ",
    ),
    (
        "a Dask worker process killed mid-study (no nanny)",
        "the same table",
        A,
        f"{TL}::test_a_worker_killed_mid_study_gives_the_same_table",
    ),
    (
        "every Dask worker killed mid-study",
        "ClusterError 'no worker is connected for 3 s' (was: waited forever); resume gives the same table",
        H,
        f"{TL}::test_all_workers_killed_stops_within_the_timeout_then_resumes",
    ),
    (
        "a scheduler with no worker",
        "ClusterError within the timeout",
        H,
        f"{TL}::test_no_worker_at_all_stops_within_the_timeout",
    ),
    (
        "the scheduler killed mid-study",
        "one line, exit 1, no result committed",
        H,
        f"{TL}::test_a_lost_scheduler_is_one_line",
    ),
    (
        "`bound --figure fig.xyz`, `--json` = `--figure`, `--n x`",
        "one line, exit 2, before any work",
        C,
        f"{TO}::test_more_usage_errors_before_any_work",
    ),
    (
        "a solve that did not converge",
        "'NOT A BOUND'; JSON converged false, bound null; exit 1",
        U,
        f"{TO}::test_an_unconverged_solve_is_no_bound",
    ),
    (
        "an infeasible constraint (`int_q1_sq<=0`)",
        "no bound; exit 1",
        U,
        f"{TO}::test_an_infeasible_constraint_is_no_bound",
    ),
    (
        "Ctrl-C during an IPOPT solve",
        "stops within a second, exit 130, no other start, nothing written (was: swallowed by CasADi)",
        I,
        f"{TO}::test_the_first_ctrl_c_stops_within_a_second_with_130_and_nothing_written",
    ),
):
    row(G7, inp, what, out, test)


# -- issue 26: compiled C controllers, URDF files, processes --------------------------
TCS, TU, TPR = "test_c_security.py", "test_urdf_numbers.py", "test_processes.py"
I2 = "terminated: exit 143, the lock and the staging folder removed"
G8 = "Compiled C controllers (issue 26)"
# a row naming a test without an id covers every case of it (shown as `test[…]`)
for inp, what, out, test in (
    (
        "`build_c_library` called twice for one C text",
        "built once from the text in memory (staging folder, renamed into place) into `c/<prefix>_<digest>/`: `.h`, `.c`, `.so`, SHA-256 sidecar, mode 0o700/0o600; the second call verifies and returns it",
        A,
        f"{TCS}::test_a_library_is_built_once_into_the_cache_and_verified",
    ),
    (
        "a library planted in the cache (replacing the built one, planted before any build, or with a stale sidecar) whose constructor writes a marker file",
        "never loaded (only hashed): CBuildWarning 'built in a private temporary folder'; the marker file is absent; the entry removed, rebuilt into the cache next time",
        K,
        f"{TCS}::test_a_planted_library_never_runs",
    ),
    (
        "the cached `.c` edited",
        "CBuildWarning 'does not match its recorded SHA-256'; built from the text in memory: results unchanged",
        K,
        f"{TCS}::test_an_edited_source_in_the_cache_is_not_used",
    ),
    (
        "the cached `.so` truncated to 100 bytes",
        "a new process: exit 0, the warning, the right answer (was: `dlopen` of the broken file)",
        K,
        f"{TCS}::test_a_truncated_library_does_not_crash",
    ),
    (
        "a cached library of mode 0666, of another user (uid 65534), an entry folder of mode 0777 or a symbolic link",
        "refused naming the reason; built privately; a link removed, its target untouched",
        K,
        f"{TCS}::test_foreign_or_writable_entries_are_refused",
    ),
    (
        "a full, read-only or unwritable cache (ENOSPC, EROFS, EACCES)",
        "one CBuildWarning with the error; built in a private temporary folder (mode 0o700); no raw OSError",
        K,
        f"{TCS}::test_a_full_or_read_only_cache_builds_privately",
    ),
    (
        "a cache folder of mode 0777, or `WMR_CONTROL_CACHE` a file, when building a C library",
        "CacheWarning naming it, then a private build (nothing written into the shared folder)",
        K,
        f"{TCS}::test_an_untrusted_or_unusable_cache_folder_builds_privately",
    ),
    (
        "the private temporary folder of a process",
        "removed when the process exits",
        A,
        f"{TCS}::test_the_private_folder_is_removed_at_exit",
    ),
    (
        "four threads building one C library at once",
        "one compilation, one path, no warning",
        A,
        f"{TCS}::test_threads_build_one_library_once",
    ),
    (
        "three processes building one C library at once",
        "one entry, the same path and answer in each, no warning, no staging folder left",
        A,
        f"{TCS}::test_processes_build_one_library",
    ),
    (
        "`CC='cc -DTOY_ANSWER=41'` (a compiler with arguments)",
        "split with `shlex`, honoured (answer 41) and part of the key (another entry than plain `cc`)",
        A,
        f"{TCS}::test_cc_with_arguments_is_honoured_and_in_the_key",
    ),
    (
        "`CC=/bin/false`, `CC='no-such-compiler -O2'`, `CC=\"gcc 'unbalanced\"`",
        "CompilerError / CompilerNotFound (RuntimeError), one line naming the command and its first error; nothing cached",
        R,
        f"{TCS}::test_a_failing_or_missing_compiler_is_one_line",
    ),
    (
        "a C file that does not compile",
        "CompilerError: one line with the compiler and its first `error:` line; every message in `.output`",
        R,
        f"{TCS}::test_a_compile_error_names_the_compiler_and_its_first_error",
    ),
    (
        "`export-c --check` with `CC=/bin/false` or a missing compiler",
        "one line naming the compiler, exit 2, nothing written into `--out` (checked before writing)",
        C,
        f"{TCS}::test_export_c_check_with_a_bad_compiler_is_one_line_exit_2",
    ),
    (
        "`export-c --sample-time 1e-300`, `1e300`, `0`, `-0.005`, `nan`, `inf`, `2`, `9e-7`",
        "one line 'must be a finite time from 1e-06 s (1 MHz) to 1 s', exit 2",
        C,
        f"{TCS}::test_export_c_sample_time_out_of_range_is_one_line_exit_2",
    ),
    (
        "the title, notes, units, a parameter's doc and unit `a */ #include <stdio.h> /* ??/` with newlines, `//`, non-ASCII and a backslash",
        "comments stay comments (one line, ASCII, `* /`, `? ?`, `<U+XXXX>`), strings stay strings (octal escapes, `?\\?`): the preprocessed library includes no `<stdio.h>`; compiles with `-std=c99 -Wall -Wextra -Werror -pedantic`; the status message carries the text",
        A,
        f"{TCS}::test_hostile_titles_notes_units_and_docs_stay_comments",
    ),
    (
        "the same text in a time function's (reference's) title, notes, comments and guard message",
        "comments only; compiles with -Werror -pedantic",
        A,
        f"{TCS}::test_hostile_text_in_a_time_function_stays_a_comment",
    ),
    (
        "a prefix, state, input, output or parameter named `a */ #include ...`, `int`, `NAN`, `__x`, `_Y`, `9lives` or the empty name",
        "ValueError naming the name (a C identifier, not a keyword, not a `<math.h>` macro, not reserved)",
        R,
        f"{TCS}::test_hostile_identifiers_are_refused_naming_them",
    ),
    (
        "a time function's output, guard or continuous name hostile; an output named `prev`",
        "ValueError",
        R,
        f"{TCS}::test_hostile_names_of_a_time_function_are_refused",
    ),
    (
        "`CController(..., prefix='a */ ...')`",
        "ValueError before any library is loaded",
        R,
        f"{TCS}::test_a_controller_with_a_hostile_prefix_is_refused_before_loading",
    ),
    (
        "`write_c_library` whose second write, or second rename, fails",
        "the previous `.h`/`.c` pair (or none) and no staging folder: never half a pair",
        W,
        f"{TCS}::test_write_c_library_never_leaves_half_a_pair",
    ),
    (
        "`cache clear` with `__pycache__`, a module and a C entry that are symbolic links to other folders",
        "the links removed; the other folders' files untouched; the real C entry cleared",
        A,
        f"{TCS}::test_cache_clear_never_follows_a_symbolic_link",
    ),
    (
        "a cache whose `c` folder is a symbolic link",
        "listed as stale; prune removes the link, never what it points to",
        A,
        f"{TCS}::test_a_c_folder_that_is_a_link_is_never_entered",
    ),
    (
        "`cache info`, `prune`, `clear` with compiled C libraries (one current, one of the layout before sidecars, one edited)",
        "listed as entries (`c/<name>`); the old and the edited ones stale; prune and clear remove them",
        A,
        f"{TCS}::test_cache_info_prune_and_clear_the_c_libraries",
    ),
    (
        "`WMR_CONTROL_CACHE` a regular file, for `cache info`, `clear`, `prune`",
        "one line 'is not a folder', exit 2, the file untouched",
        C,
        f"{TCS}::test_a_cache_path_that_is_a_file_is_one_line_exit_2",
    ),
    (
        "a C library with no reference, or no measurements",
        "that struct and its argument omitted (C99 has no empty struct); compiles with -Werror -pedantic; `CController` equals the Python step to 1e-12",
        A,
        f"{TCS}::test_an_empty_input_group_has_no_struct_and_no_argument",
    ),
    (
        "an initial state `('expr', 2 gain + sqrt(1 + y^2) - Ts/4)` of a measurement or of a reference input",
        "printed into `_init`; the value equals the expression; reading the reference adds `r` to `_init` and `<prefix>_init_reads_reference`",
        A,
        f"{TCS}::test_an_initial_state_given_as_an_expression",
    ),
    (
        "an initial expression in a state, in a stray symbol, a string, or for an unknown state",
        "ValueError naming the state and the symbols",
        R,
        f"{TCS}::test_a_bad_initial_expression_is_refused",
    ),
):
    row(G8, inp, what, out, test)

G9 = "URDF files (issue 26)"
for case, inp in {
    "1_0": '`<mass value="1_0"/>` (Python\'s float reads 10)',
    "nan": '`<mass value="nan"/>`',
    "NaN": '`<mass value="NaN"/>`',
    "inf": '`<mass value="inf"/>`',
    "-inf": '`<mass value="-inf"/>`',
    "INF": '`<mass value="INF"/>`',
    "0x10": '`<mass value="0x10"/>` (hexadecimal)',
    "1e999": '`<mass value="1e999"/>` (overflows to inf)',
    "\\\\u0661\\\\u0660": '`<mass value="\u0661\u0660"/>` (Arabic-Indic digits; Python\'s float reads 10)',
    "\\\\uff11\\\\uff10": '`<mass value="\uff11\uff10"/>` (full-width digits)',
    "10kg": '`<mass value="10kg"/>`',
    "empty": '`<mass value=""/>`',
    "1,5": '`<mass value="1,5"/>`',
}.items():
    row(
        G9,
        inp,
        "ValueError on one line: `link 'base_link' mass value = ... is invalid` (an XML Schema double only)",
        R,
        f"{TU}::test_only_decimal_numbers_are_read[{case}]",
    )
for inp, what, out, test in (
    (
        '`<mass value="+6.14"/>`, `.614e1`, `614E-2`, ` 6.14 `, `6.`',
        "read as the XML Schema double they spell",
        A,
        f"{TU}::test_decimal_spellings_are_read",
    ),
    (
        '`xyz="0 -0.1_45 0"` in a joint origin',
        "ValueError naming the joint, `origin xyz` and the text",
        R,
        f"{TU}::test_underscore_in_a_coordinate",
    ),
    *(
        (
            f'`<mass value="{value}"/>`',
            "ValueError: `link 'base_link': mass = ... must be in [1e-09, 100000] kg`",
            R,
            f"{TU}::test_masses_past_the_range[{value}]",
        )
        for value in ("1e-320", "1e-10", "1e308", "2e5")
    ),
    (
        "a mass of 1e-5 kg (a dummy link) or 1e5 kg",
        "read",
        A,
        f"{TU}::test_masses_at_the_range_ends_are_read",
    ),
    (
        '`ixx="1e300"`',
        "ValueError: `inertia ixx = '1e300' is invalid: must be in [-1e+06, 1e+06] kg m^2`",
        R,
        f"{TU}::test_inertia_past_the_range",
    ),
    (
        "a joint origin 145 000 m away; a collision box of negative size",
        "ValueError: `must be in [-100, 100] m; the file may be in millimetres`; `box size ... must be in [0, 100] m`",
        R,
        f"{TU}::test_lengths_past_the_range",
    ),
    (
        "a file in millimetres (wheel radius 80, track 145)",
        "ValueError on one line: `radius = 80.0`, `(0, 2] m`, 'millimetres'; with `wheel_radius=0.08` the wheels 145 m apart: 'the track must be at most 20 m'",
        R,
        f"{TU}::test_a_file_in_millimetres_is_refused",
    ),
    (
        "`derive --urdf` of a file in millimetres",
        "one line naming the file and 'millimetres', exit 2",
        C,
        f"{TU}::test_cli_derive_refuses_a_bad_urdf_in_one_line[millimetres]",
    ),
    (
        '`derive --urdf` of a file with `<mass value="6_14"/>`',
        "one line naming the file and `'6_14'`, exit 2",
        C,
        f"{TU}::test_cli_derive_refuses_a_bad_urdf_in_one_line[underscore]",
    ),
    (
        "a wheel joint with `<mimic joint=...>` (found, or given as `left_wheel`)",
        "ValueError: 'no two coaxial driven wheels', the joint 'mimics joint' the other",
        R,
        f"{TU}::test_a_mimic_wheel_is_not_driven",
    ),
    *(
        (
            f"a revolute wheel joint with {limits}",
            "ValueError: 'no two coaxial driven wheels': 'is revolute with limits lower = ... it cannot turn'",
            R,
            f"{TU}::test_a_revolute_wheel_that_cannot_turn_is_not_driven[{case}]",
        )
        for case, limits in (
            ("no-lower-upper", "no lower, upper (both 0)"),
            ("zero-zero", '`lower="0" upper="0"`'),
            ("equal", '`lower="0.5" upper="0.5"`'),
        )
    ),
    (
        "a revolute wheel joint with limits ±1e9; one with lower 1 > upper -1",
        "the first is driven; the second ValueError `limit lower = 1.0 > upper = -1.0`",
        A,
        f"{TU}::test_a_revolute_wheel_that_turns_is_driven",
    ),
    *(
        (
            f"`load_urdf(..., {arg})`",
            what,
            R,
            f"{TU}::test_keyword_arguments_are_type_checked[{case}]",
        )
        for case, arg, what in (
            (
                "radius-bool",
                "wheel_radius=True",
                "TypeError: `wheel_radius = True is invalid: ... got bool`",
            ),
            (
                "radius-str",
                "wheel_radius='0.1'",
                "TypeError: `wheel_radius = '0.1' is invalid: ... got str`",
            ),
            (
                "radius-one-tuple",
                "wheel_radius=(0.08,)",
                "ValueError: 'give one radius or two (right, left), not 1'",
            ),
            ("radius-three-tuple", "wheel_radius=(0.08, 0.08, 0.08)", "ValueError: '... not 3'"),
            ("radius-str-in-tuple", "wheel_radius=(0.08, '0.08')", "TypeError: '... got str'"),
            ("radius-nan", "wheel_radius=nan", "ValueError: `must be in (0, 2] m`"),
            ("radius-80", "wheel_radius=80", "ValueError: `must be in (0, 2] m`"),
            (
                "right-wheel-int",
                "right_wheel=3",
                "TypeError: `right_wheel = 3 is invalid: must be a joint or child link name`",
            ),
            ("left-wheel-empty", "left_wheel=''", "TypeError: `left_wheel = '' is invalid`"),
            ("left-wheel-bool", "left_wheel=True", "TypeError: `left_wheel = True is invalid`"),
        )
    ),
    (
        "`wheel_radius` 0.1, `np.float64(0.1)`, `[0.08, 0.08]`, `1`",
        "read as (right, left) radii",
        A,
        f"{TU}::test_radius_keyword_forms_that_are_read",
    ),
    *(
        (f"`load_urdf({arg})`", what, R, f"{TU}::test_bad_paths[{case}]")
        for case, arg, what in (
            ("empty", "''", "ValueError: `path = '' is empty`"),
            ("bytes", "b'paper.urdf'", "TypeError: `path = b'paper.urdf' is invalid`"),
            ("none", "None", "TypeError: `path = None is invalid`"),
        )
    ),
    (
        "`load_urdf` of a folder",
        "ValueError: 'is not a regular file'",
        R,
        f"{TU}::test_not_a_regular_file",
    ),
    *(
        (
            f"`{command} --urdf ''`",
            "one line naming `--urdf`, 'is empty', exit 2, nothing written (was: the paper's robot)",
            C,
            f"{TU}::test_cli_refuses_an_empty_urdf[{command}]",
        )
        for command in ("derive", "animate", "montecarlo")
    ),
    (
        "a URDF file with 20 000 fixed bodies; one with 101 `<joint>`s",
        "ValueError 'has 20004 <link>s: at most 100' before any symbolic work (was: `derive` not done after 240 s)",
        R,
        f"{TU}::test_too_many_links_are_refused_before_any_work",
    ),
    (
        "`derive --urdf` of the file with 20 000 fixed bodies",
        "one line naming the file and 'at most 100', exit 2",
        C,
        f"{TU}::test_cli_derive_refuses_a_bad_urdf_in_one_line[20000-bodies]",
    ),
    (
        "96 extra fixed bodies (100 links in all)",
        "read; the total mass includes them",
        A,
        f"{TU}::test_links_up_to_the_limit_are_read",
    ),
    (
        "a Python `Robot` description with 101 extra bodies",
        "ValueError: 'has 101 bodies and casters: at most 100'",
        R,
        f"{TU}::test_a_python_description_with_too_many_bodies",
    ),
    (
        "a URDF file of 10 000 001 bytes",
        "ValueError 'is 10000001 bytes: at most 10000000', nothing parsed",
        R,
        f"{TU}::test_a_huge_file_is_not_read",
    ),
    *(
        (
            inp,
            "ValueError: 'refused: ... entity declarations and external references are not read' (defusedxml)",
            R,
            f"{TU}::test_entities_are_refused[{case}]",
        )
        for case, inp in (
            (
                "quadratic-blowup",
                "an entity of 10 000 characters used 1000 times (quadratic blow-up)",
            ),
            ("external-file-entity", "an external entity reading `file:///etc/passwd`"),
            ("parameter-entity", "a parameter entity from `http://example.invalid/p.dtd`"),
        )
    ),
    (
        "a DOCTYPE naming an external DTD",
        "nothing fetched; the robot reads",
        A,
        f"{TU}::test_an_external_dtd_is_not_fetched",
    ),
):
    row(G9, inp, what, out, test)

G10 = "Processes and bounded work (issue 26)"
for inp, what, out, test in (
    (
        "Ctrl-C sent to each worker of a `worker_pool`",
        "ignored by the workers (the parent decides); the pool still works",
        A,
        f"{TPR}::test_a_pool_works_and_its_workers_ignore_ctrl_c",
    ),
    (
        "the parent of a `worker_pool` killed by SIGKILL",
        "its workers exit (was: orphans kept running and held its stdout open)",
        A,
        f"{TPR}::test_the_workers_of_a_killed_parent_exit",
    ),
    (
        "SIGTERM to the process",
        "`Terminated` (a KeyboardInterrupt) raised in the main thread",
        A,
        f"{TPR}::test_sigterm_raises_terminated_in_the_main_thread",
    ),
    (
        "SIGTERM during `montecarlo --samples 100000 --out mc`",
        "exit 143, last line 'terminated'; no `.wmr-control.lock` and no staging folder left",
        I2,
        f"{TPR}::test_sigterm_during_montecarlo_removes_the_lock_and_the_stage",
    ),
    (
        "a sampled run of 10^6 s at a sample time of 10^6 s (RK4)",
        "ValueError 'RK4 needs ... right-hand-side calls, more than' the budget, before it starts (was: 10^9 steps, > 240 s)",
        R,
        f"{TPR}::test_a_sampled_run_too_long_to_do_is_refused_before_it_starts[a-million-seconds]",
    ),
    (
        "a sampled run with `max_step=1e-12`",
        "ValueError 'RK4 needs ... right-hand-side calls, more than' the budget, before it starts",
        R,
        f"{TPR}::test_a_sampled_run_too_long_to_do_is_refused_before_it_starts[a-tiny-step]",
    ),
    (
        "`t_final` 1 s, 20 s, 10^6 s, 1e300 s with no `max_rhs_calls`; `max_rhs_calls` 0, -5, 2.5, True, '100'",
        "default budget 200 000, 1 000 000, at most 20 000 000 whatever the horizon; a larger budget asked for is allowed; the bad ones ValueError 'must be a positive int'",
        A,
        f"{TPR}::test_the_default_budget_is_bounded_whatever_the_horizon",
    ),
):
    row(G10, inp, what, out, test)

TBC, TCA, TSL, TCH, TMF = (
    "test_batch_checks.py",
    "test_c_python_agree.py",
    "test_sensor_limits.py",
    "test_cluster_handshake.py",
    "test_montecarlo_format.py",
)
for inp, what, out, test in (
    (
        "a declared law whose command is sqrt(-1), log 0, 1/0 or 0/0 at the start, in `run_batch`",
        "the run fails naming the signal and t = 0 (was: status 'ok', the command saturated to 15 N m)",
        S,
        f"{TBC}::test_a_non_finite_command_fails_the_run_naming_signal_and_time",
    ),
    (
        "the same laws in the Python loop",
        "the same refusal, the same signal",
        S,
        f"{TBC}::test_the_python_loop_fails_the_same_run",
    ),
    (
        "a command that turns NaN after the start and stays so",
        "the run fails naming the signal (at the run's end)",
        S,
        f"{TBC}::test_a_command_that_turns_nan_later_is_not_reported_ok",
    ),
    (
        "a declared NaN law in `monte_carlo`",
        "every run's status names the signal; none is 'ok'",
        S,
        f"{TBC}::test_a_declared_nan_law_fails_in_monte_carlo",
    ),
    (
        "`run_batch(max_rhs_calls=0, -5, 2.5, True)`, `t_final=True`, `rtol=False`, `x0='abc'`, ragged `x0`",
        "ValueError or TypeError naming the setting",
        R,
        f"{TBC}::test_bad_run_settings_are_refused_by_name",
    ),
    (
        "the same settings for a sampled batch",
        "the same refusals",
        R,
        f"{TBC}::test_a_sampled_batch_refuses_the_same_settings",
    ),
    (
        "`Sensors(encoder_counts=10**400)`, `2**70`, `2**32 + 1`",
        "ValueError: 'must be at most 4294967296 (2^32) counts per revolution' (was: a raw OverflowError; a guard failure at 0.57 s)",
        R,
        f"{TSL}::test_encoder_counts_past_the_limit_are_refused",
    ),
    (
        "`montecarlo --scheduler` at a port that accepts and never speaks Dask",
        "UsageError in one line within the connect limit (was: a hang past every timeout)",
        C,
        f"{TCH}::test_a_port_that_is_not_a_scheduler_is_refused_in_one_line",
    ),
    (
        "`montecarlo --format parquet` without pyarrow",
        "one line naming the extra and `--format csv`, exit 2, no folder made",
        C,
        f"{TMF}::test_an_explicit_parquet_without_pyarrow_is_still_one_line_exit_2",
    ),
):
    row(G7, inp, what, out, test)

for inp, what, out, test in (
    (
        "4 000 inputs with one or two of ±0, denormals, ±1e308, ±inf, NaN into the C and the Python step",
        "the same status code in every case (was: 59 and 50 differences for the OASMC and the ASMC)",
        A,
        f"{TCA}::test_status_codes_agree_at_extreme_inputs",
    ),
    (
        "a sampled run with the C controller in the loop",
        "the loop's Python update is the C library's arithmetic, to the bit",
        A,
        f"{TCA}::test_the_loop_runs_the_arithmetic_of_the_c_library",
    ),
    (
        "a parameter rule given a string bound or matrix",
        "TypeError naming the rule; nothing reaches SymPy's parser",
        R,
        f"{TCA}::test_a_rule_refuses_a_string_for_sympy",
    ),
):
    row(G8, inp, what, out, test)

# -- rows still to come -------------------------------------------------------------
# Later fixes of issue 26 add their rows here, in the group they belong to (the
# doc orders rows by group, so a row added here still lands in its section):
# the C status codes -> G8, batch NaN -> G7. A row naming a new test file puts it
# in run_files(); add that file to the command in this module's doc too
# (test_the_run_command_lists_every_file checks it).


class MissingTest(LookupError):
    """A row's test has no line in the pytest run the doc is made from."""


def run_files():
    """The test files the rows name, in the order they first appear."""
    return list(OrderedDict((test.partition("::")[0], 0) for *_, test in rows))


def run_command():
    """The pytest command over :func:`run_files`, as lines of the doc."""
    words = [f"tests/{f}" for f in run_files()]
    lines, line = [], "python -m pytest"
    for word in words:
        if len(line) + 1 + len(word) > 88:
            lines.append(line + " \\")
            line = "   "
        line += " " + word
    return [*lines, line]


def shown_as(test, every_case=False):
    """How the doc shows a row's test: `test[id…]` for an id prefix, `test[…]` for every case."""
    if test.endswith("-"):
        return test[:-1] + "…]"
    return test + "[…]" if every_case else test


# status from a pytest run
def render(run_file):
    status = {}
    for line in open(run_file):
        m = re.match(r"(PASSED|FAILED|ERROR) (.+?)(?: - .*)?$", line.rstrip("\n"))
        if m:
            status[m.group(2)] = m.group(1)

    def find(test):
        key = "tests/" + test
        hits = [
            k
            for k in status
            if k == key or (key.endswith("-") and k.startswith(key)) or k.startswith(key + "[")
        ]
        if not hits:
            if key.endswith("-"):
                hits = [k for k in status if k.startswith(key[:-1])]
            if not hits:
                raise MissingTest(
                    f"{run_file} has no PASSED, FAILED or ERROR line for {test}: "
                    f"run pytest on tests/{test.partition('::')[0]}"
                )
        states = {status[h] for h in hits}
        # a test named without an id covers every case: shown as test[…]
        every_case = "[" not in test and all("[" in h for h in hits)
        return ("fails" if "FAILED" in states or "ERROR" in states else "passes"), every_case

    out = [
        "# Reliability catalogue",
        "",
        "Bad input, misuse and faults, what the library and the command line do about",
        "each, and the test that checks it (issue 8). Every row is a test case in",
        "`tests/` (file::test[id]); run them with",
        "",
        "```bash",
        *run_command(),
        "```",
        "",
        "Outcomes: **refused** — an exception naming the argument, the value and the",
        "allowed range; **accepted** — the input is taken and changes the result as it",
        "should; **SimulationError** — the run stops naming the time and the signal;",
        "**CLI exit 2** — one line on stderr, exit status 2, before any simulation;",
        "**complete result** — a results folder reads as the previous complete result",
        "or the new complete one; **property** — a hypothesis property over the allowed",
        "ranges; **spec: not met yet** — behaviour specified for the simulate /",
        "closed_loop / composite rework, whose test fails today.",
        "",
        "How the classes of issue 8 are fixed at their root:",
        "",
        "- *No code runs from strings*: `symbolic.safe_expr` builds SymPy objects from",
        "  Python's `ast` with an allow-list (numbers, names, `+ - * / **`, unary",
        "  signs, calls of sin cos tan … atan2 exp log sqrt Abs sign Min Max); every",
        "  public entry point (`reference_expressions`, `reference_generator`,",
        "  `generate`, `lie_derivatives`, `sontag_law`, `asmc_law`, `composite_law`,",
        "  `composite_controller`) converts through it; a source grep keeps",
        "  `sympify`/`parse_expr`/`eval` out of the library.",
        "- *Atomic results*: `wmr_control.core.atomic` (temporary file + fsync +",
        "  `os.replace`; `ResultFolder` stages a set of files, writes the manifest,",
        "  then a journal — the commit point — then moves the files, the manifest last;",
        "  an interrupted commit is finished by the next writer or `read_results`; an",
        "  `fcntl` lock refuses a second writer).",
        "- *Command line*: `check_output_path(path, kind=..., option=...)` raises",
        "  `UsageError`, which `main()` prints as one line with exit 2; `reproduce`",
        "  checks `--out`, `--json`, `--signals` and the folder's lock before importing",
        "  anything heavy.",
        "- *Parameters*: caches compare a snapshot of the dict (keys and values by",
        "  identity, arrays and lists by content); `simulate` refuses, for a whole",
        "  block loop, a key outside its blocks' union, naming the nearest key.",
        "- *Shared state*: the cached robot model hands out `ImmutableMatrix`.",
        "- *For sub-command authors*: before any work, call",
        "  `wmr_control.core.atomic.check_output_path(path, kind='file' | 'folder', option='--out')`",
        "  and `check_folder_free(folder)`, or raise `wmr_control.core.atomic.UsageError`;",
        "  `wmr_control.cli.main` prints it as one line and returns 2 (an unforeseen",
        "  `OSError` too; `KeyboardInterrupt` returns 130, a closed stdout 141).",
        "  Write a set of files with `with ResultFolder(folder) as out: ...;",
        "  out.commit(settings=..., versions=...)` and read it back with",
        "  `read_results(folder)`, which finishes an interrupted commit and checks",
        "  every file against the manifest (files a previous run wrote and this one",
        "  did not stay in the folder but are not in the manifest).",
        "- *Paths*: a user's `Symbol('t')` is matched by name; non-smooth functions",
        "  are refused by name; NaN and overflow are reported as such.",
        "- *Code cache* (issue 16, `wmr_control.engine.cache`): code is imported, and",
        "  numba's cache used, only from a folder of this user that no one else can",
        "  write (the folder chain and every file checked: owner and mode); every",
        "  keyed module has a SHA-256 sidecar with the code key (generating modules,",
        "  package, Python, numba, llvmlite, LLVM, NumPy, SymPy, `NUMBA_*` options) and",
        "  is verified on load; imports run the verified bytes held in memory (no",
        "  `.pyc`); writes are temporary file + rename under a per-entry `fcntl` lock;",
        "  an unsafe, read-only or broken cache gives one warning and compiles in",
        "  memory; a broken entry is removed. `wmr-control cache info|clear|prune`.",
        "- *Batch engine*: the integrators are a module (`engine/integrators.py`,",
        "  tested in plain Python) compiled with `error_model='numpy'`, so nothing",
        "  raises inside the parallel loop; the first RK45 step and every step are",
        "  checked (positive, finite, above the spacing of floats); a run's status",
        "  starts as 'not finished'; if the compiled loop raises, each run is repeated",
        "  on its own; a run ending before `t_final` is never 'ok'.",
        "- *Monte Carlo*: `prepare_study` checks every setting, draws and validates",
        "  every sample and compares the checkpoint's identity (settings and code",
        "  key) before the first run; saved chunks are checked against the samples;",
        "  the command locks `--out` (`ResultFolder`) and commits a manifest.",
        "- *Clusters*: at most two chunks per worker in flight; no worker or no",
        "  finished chunk for `--cluster-timeout` s (default 120) stops with one line;",
        "  a lost scheduler is one line; the saved chunks resume.",
        "- *bound*: the computation runs in a forked child (Ctrl-C kills it at once:",
        "  exit 130, nothing written); CasADi's swallowed Ctrl-C is re-raised in",
        "  process; an unconverged or infeasible solve is no bound (`converged:",
        "  false`, `bound: null`, exit 1).",
        "- *Compiled C* (issue 26, `wmr_control.engine.c_build`): a library is built",
        "  once per content from the text in memory into `c/<prefix>_<digest>/`",
        "  (staging folder renamed into place, SHA-256 sidecar, per-entry lock) and",
        "  checked before every load (owner, mode, the text, the hash); one that was",
        "  planted, edited, truncated or is writable by others is never loaded: it is",
        "  removed and the library built in a private folder of the process, with one",
        "  `CBuildWarning`. Names are C identifiers or refused; text becomes comments",
        "  and strings that stay so.",
        "- *URDF files* (issue 26, `symbolic.urdf`): numbers are XML Schema decimals",
        '  within the ranges of docs/robots.md ("Numbers in a URDF file"): a mass',
        "  1e-9 to 1e5 kg, an inertia ±1e6 kg m², a length ±100 m, a wheel radius",
        "  (0, 2] m, a track at most 20 m; at most 100 links and joints and 10 MB,",
        "  checked before any symbolic work; a `<mimic>` or locked joint drives no",
        "  wheel; defusedxml reads the file (no entities, nothing fetched).",
        "- *Processes and bounded work* (issue 26, `wmr_control.core.processes`,",
        "  `wmr_control.loop.budget`): every pool's workers exit when their parent",
        "  dies and leave Ctrl-C to it; SIGTERM is handled as Ctrl-C (cleanup, exit",
        "  143); a run is given at most 20 million right-hand-side calls unless it",
        "  asks for more (`max_rhs_calls`), and one that needs more is refused before",
        "  it starts.",
        "",
    ]
    groups = OrderedDict()
    for g, *rest in rows:
        groups.setdefault(g, []).append(rest)
    counter, gcount = Counter(), Counter()
    n = 0
    for g, items in groups.items():
        out += [
            f"## {g}",
            "",
            "| # | bad input or fault | what happens | outcome | test | today |",
            "|---|---|---|---|---|---|",
        ]
        for inp, what, outcome, test in items:
            n += 1
            st, every_case = find(test)
            label = outcome
            if outcome == N and st == "passes":
                label = A if "accepted" in what else R
            counter[label] += 1
            gcount[g] += 1
            shown = shown_as(test, every_case)
            bar = chr(92) + "|"
            inp_s, what_s = inp.replace("|", bar), what.replace("|", bar)
            out.append(f"| {n} | {inp_s} | {what_s} | {label} | `{shown}` | {st} |")
        out.append("")
    out += ["## Counts", "", f"{n} rows.", "", "| outcome | rows |", "|---|---|"]
    for k, v in counter.most_common():
        out.append(f"| {k} | {v} |")
    out += ["", "| group | rows |", "|---|---|"]
    for k, v in gcount.items():
        out.append(f"| {k} | {v} |")
    fails = [r for r in rows if find(r[4])[0] == "fails"]
    out += ["", f"Rows whose test fails today: {len(fails)} (listed as 'fails' above)."]
    return "\n".join(out)


def _parts(test):
    path, _, case = test.partition("::")
    name, _, param = case.partition("[")
    return ROOT / "tests" / path, name, param.rstrip("]").rstrip("-")


def test_catalogue_size_and_groups():
    assert len(rows) >= 60
    groups = [G1, G2, G3, G4, G5, G6, G7, G8, G9, G10]
    assert [g for g in OrderedDict((r[0], 0) for r in rows)] == groups


def test_every_row_names_an_existing_test_case():
    for *_, test in rows:
        path, name, param = _parts(test)
        source = path.read_text(encoding="utf-8")
        assert re.search(rf"^def {name}\(", source, re.M), test
        # pytest writes a non-ASCII id escaped (test_urdf_numbers escapes it once more)
        unescaped = param.encode().decode("unicode_escape").encode().decode("unicode_escape")
        assert param in source or unescaped in source, test


def test_the_run_command_lists_every_file():
    """The command of this module's doc runs every file the rows name, and only those
    (in the order of :func:`run_files`, as the doc's command)."""
    listed = re.findall(r"tests/(test_\w+\.py)", __doc__)
    assert listed[:-1] == run_files()
    assert listed[-1] == Path(__file__).name


def test_the_doc_lists_every_row():
    doc = (ROOT / "docs" / "reliability.md").read_text(encoding="utf-8")
    for *_, test in rows:
        assert f"`{shown_as(test)}`" in doc or f"`{shown_as(test, True)}`" in doc, test
    assert f"{len(rows)} rows." in doc
    assert "\n".join(run_command()) in doc


def test_a_missing_test_leaves_the_doc_alone(tmp_path):
    """A run without some row's test: one line naming it, exit 2, the doc untouched."""
    import subprocess

    run = tmp_path / "run.txt"
    run.write_text(f"PASSED tests/{rows[0][4]}\n")
    doc = tmp_path / "reliability.md"
    doc.write_text("previous\n")
    done = subprocess.run(
        [sys.executable, __file__, str(run), str(doc)], capture_output=True, text=True
    )
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and rows[1][4] in done.stderr, done.stderr
    assert doc.read_text() == "previous\n"


def main(argv):
    """``main([run.txt])`` prints the doc; ``main([run.txt, doc])`` writes it atomically."""
    if len(argv) not in (1, 2):
        print("usage: test_reliability_catalogue.py RUN_TXT [DOC_MD]", file=sys.stderr)
        return 2
    try:
        text = render(argv[0]) + "\n"
    except (MissingTest, OSError) as error:
        print(f"test_reliability_catalogue: {error}", file=sys.stderr)
        return 2
    if len(argv) == 1:
        sys.stdout.write(text)
    else:
        sys.path.insert(0, str(ROOT))
        from wmr_control.core.atomic import atomic_write_text

        atomic_write_text(argv[1], text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
