"""The documentation tells the truth: every number ``docs/`` quotes from a
command's output is checked against that command, within the rounding the
page uses; the pages render (Sphinx + MyST); the sections the command line
points to exist.

What is checked, by page and table (the fast ones on the compiled loops):

========================================  =========================================
quoted in docs/design.md                  computed by
========================================  =========================================
Reproduction table (3 significant digits)  ``reproduce()`` (= ``wmr-control reproduce``)
effort ratios 0.87x, 0.95x / 15.8x, 12.9x  ``table3_text`` (its effort lines)
OASMC effort ratio to the paper 0.85-1.19  ``table3_text`` (its ratio column)
sensitivity blocks, ``defaults`` rows      ``reproduce()`` (``.4g``, as the command)
gain0 table (every row)                    ``run_scenario(..., gain0=g)`` (``.4g``)
bounds against Table 3 (bound column)      ``reproduce.PHYSICAL_LIMITS`` (the marks)
``tracking=sontag`` rows (opt-in)         ``sensitivity --only tracking=sontag``
PI / PD / OASMC / ASMC table (slow)        ``controller_comparison`` settings
========================================  =========================================
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import pytest

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.loop.scenarios import PAPER_TABLE3

ROOT = Path(__file__).resolve().parents[1]
DESIGN = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
RUN_NAMES = {"Sim I": "sim1", "Sim II": "sim2"}


def section(text: str, title: str) -> str:
    """The text of a Markdown section (from its heading to the next one of any level)."""
    start = text.index(title)
    end = re.search(r"\n#{2,4} ", text[start + len(title) :])
    return text[start : start + len(title) + end.start()] if end else text[start:]


def table_rows(text: str) -> list[list[str]]:
    """The body rows of the first Markdown table in ``text``, as cells."""
    rows, started = [], False
    for line in text.splitlines():
        if line.startswith("|"):
            rows.append(line)
            started = True
        elif started:
            break  # the end of the first table
    return [[c.strip() for c in r.strip().strip("|").split("|")] for r in rows[2:]]


def digits(quoted: str) -> int:
    """Significant digits of a quoted number (``0.0247`` -> 3, ``58.0`` -> 3)."""
    mantissa = quoted.lower().split("e")[0].lstrip("-+").replace(".", "").lstrip("0")
    return max(1, len(mantissa))


#: The solver's own reproducibility: LSODA at rtol 1e-5 gives the Table 3
#: integrals to about 1e-4 relative, so the 4th digit of a quote can move by
#: one when the generated code changes (docs/design.md, "9. Solver and
#: switching times"). A quote agrees when it is the value rounded as shown,
#: or within this relative distance of it.
SOLVER_REL = 2e-4


def rounds_to(value: float, quoted: str, slack: float = SOLVER_REL) -> bool:
    """Whether ``value`` rounded as ``quoted`` is (same significant digits)
    gives it, allowing ``slack`` relative for the solver's reproducibility."""
    n = digits(quoted)
    target = float(quoted)
    if value == 0:
        return target == 0
    scale = 10 ** (math.floor(math.log10(abs(value))) - n + 1)
    return abs(value - target) <= 0.5 * scale * (1 + 1e-9) + slack * abs(value)


def same_quote(value: float, quoted: str) -> bool:
    """``f"{value:.4g}"`` as the command prints it, within the solver's slack."""
    return f"{value:.4g}" == quoted or rounds_to(value, quoted)


@pytest.fixture
def reproduced(paper_reproduction):
    """``reproduce()``: the session's (tests/conftest.py), computed once."""
    return paper_reproduction


def test_rounds_to():
    assert rounds_to(0.11987, "0.120") and rounds_to(2.396, "2.40") and rounds_to(58.04, "58.0")
    assert not rounds_to(0.1189, "0.120") and not rounds_to(62.47, "62.36")
    assert same_quote(0.049786, "0.04978") and not same_quote(0.04990, "0.04978")


