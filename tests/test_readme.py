"""The README's Python code runs as written, and its commands are the CI's."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def quick_start():
    """The README's python blocks run once, in order, in one namespace:
    ``(namespace, printed)``."""
    import matplotlib

    matplotlib.use("Agg")
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert blocks, "README has no python block"
    namespace: dict = {}
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        for code in blocks:
            exec(compile(code, "README.md", "exec"), namespace)
    return namespace, printed.getvalue()


def test_quick_start_runs_as_written(quick_start):
    namespace, printed = quick_start
    assert "int_tauR_sq" in printed
    assert namespace["res"].metrics["int_q1_sq"] > 0


def test_ci_runs_the_readme_test_commands():
    """The README's two test commands (the fast set, then the slow one) are
    what the CI runs (in one process, the fast set first: tests/conftest.py),
    and the README says how long the fast one takes."""
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert 'python -m pip install ".[all,test]"' in README
    assert 'python -m pip install --quiet ".[all,test]"' in ci
    for command in ('python -m pytest -m "not slow"', "python -m pytest -m slow"):
        assert command in README, command
    runs = [line for line in ci.splitlines() if line.startswith("python -m pytest")]
    assert runs == ["python -m pytest -q"], runs  # every test, fast and slow
    # the paragraph just above the fast command's code block
    before = README[: README.index('python -m pytest -m "not slow"')].rsplit("```", 1)[0]
    paragraph = before.strip().rsplit("\n\n", 1)[-1]
    assert re.search(r"about \d+ min", paragraph), f"no duration in: {paragraph!r}"


def test_quick_start_plot_paths_as_documented(quick_start):
    """The README says: resp.plot() raises on the python-control path (the loop
    has no inputs), plot_inputs=False works, and response(resp).plot() draws
    the project's overview."""
    from matplotlib.figure import Figure

    namespace, _ = quick_start
    resp, fig = namespace["resp"], namespace["fig"]
    assert isinstance(fig, Figure) and len(fig.axes) >= 4
    assert "resp.plot() raises ValueError" in README.replace("\n# ", " ")
    with pytest.raises(ValueError, match="no inputs"):
        resp.plot()
    cplt = resp.plot(plot_inputs=False)
    assert cplt.axes.size == resp.noutputs
    wrapped = namespace["response"](resp)
    q1_integral = resp.outputs[resp.output_labels.index("int_q1_sq")][-1]
    assert wrapped.metrics["int_q1_sq"] == float(q1_integral) > 0
    assert float(wrapped["q2"][-1]) == float(resp.outputs[resp.output_labels.index("q2")][-1])


def _section(title: str) -> str:
    start = README.index(f"## {title}")
    end = README.find("\n## ", start + 3)
    return README[start : end if end > 0 else None]


def test_every_notebook_is_listed_in_the_readme():
    listed = set(re.findall(r"^- `(\d\d_[\w]+\.ipynb)`", _section("Notebooks"), flags=re.M))
    present = {p.name for p in (ROOT / "notebooks").glob("*.ipynb")}
    assert present <= listed, f"README's notebook list misses {sorted(present - listed)}"
    assert listed <= present, (
        f"README lists notebooks that do not exist: {sorted(listed - present)}"
    )


def test_readme_extras_are_the_packages_extras():
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    table = set(re.findall(r"^\| `(\w+)` \|", README, flags=re.M))
    assert set(extras) <= table, sorted(set(extras) - table)
    assert {"cluster", "optimal", "notebooks", "parquet", "all", "test"} <= set(extras)
    assert extras["all"] == ["wmr-control[cluster,optimal,notebooks,parquet,physics]"]
    core = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {re.split(r"[<>=\[ ]", d)[0].lower() for d in core}
    # the optional ones are not in the core install
    assert not names & {"dask", "casadi", "pyarrow", "ipywidgets", "distributed", "mujoco"}
    assert "defusedxml" in names
