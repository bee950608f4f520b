"""Results are python-control responses: ``SimulationResponse`` and ``save_signals``."""

from __future__ import annotations

import os

import control as ct
import matplotlib
import numpy as np
import pandas as pd
import pytest

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.loop.closed_loop import closed_loop
from wmr_control.loop.simulate import run_scenario
from wmr_control.output.response import SignalMap, SimulationResponse, save_signals, signals_frame

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def short_runs():
    """Both controllers on Simulation I over 9 s (past both events)."""
    return {c: run_scenario("sim1", c, t_final=9.0, dt=0.05) for c in ("oasmc", "asmc")}


def small(n: int = 5) -> SimulationResponse:
    t = np.linspace(0.0, 2.0, n)
    signals = {"q1": np.sin(t), "tau_R": 2 * t, "int_q1_sq": t**2, "int_tauR_sq": t**3}
    states = {"wmr_x": t + 1.0, "metrics_int_q1_sq": t**2}
    return SimulationResponse(t, signals, states, {"scenario": "sim1", "controller": "oasmc"})


def test_is_a_python_control_time_response():
    res = small()
    assert isinstance(res, ct.TimeResponseData)
    assert res.output_labels == ["q1", "tau_R", "int_q1_sq", "int_tauR_sq"]
    assert res.state_labels == ["wmr_x", "metrics_int_q1_sq"]
    assert res.outputs.shape == (4, 5) and res.noutputs == 4 and res.nstates == 2
    np.testing.assert_array_equal(res.outputs["tau_R"], 2 * res.time)  # NamedSignal by name
    t, y = res  # python-control's legacy unpacking
    np.testing.assert_array_equal(t, res.time)
    np.testing.assert_array_equal(y[0], np.sin(res.time))