def test_reproduction_table_is_reproduce(reproduced):
    rows = table_rows(section(DESIGN, "## Reproduction: what matches and what does not"))
    assert len(rows) == len(METRIC_NAMES)
    runs = [("sim1", "oasmc"), ("sim1", "asmc"), ("sim2", "oasmc"), ("sim2", "asmc")]
    for key, row in zip(METRIC_NAMES, rows):
        for (scenario, controller), cell in zip(runs, row[1:]):
            ours, paper = re.fullmatch(r"(\S+) \((\S+)\)", cell).groups()
            value = reproduced[scenario][controller][key]
            assert rounds_to(value, ours), (key, scenario, controller, value, ours)
            assert float(paper) == PAPER_TABLE3[scenario][controller][key]


def test_quoted_ratios_are_the_commands(reproduced):
    from wmr_control.studies.reproduce import table3_text

    text = table3_text(reproduced)
    printed = dict(re.findall(r"(sim\d): control effort ASMC / OASMC = (\S+)", text))
    papers = dict(re.findall(r"(sim\d): control effort .*\(paper: (\S+)\)", text))
    match = section(DESIGN, "## Reproduction: what matches and what does not")
    assert f"({papers['sim1']}× and {papers['sim2']}×)" in match
    ours = re.search(r"needs the same effort as the\s+OASMC\s+\((\S+)× and (\S+)×\)", match)
    assert ours, "the effort ratios of the ASMC are no longer quoted"
    for quoted, scenario in zip(ours.groups(), ("sim1", "sim2")):
        effort = {
            c: reproduced[scenario][c]["int_tauR_sq"] + reproduced[scenario][c]["int_tauL_sq"]
            for c in ("oasmc", "asmc")
        }
        ratio = effort["asmc"] / effort["oasmc"]
        assert rounds_to(ratio, printed[scenario]), (scenario, ratio, printed)
        assert rounds_to(ratio, quoted), (scenario, ratio, quoted)
    # "the OASMC's control effort (ratio to the paper 0.85-1.19 ...)"
    low, high = re.search(r"ratio to the paper (\S+)–(\S+)", match).groups()
    ratios = [
        reproduced[s]["oasmc"][k] / PAPER_TABLE3[s]["oasmc"][k]
        for s in ("sim1", "sim2")
        for k in ("int_tauR_sq", "int_tauL_sq")
    ]
    assert rounds_to(min(ratios), low) and rounds_to(max(ratios), high), ratios


def _sensitivity_rows(block: str) -> dict:
    out = {}
    for line in block.splitlines():
        m = re.match(r"(\S.*?)\s{2,}(\S.*?)\s{2,}(sim\d (?:oasmc|asmc))\s+(.*)$", line)
        if m and not line.startswith("variant"):
            values = [float(v) for v in re.findall(r"(\S+?)(?: \([-+]\d+%\))?(?:\s+|$)", m[4])]
            out.setdefault(m[1].strip(), {})[m[3]] = values
    return out


def test_sensitivity_defaults_rows_are_the_commands(reproduced):
    blocks = re.findall(r"```\nvariant.*?```", DESIGN, flags=re.S)
    assert len(blocks) >= 2
    for block in blocks:
        rows = _sensitivity_rows(block)["defaults"]
        for run, values in rows.items():
            scenario, controller = run.split()
            for key, quoted in zip(METRIC_NAMES, values):
                value = reproduced[scenario][controller][key]
                assert same_quote(value, f"{quoted:.4g}"), (run, key, value, quoted)


def test_gain0_table_is_run_scenario():
    from wmr_control.loop.simulate import run_scenario

    rows = table_rows(section(DESIGN, "### The initial adaptive gains in the light of the bound"))
    assert len(rows) == 20
    wrong = []
    for row in rows:
        gain0 = float(row[0])
        scenario, controller = row[1].split()
        res = run_scenario(scenario, controller, gain0=gain0, compiled=True)
        for key, cell in zip(METRIC_NAMES, row[2:]):
            quoted = cell.split(" (")[0]
            if not same_quote(res.metrics[key], quoted):
                wrong.append((row[0], row[1], key, quoted, f"{res.metrics[key]:.4g}"))
    assert not wrong, wrong


