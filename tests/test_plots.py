"""The figures: what a reader looks for is on them (events, limits, units, colours)."""

from __future__ import annotations

import math

import matplotlib
import matplotlib.colors as mcolors
import numpy as np
import pytest

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from wmr_control.loop.simulate import run_scenario  # noqa: E402
from wmr_control.output import plots  # noqa: E402


@pytest.fixture(scope="module")
def runs():
    return {c: run_scenario("sim1", c, t_final=9.0, dt=0.05) for c in ("oasmc", "asmc")}


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _vlines(ax) -> set:
    out = set()
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=float)
        if x.size == 2 and x[0] == x[1] and line.get_linestyle() == ":":
            out.add(float(x[0]))
    return out


def _hlines(ax) -> set:
    out = set()
    for line in ax.get_lines():
        y = np.asarray(line.get_ydata(), dtype=float)
        if y.size == 2 and y[0] == y[1] and line.get_linestyle() == "--":
            out.add(float(y[0]))
    return out


def _colours(fig) -> set:
    return {
        mcolors.to_hex(line.get_color())
        for ax in fig.axes
        for line in ax.get_lines()
        if np.asarray(line.get_xdata()).size > 10
    }


BLUE, RED = mcolors.to_hex("tab:blue"), mcolors.to_hex("tab:red")
REF = mcolors.to_hex(plots.REFERENCE_COLOR)


