"""The README's parameter table is the one generated from the blocks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wmr_control.blocks.actuator import actuator_saturation
from wmr_control.blocks.asmc import wmr_asmc
from wmr_control.blocks.composite import wmr_oasmc
from wmr_control.blocks.kinematic import kinematic_controller
from wmr_control.blocks.plant import wmr_plant
from wmr_control.loop.closed_loop import closed_loop
from wmr_control.output import doc_tables

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_table_is_the_generated_one():
    ours = doc_tables.readme_table(README.read_text(encoding="utf-8"))
    expected = doc_tables.parameter_table_markdown()
    assert ours == expected, (
        "README.md's parameter table differs from the code: run "
        "`python -m wmr_control.output.doc_tables README.md`"
    )


def test_table_covers_every_parameter_of_the_closed_loops():
    keys = [row[0] for row in doc_tables.parameter_rows()]
    assert len(keys) == len(set(keys))
    loops = set(closed_loop("sim1", controller="oasmc").params)
    loops |= set(closed_loop("sim1", controller="asmc").params)
    assert set(keys) == loops


def test_table_defaults_are_the_blocks_defaults():
    blocks = {}
    for block in (wmr_plant(), kinematic_controller(), wmr_oasmc(), wmr_asmc()):
        blocks.update(block.params)
    blocks.update(actuator_saturation().params)
    for key, default, unit, doc in doc_tables.parameter_rows():
        assert unit and doc, key
        value = blocks[key]
        if isinstance(default, np.ndarray) or isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, default, err_msg=key)
        else:
            assert value == default, key
    # the points the README once had wrong
    rows = {r[0]: r for r in doc_tables.parameter_rows()}
    assert rows["plant_friction_mode"][1] == "wheel_torque"
    assert rows["kin_saturation"][1] == "smooth"


def test_markdown_escapes_pipes_and_formats_values():
    text = doc_tables.parameter_table_markdown(
        [
            ("a_x", 0.001, "m", "|s| > 0"),
            ("a_M", np.eye(2), "-", "matrix"),
            ("a_t", float("inf"), "s", "t"),
        ]
    )
    assert text.splitlines()[2] == "| `a_x` | 0.001 | m | \\|s\\| > 0 |"
    assert "| [[1.0, 0.0], [0.0, 1.0]] |" in text and "| inf |" in text


def test_update_readme_rewrites_only_the_table(tmp_path):
    path = tmp_path / "README.md"
    path.write_text(f"# x\n\n{doc_tables.BEGIN}\n| stale |\n{doc_tables.END}\n\ntail\n")
    assert doc_tables.update_readme(path) is True
    text = path.read_text()
    assert text.startswith("# x\n\n") and text.endswith("\n\ntail\n")
    assert doc_tables.readme_table(text) == doc_tables.parameter_table_markdown()
    assert doc_tables.update_readme(path) is False
    path.write_text("no markers\n")
    with pytest.raises(ValueError, match="no generated parameter table"):
        doc_tables.update_readme(path)