def test_bounds_are_the_limits_reproduce_marks():
    from wmr_control.studies.reproduce import PHYSICAL_LIMITS

    rows = table_rows(section(DESIGN, "### The bounds against Table 3"))
    keys = {"∫q1²": "int_q1_sq", "∫q2²": "int_q2_sq", "∫q3²": "int_q3_sq"}
    seen = set()
    for row in rows:
        run, entry = re.match(r"(Sim I+) (∫q\d²)", row[0]).groups()
        bound = float(row[1].split(" (")[0])
        key = (RUN_NAMES[run], keys[entry])
        assert PHYSICAL_LIMITS[key] == bound, key
        seen.add(key)
    assert seen == set(PHYSICAL_LIMITS)


def test_the_sections_reproduce_points_to_exist():
    from wmr_control.studies.reproduce import DESIGN_SECTIONS

    headings = {h.strip() for h in re.findall(r"^#{2,4} (.+)$", DESIGN, flags=re.M)}
    for where in DESIGN_SECTIONS.values():
        for title in re.findall(r'"([^"]+)"', where):
            assert any(h == title or h.startswith(f"{title} (") for h in headings), (
                f"design.md has no section {title!r}"
            )


def test_design_comparison_section_has_its_figure():
    text = section(DESIGN, "## Is the OASMC a good controller?")
    figure = re.search(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    assert figure and (ROOT / "docs" / figure.group(1)).is_file()


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("WMR_CHECK_SONTAG") != "1",
    reason="1-2 min on a cold cache (compiles two loops): WMR_CHECK_SONTAG=1 runs it",
)
def test_sontag_rows_are_the_commands(capsys):
    """The ``tracking=sontag`` rows of design.md against ``wmr-control
    sensitivity --only tracking=sontag`` (fixed RK4 at SONTAG_STEP: minutes),
    within the 0.5 % design.md states for this switching law."""
    from wmr_control.cli.main import main

    assert main(["sensitivity", "--only", "tracking=sontag", "--controller", "oasmc"]) == 0
    printed = _sensitivity_rows(capsys.readouterr().out)["tracking=sontag"]
    quoted = _sensitivity_rows(section(DESIGN, "### Fixed RK4 step of the switching rows"))
    assert set(quoted["tracking=sontag"]) == {"sim1 oasmc", "sim2 oasmc"}
    for run, values in quoted["tracking=sontag"].items():
        assert values == pytest.approx(printed[run], rel=5e-3), run
    converged = re.search(
        r"prints them\s+today: Simulation I ([^;]+); Simulation\s+II ([^—]+)—", DESIGN
    )
    assert converged, "design.md no longer quotes the converged values"
    for run, text in zip(("sim1 oasmc", "sim2 oasmc"), converged.groups()):
        numbers = [float(v) for v in NUMBER.findall(text)]
        assert len(numbers) == 5 and numbers == pytest.approx(printed[run], rel=5e-3), run


@pytest.mark.slow
def test_baseline_table_is_measured():
    """The PI / PD rows of "Is the OASMC a good controller?" against the
    blocks run now (the OASMC / ASMC rows are the reproduction's)."""
    from wmr_control.studies.sensitivity import (
        BASELINE_GAINS,
        baseline_run,
        pd_wheel_speeds,
        pi_wheel_speeds,
    )

    rows = table_rows(section(DESIGN, "## Is the OASMC a good controller?"))
    makers = {"PI": pi_wheel_speeds, "PD": pd_wheel_speeds}
    checked = 0
    for row in rows:
        m = re.match(r"(Sim I+) (PI|PD) \((.*)\)", row[0])
        if not m:
            continue
        gains = dict(g.split() for g in m[3].split(", "))
        gains = {k: float(v) for k, v in gains.items()}
        assert gains == BASELINE_GAINS[m[2].lower()]
        res = baseline_run(RUN_NAMES[m[1]], makers[m[2]](**gains))
        for key, cell in zip(METRIC_NAMES, row[1:6]):
            assert same_quote(res.metrics[key], cell), (row[0], key, res.metrics[key])
        peak = max(abs(res["tau_R"]).max(), abs(res["tau_L"]).max())
        assert f"{peak:.2f}" == row[6], (row[0], peak)
        checked += 1
    assert checked == 4


