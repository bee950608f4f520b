"""The ``wmr-control derive`` command."""

from __future__ import annotations

import pytest
import sympy as sm

from wmr_control.cli.main import main

l, d, r, M, I, Iw = sm.symbols("l d r M I I_w")  # noqa: E741 (the paper's names)
#: The paper's eq (44), written here.
I_THETA = sm.diag(M + 2 * Iw / r**2, M * l**2 + I + 2 * Iw * d**2 / r**2)


def test_derive_prints_the_mass_matrix(capsys):
    assert main(["derive"]) == 0
    out = capsys.readouterr().out
    assert "Gibbs-Appell" in out
    assert sm.pretty(I_THETA, use_unicode=False) in out
    for name in ("tau_R", "tau_L", "psidot", "v_O", "F_f", "tau_f"):
        assert name in out
    assert "m_p" not in out and "LaTeX written" not in out


def test_derive_latex_file(tmp_path, capsys):
    path = tmp_path / "eom.tex"
    assert main(["derive", "--latex", str(path)]) == 0
    text = path.read_text(encoding="utf-8")
    assert "\\begin{equation}" in text and "\\end{equation}" in text
    assert text.index("\\begin{equation}") < text.index("\\end{equation}")
    assert sm.latex(I_THETA) in text
    assert str(path) in capsys.readouterr().out


@pytest.mark.parametrize(
    "variant, symbols",
    [
        ("payload", ["m_p", "p_x", "p_y"]),
        ("caster", ["m_c", "c_x"]),
        ("wheel_diametral_inertia", ["I_wd"]),
        ("unequal_wheel_radii", ["r_R", "r_L"]),
        ("payload,caster", ["m_p", "m_c"]),
    ],
)
def test_derive_variant(variant, symbols, capsys):
    assert main(["derive", "--variant", variant]) == 0
    out = capsys.readouterr().out
    mass_block = out.split("I_Theta (mass matrix")[1].split("T (forcing")[0]
    for name in symbols:
        assert name in mass_block


@pytest.mark.parametrize("bad", ["heavy", "payload,wings", "Payload"])
def test_bad_variant_exits_with_an_error(bad, capsys):
    assert main(["derive", "--variant", bad]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert "unknown option" in lines[0] and "payload" in lines[0]
    assert captured.out == ""  # nothing derived


def test_missing_or_unknown_command_exits(capsys):
    for argv in ([], ["simulate-everything"]):
        with pytest.raises(SystemExit) as err:
            main(argv)
        assert err.value.code == 2
    assert "usage" in capsys.readouterr().err


def test_version(capsys):
    with pytest.raises(SystemExit) as err:
        main(["--version"])
    assert err.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("wmr-control ") and out.strip().split()[-1][0].isdigit()