def test_same_constructor_and_attributes_as_the_old_result():
    t = np.linspace(0, 1, 3)
    res = SimulationResponse(t, {"q1": [1.0, 2.0, 3.0]}, {"s": [0.0, 0.5, 1.0]}, {"a": 1}, 7, 0.25)
    assert (res.settings, res.rhs_calls, res.wall_time) == ({"a": 1}, 7, 0.25)
    assert isinstance(res.signals, dict) and list(res.signals) == ["q1"]
    assert isinstance(res.states, dict) and set(res.states) == {"s"}
    np.testing.assert_array_equal(res["q1"], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(res["s"], [0.0, 0.5, 1.0])  # states by name too
    # positional, as simulate() calls it
    again = SimulationResponse(t, {"q1": t}, {}, {}, 3, 1.0)
    assert again.rhs_calls == 3 and again.nstates == 0 and again.states == {}


def test_states_are_a_dict_and_an_array():
    res = small()
    st = res.states
    assert isinstance(st, SignalMap)
    assert st.shape == (2, 5)
    np.testing.assert_array_equal(np.asarray(st)[0], res.time + 1.0)
    np.testing.assert_array_equal(st[0], st["wmr_x"])
    np.testing.assert_array_equal(st[:, -1], [3.0, 4.0])


def test_unknown_name_lists_the_available_ones():
    res = small()
    with pytest.raises(KeyError, match=r"no signal 'q9'.*'int_q1_sq'.*'tau_R'.*wmr_x"):
        res["q9"]
    with pytest.raises(KeyError, match="no signal 'nope'"):
        res.signals["nope"]


def test_metrics_are_the_final_integrals():
    res = small()
    assert res.metrics == {"int_q1_sq": 4.0, "int_tauR_sq": 8.0}


def test_to_pandas_has_every_signal_by_name():
    df = small().to_pandas()
    assert list(df.columns) == [
        "time",
        "q1",
        "tau_R",
        "int_q1_sq",
        "int_tauR_sq",
        "wmr_x",
        "metrics_int_q1_sq",
    ]
    np.testing.assert_array_equal(df["tau_R"], 2 * df["time"])


def test_mismatched_lengths_are_refused():
    with pytest.raises(ValueError):
        SimulationResponse(np.linspace(0, 1, 3), {"q1": [1.0, 2.0]}, {})


def test_simulation_returns_a_response(short_runs):
    res = short_runs["oasmc"]
    assert isinstance(res, SimulationResponse) and isinstance(res, ct.TimeResponseData)
    loop = closed_loop("sim1")
    assert res.output_labels == list(loop.output_labels)
    assert res.state_labels == list(loop.state_labels)
    assert sorted(res.metrics) == sorted(METRIC_NAMES)
    assert res.settings["scenario"] == "sim1" and res.rhs_calls > 0
    df = res.to_pandas()
    assert len(df) == res.time.size and {"q1", "tau_R", "mu", "plant_x"} <= set(df.columns)
    np.testing.assert_array_equal(df["q3"].to_numpy(), res["q3"])
    np.testing.assert_array_equal(res.outputs["q3"], res["q3"])


def test_plot_returns_a_readable_figure(short_runs):
    fig = short_runs["oasmc"].plot()
    assert isinstance(fig, matplotlib.figure.Figure)
    labels = {ax.get_ylabel() for ax in fig.axes}
    assert {"y (m)", "q1, q2 (m)", "q3 (rad)", "tau_R (N m)", "tau_L (N m)"} <= labels
    assert len(fig.axes) == 7  # the path and six time panels, not 46 outputs
    fig = short_runs["asmc"].plot(signals=["K_v", "s_v"])
    assert [ax.get_ylabel() for ax in fig.axes] == ["K_v (m/s²)", "s_v (m/s)"]
    with pytest.raises(KeyError, match="no signal 'mu'"):
        short_runs["asmc"].plot(signals=["mu"])  # the ASMC has no mu
    matplotlib.pyplot.close("all")


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_save_signals_nested_mapping(tmp_path, short_runs, suffix):
    path = tmp_path / f"signals{suffix}"
    out = save_signals({"sim1": short_runs}, path)
    assert out == path and path.exists()
    df = pd.read_parquet(path) if suffix == ".parquet" else pd.read_csv(path)
    assert list(df.columns[:3]) == ["scenario", "controller", "time"]
    n = {c: r.time.size for c, r in short_runs.items()}
    assert df["controller"].value_counts().to_dict() == n
    asmc = df[df["controller"] == "asmc"]
    np.testing.assert_allclose(asmc["tau_R"].to_numpy(), short_runs["asmc"]["tau_R"], rtol=1e-12)
    assert asmc["mu"].isna().all()  # a signal the ASMC does not have
    assert not df[df["controller"] == "oasmc"]["mu"].isna().any()
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left


def test_save_signals_flat_mapping_and_one_response(tmp_path):
    res = small()
    df = signals_frame({"a": res, "b": res})
    assert list(df["run"].unique()) == ["a", "b"] and len(df) == 10
    save_signals(res, tmp_path / "one.csv")
    assert list(pd.read_csv(tmp_path / "one.csv").columns)[0] == "time"


def test_save_signals_refuses_bad_paths_and_inputs(tmp_path):
    res = small()
    with pytest.raises(ValueError, match="unknown format '.txt'"):
        save_signals(res, tmp_path / "x.txt")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        save_signals(res, tmp_path / "missing" / "x.csv")
    with pytest.raises(TypeError, match="not a response"):
        save_signals({"a": 1}, tmp_path / "x.csv")
    with pytest.raises(ValueError, match="empty"):
        save_signals({}, tmp_path / "x.csv")
    assert os.listdir(tmp_path) == []


def test_save_signals_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "s.csv"
    path.write_text("old\n")

    def boom(self, *a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_csv", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        save_signals(small(), path)
    assert path.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["s.csv"]


def test_pickles_and_copies_like_a_response():
    """Runs travel between processes (Monte Carlo) and python-control copies them."""
    import pickle

    res = small()
    back = pickle.loads(pickle.dumps(res))
    assert back.metrics == res.metrics and back.settings == res.settings
    assert back.state_labels == res.state_labels
    np.testing.assert_array_equal(back["q1"], res["q1"])
    copy = res(squeeze=False)
    assert isinstance(copy, SimulationResponse) and copy.metrics == res.metrics
    assert "oasmc" in repr(res) and "5 samples" in repr(res)


def test_from_a_plain_python_control_response():
    """A user's own input_output_response gets the same names, metrics and plots."""
    from wmr_control.loop.closed_loop import initial_state

    loop = closed_loop("sim1")
    x0 = initial_state(loop, [-0.3, -0.1, np.radians(30), 1.0, 0.0])
    resp = ct.input_output_response(
        loop, np.linspace(0, 1, 21), 0, x0, params={"act_tau_max": 12.0}
    )
    res = SimulationResponse.from_response(resp)
    assert res.output_labels == resp.output_labels and res.state_labels == resp.state_labels
    np.testing.assert_array_equal(res["q1"], resp.outputs["q1"])
    assert res.metrics["int_q1_sq"] == pytest.approx(float(resp.outputs["int_q1_sq"][-1]))
    assert res.settings["params"] == {"act_tau_max": 12.0}
    assert SimulationResponse.from_response(res) is res
    from wmr_control.output import plots

    fig = plots.torques_figure(resp)  # plain responses are accepted by the figures
    assert any(abs(line.get_ydata()[0]) == 12.0 for line in fig.axes[0].get_lines()
               if len(line.get_ydata()) == 2)  # fmt: skip
    matplotlib.pyplot.close("all")


def test_response_wraps_input_output_response_so_plot_works():
    from matplotlib.figure import Figure

    import wmr_control
    from wmr_control.loop.closed_loop import initial_state

    loop = closed_loop("sim1", controller="asmc")
    x0 = initial_state(loop, [-0.3, -0.1, np.radians(30), 1.0, 0.0])
    resp = ct.input_output_response(loop, np.linspace(0, 0.5, 51), 0, x0)
    with pytest.raises(ValueError, match="no inputs"):  # python-control's default
        resp.plot()
    res = wmr_control.response(resp)
    assert isinstance(res, SimulationResponse) and res is wmr_control.response(res)
    fig = res.plot()
    assert isinstance(fig, Figure) and len(fig.axes) >= 4
    np.testing.assert_array_equal(res["q1"], resp.outputs[resp.output_labels.index("q1")])
    assert res.metrics["int_q1_sq"] == float(
        resp.outputs[resp.output_labels.index("int_q1_sq")][-1]
    )
    with pytest.raises(TypeError, match="TimeResponseData"):
        wmr_control.response({"q1": [0.0]})


def test_parquet_without_pyarrow_names_the_extra(tmp_path, monkeypatch):
    import sys

    from wmr_control.core.extras import MissingExtra

    t = np.linspace(0, 1, 3)
    res = SimulationResponse(t, {"q1": t}, {})
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # as if not installed
    with pytest.raises(MissingExtra, match=r'pip install "wmr-control\[parquet\]"') as err:
        save_signals(res, tmp_path / "s.parquet")
    assert ".csv" in str(err.value) and "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []
    save_signals(res, tmp_path / "s.csv")  # CSV needs nothing
    assert pd.read_csv(tmp_path / "s.csv")["q1"].tolist() == [0.0, 0.5, 1.0]