@pytest.mark.slow
def test_sphinx_renders_the_markdown_pages(tmp_path):
    """The docs build with warnings as errors (``-W``, as CI did in a step of
    its own: this test is that step now)."""
    from sphinx.cmd.build import build_main

    out = tmp_path / "html"
    assert build_main(["-W", "-q", "-b", "html", str(ROOT / "docs"), str(out)]) == 0
    design = (out / "design.html").read_text(encoding="utf-8")
    assert "<table" in design and "Is the OASMC a good controller?" in design
    assert "```" not in design  # rendered, not copied
    for page in (ROOT / "docs").glob("*.md"):
        assert (out / f"{page.stem}.html").is_file(), page.name


def _percent_changes(variant: str) -> list[float]:
    """Every change in % of a variant's rows in design.md's sensitivity table
    (the command's output, pasted)."""
    block = re.findall(r"```\nvariant.*?```", DESIGN, flags=re.S)[0]
    lines = [line for line in block.splitlines() if line.startswith(variant + " ")]
    assert lines, variant
    return [float(v) for line in lines for v in re.findall(r"\(([-+]\d+)%\)", line)]


def test_prose_numbers_are_the_tables_and_the_commands(reproduced):
    """Numbers quoted in the prose: against ``reproduce`` or the sensitivity
    table (itself the command's output; the opt-in test below reruns it)."""
    text = " ".join(DESIGN.split())
    m = re.search(
        r"\(Simulation I: (\S+)/(\S+) against \S+; Simulation II: (\S+)/(\S+) against", text
    )
    assert m, "the friction section no longer quotes the OASMC's torque integrals"
    values = [reproduced[s]["oasmc"][k] for s in ("sim1", "sim2") for k in METRIC_NAMES[3:]]
    for quoted, value in zip(m.groups(), values):
        assert rounds_to(value, quoted), (quoted, value)
    for variant, pattern in (
        ("a=h^-1", r"changes Table 3 by at most (\d+) % \(row `a=h\^-1`"),
        ("kinematic sat linear", r"row `kinematic sat linear`: Table 3 moves by at most (\d+) %"),
    ):
        quoted = re.search(pattern, text)
        assert quoted, pattern
        assert int(quoted.group(1)) == max(abs(c) for c in _percent_changes(variant)), variant
    m = re.search(r"with `gain0 = 5` the OASMC's ∫q1² falls by (\d+) % in Simulation I", text)
    gain5 = re.search(r"gain0=5 .*?sim1 oasmc\s+\S+ \(([-+]\d+)%\)", DESIGN)
    assert m and gain5 and -int(m.group(1)) == int(gain5.group(1))


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("WMR_CHECK_SENSITIVITY") != "1",
    reason="the whole sensitivity command, 6 min: WMR_CHECK_SENSITIVITY=1 runs it",
)
def test_sensitivity_table_is_the_commands(capsys):
    from wmr_control.cli.main import main

    assert main(["sensitivity"]) == 0
    printed = _sensitivity_rows(capsys.readouterr().out)
    block = re.findall(r"```\nvariant.*?```", DESIGN, flags=re.S)[0]
    wrong = []
    for variant, runs in _sensitivity_rows(block).items():
        for run, values in runs.items():
            slack = 5e-3 if variant == "tracking=sontag" else SOLVER_REL
            for key, q, v in zip(METRIC_NAMES, values, printed[variant][run]):
                if not rounds_to(v, f"{q:.4g}", slack):
                    wrong.append((variant, run, key, q, v))
    assert not wrong, wrong