def test_scenario_figures_written_without_touching_the_backend(runs, tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("plots must not choose the backend")

    monkeypatch.setattr(matplotlib, "use", refuse)
    before = len(plt.get_fignums())
    paths = plots.scenario_figures(runs, "sim1", tmp_path / "figs")
    names = [p.name for p in paths]
    assert names == [
        "sim1_fig6_paths_posture_errors.png",
        "sim1_fig7_velocity_errors.png",
        "sim1_fig8_torques.png",
        "sim1_sliding_variables_gains.png",
        "sim1_overview.png",
    ]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    assert len(plt.get_fignums()) == before  # closed after writing
    other = plots.scenario_figures(runs, "mine", tmp_path)
    assert other[0].name == "mine_paths_posture_errors.png"


@pytest.mark.parametrize(
    "make",
    [
        lambda r: plots.paths_errors_figure(r, "sim1", 6),
        lambda r: plots.velocity_errors_figure(r, "sim1", 7),
        lambda r: plots.torques_figure(r, "sim1", 8),
        lambda r: plots.sliding_gains_figure(r, "sim1"),
        lambda r: plots.overview_figure(r),
    ],
    ids=["fig6", "fig7", "fig8", "gains", "overview"],
)
def test_every_figure_has_units_events_colours_and_an_outside_legend(runs, make):
    fig = make(runs)
    assert isinstance(fig, matplotlib.figure.Figure)
    for ax in fig.axes:
        label = ax.get_ylabel()
        assert "(" in label and label.endswith(")"), f"no unit on {label!r}"
        if label != "y (m)":  # a time axis: both events marked
            assert _vlines(ax) == {5.0, 8.0}, label
            assert ax.get_xlim() == pytest.approx((0.0, 9.0))
    # one colour per controller (and the reference), the same in every figure
    assert _colours(fig) <= {BLUE, RED, REF}
    assert {BLUE, RED} <= _colours(fig)
    # one figure legend naming the controllers (then the path's markers),
    # outside the axes; no legend over the data
    assert len(fig.legends) == 1
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert texts[:2] == ["OASMC", "ASMC"]
    if any(ax.get_xlabel() == "x (m)" for ax in fig.axes):
        assert "robot start" in texts and "robot end" in texts and "reference" in texts
    else:
        assert texts == ["OASMC", "ASMC"]
    assert all(ax.get_legend() is None for ax in fig.axes)
    fig.canvas.draw()
    box = fig.legends[0].get_window_extent()
    for ax in fig.axes:  # below every axes
        assert box.y1 <= ax.get_window_extent().y0 + 1e-6


def test_torques_carry_the_limit(runs):
    fig = plots.torques_figure(runs, "sim1", 8)
    full, zoom = fig.axes[0::2], fig.axes[1::2]
    for ax in full:  # the whole range, with the limit
        assert {15.0, -15.0} <= _hlines(ax)
        low, high = ax.get_ylim()
        assert high > 15.0 and low < -15.0
    for ax, sig in zip(zoom, ("tau_R", "tau_L")):  # the torques' own range
        data = np.concatenate([r[sig] for r in runs.values()])
        low, high = ax.get_ylim()
        assert low < data.min() and data.max() < high < 15.0
    limited = {k: run_scenario("sim1", k, t_final=1.0, params={"act_tau_max": 4.0}) for k in runs}
    fig = plots.torques_figure(limited, "sim1", 8)
    assert {4.0, -4.0} <= _hlines(fig.axes[0])
    assert fig.axes[0].get_ylim()[1] >= 4.0


def test_position_and_heading_errors_on_separate_axes(runs):
    fig = plots.paths_errors_figure(runs, "sim1", 6)
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels == ["y (m)", "q1 (m)", "q2 (m)", "q3 (rad)"]
    q3 = fig.axes[3]
    data = [line for line in q3.get_lines() if np.asarray(line.get_xdata()).size > 10]
    np.testing.assert_allclose(data[0].get_ydata(), runs["oasmc"]["q3"])


def test_path_has_outlines_and_start_end_markers(runs):
    fig = plots.path_figure(runs)
    ax = fig.axes[0]
    # sim1's figure-eight is wide: an outline every 4 s (0, 4, 8 s) and at the
    # end (9 s), 4 patches each
    assert len(ax.patches) == 2 * 4 * 4
    markers = {(line.get_marker(), mcolors.to_hex(line.get_markeredgecolor())) for line in ax.lines}
    assert {("o", BLUE), ("s", BLUE), ("o", RED), ("s", RED)} <= markers
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "robot start" in texts and "robot end" in texts
    assert len(plots.path_figure(runs, outline_every=None).axes[0].patches) == 0


def test_small_paths_get_outlines_only_at_the_ends():
    small = {"oasmc": run_scenario("sim2", "oasmc", t_final=4.0, dt=0.05)}
    ax = plots.path_figure(small).axes[0]
    assert len(ax.patches) == 2 * 4


def test_robot_outline_is_to_scale():
    d, r = 0.145, 0.08
    shapes = plots.robot_outline(1.0, 2.0, math.pi / 2, {"d": d, "r": r, "l": 0.065})
    # heading +y: the right wheel is at +x (to the right of the heading), d from O
    right = shapes["wheel_R"].mean(axis=0)
    left = shapes["wheel_L"].mean(axis=0)
    np.testing.assert_allclose(right, [1.0 + d, 2.0], atol=1e-12)
    np.testing.assert_allclose(left, [1.0 - d, 2.0], atol=1e-12)
    length = np.ptp(shapes["wheel_R"][:, 1])
    assert length == pytest.approx(2 * r)
    np.testing.assert_allclose(shapes["G"], [1.0, 2.065])
    assert shapes["heading"][:, 1].max() > shapes["G"][1]  # points ahead


def test_controller_colours_are_stable():
    assert plots.controller_style("oasmc")["color"] == "tab:blue"
    assert plots.controller_style("ASMC")["color"] == "tab:red"
    mine = plots.controller_style("my PD")
    assert mine == plots.controller_style("my PD") and mine["color"] not in ("tab:blue", "tab:red")


def test_signals_figure_units_and_errors(runs):
    fig = plots.signals_figure(runs, ["q3", "tau_L", "mu"])
    assert [ax.get_ylabel() for ax in fig.axes] == ["q3 (rad)", "tau_L (N m)", "mu (-)"]
    assert {15.0, -15.0} <= _hlines(fig.axes[1])
    with pytest.raises(KeyError, match="no signal 'nope'"):
        plots.signals_figure(runs, ["nope"])
    with pytest.raises(ValueError, match="empty"):
        plots.signals_figure(runs, [])


def test_events_follow_the_params(runs):
    assert plots.event_times(runs["oasmc"]) == [(5.0, "mass +25 %"), (8.0, "friction on")]
    quiet = run_scenario(
        "sim1",
        "oasmc",
        t_final=1.0,
        params={"plant_uncertainty_time": math.inf, "plant_friction_time": math.inf},
    )
    assert plots.event_times(quiet) == []


def test_a_figure_is_shown_once_per_notebook_cell(runs, monkeypatch):
    """Jupyter displays a returned figure, then the inline backend every open
    figure: the figures of this module show themselves once per cell."""
    import IPython
    import IPython.display

    class Events:
        def __init__(self):
            self.callbacks = []

        def register(self, name, fn):
            assert name == "pre_run_cell"
            self.callbacks.append(fn)

    class Shell:
        events = Events()

    shell = Shell()
    shown = []
    monkeypatch.setattr(IPython, "get_ipython", lambda: shell)
    monkeypatch.setattr(IPython.display, "display", lambda obj, **kw: shown.append(obj))
    fig = runs["oasmc"].plot()
    fig._ipython_display_()  # the cell's value
    fig._ipython_display_()  # the inline backend at the end of the same cell
    assert len(shown) == 1 and isinstance(shown[0], IPython.display.Image)
    for fn in shell.events.callbacks:  # the next cell
        fn()
    fig._ipython_display_()
    assert len(shown) == 2


def test_effort_tracking_figure():
    rows = [
        {"scenario": s, "controller": c, "setting": {"g": g}, "effort": e, "errors": err}
        for s in ("sim1", "sim2")
        for c, pts in (("oasmc", [(0.8, 115, 0.41), (5, 124, 0.07)]), ("pi", [(0.25, 121, 0.11)]))
        for g, e, err in pts
    ]
    fig = plots.effort_tracking_figure(rows)
    assert len(fig.axes) == 2
    ax = fig.axes[0]
    assert ax.get_yscale() == "log" and "effort" in ax.get_xlabel() and "q1" in ax.get_ylabel()
    assert ax.get_title().startswith("Simulation I")
    lines = [line for line in ax.get_lines() if line.get_label() == "OASMC"]
    assert len(lines) == 1 and list(lines[0].get_xdata()) == [115, 124]
    assert lines[0].get_color() == plots.controller_style("oasmc")["color"]
    assert any(t.get_text() == "g 0.8" for t in ax.texts)  # the table's setting is named
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["OASMC", "PI (wheel speeds)"]
    with pytest.raises(ValueError, match="empty"):
        plots.effort_tracking_figure([])
    plt.close("all")


def test_a_robot_description_is_drawn_from_its_collision_boxes():
    """A run on a URDF robot carries its description: the figures draw its
    track, wheel radius and footprint boxes, not the paper robot's."""
    from pathlib import Path

    from symbolic.urdf import load_urdf
    from wmr_control.loop.simulate import run_scenario

    robot = load_urdf(Path(__file__).parent / "fixtures" / "urdf" / "mast_casters.urdf")
    res = run_scenario("sim1", "asmc", t_final=0.5, robot=robot, compiled=False)
    geom = plots.robot_geometry(res)
    assert geom["d"] == pytest.approx(robot.half_track)
    assert len(geom["footprint"]) == len([b for b in robot.footprint if len(b.outline()) >= 3])
    shapes = plots.robot_outline(0.0, 0.0, 0.0, geom)
    assert np.allclose(shapes["body"], geom["footprint"][0])
    assert geom != plots.robot_geometry(None)
