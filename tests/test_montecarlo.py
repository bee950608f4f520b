"""Monte Carlo: determinism, resumption, Dask, the command line."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.cli.main import main
from wmr_control.studies.montecarlo import monte_carlo, summary

OPTIONS = dict(samples=12, seed=7, t_final=2.0)


@pytest.fixture(scope="module")
def table():
    return monte_carlo("sim1", "oasmc", chunk_size=12, **OPTIONS)


def test_table_columns_and_sampled_ranges(table):
    assert list(table["sample"]) == list(range(12))
    for key, default in (("plant_M", 6.64), ("plant_I", 0.06363), ("plant_I_w", 0.0008)):
        assert table[key].between(0.75 * default, 1.25 * default).all()
        assert table[key].nunique() == 12
    assert (table["status"] == "ok").all()
    assert table[list(METRIC_NAMES)].notna().all().all()
    # The metrics respond to the sampled mass (not one value copied 12 times).
    assert table["int_tauR_sq"].nunique() == 12


def test_same_seed_same_table_whatever_the_chunking(table):
    other = monte_carlo("sim1", "oasmc", chunk_size=5, **OPTIONS)
    pd.testing.assert_frame_equal(table, other)
    different = monte_carlo("sim1", "oasmc", chunk_size=5, **{**OPTIONS, "seed": 8})
    assert not different["plant_M"].equals(table["plant_M"])


def test_resume_from_saved_chunks(tmp_path, table, monkeypatch):
    import wmr_control.studies.montecarlo as mc

    real = mc._run_chunk
    calls = []

    def dies_on_third(loop, state, frame, options):
        calls.append(int(frame["sample"].iloc[0]))
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(loop, state, frame, options)

    monkeypatch.setattr(mc, "_run_chunk", dies_on_third)
    with pytest.raises(KeyboardInterrupt):
        monte_carlo("sim1", "oasmc", chunk_size=4, checkpoint=tmp_path, **OPTIONS)
    assert sorted(p.name for p in tmp_path.glob("chunk_*.parquet")) == [
        "chunk_00000.parquet",
        "chunk_00001.parquet",
    ]
    monkeypatch.setattr(mc, "_run_chunk", real)
    calls.clear()
    resumed = monte_carlo("sim1", "oasmc", chunk_size=4, checkpoint=tmp_path, **OPTIONS)
    pd.testing.assert_frame_equal(resumed, table)
    with pytest.raises(ValueError, match="another study"):
        monte_carlo("sim1", "oasmc", chunk_size=4, checkpoint=tmp_path, samples=12, seed=1)


def test_dask_local_cluster_gives_the_same_table(table):
    """The study through a Dask client (chunks submitted, gathered, put in
    order) gives the table run here. Two workers as threads of this process:
    worker processes cost about 100 s of CPU here (each imports the library
    and loads the kernel); the same table from worker processes, one of them
    killed mid-study, is tests/test_cluster.py's (slow set)."""
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        remote = monte_carlo("sim1", "oasmc", chunk_size=3, client=client, **OPTIONS)
    pd.testing.assert_frame_equal(remote, table)


def test_summary_percentiles(table):
    stats = summary(table)
    row = stats[stats["metric"] == "int_tauR_sq"].iloc[0]
    values = table["int_tauR_sq"]
    assert row["p5"] <= row["p50"] <= row["p95"]
    assert row["mean"] == pytest.approx(values.mean())
    assert row["runs"] == 12 and row["failed"] == 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"spread": {"plant_M": 1.5}}, "half-width"),
        ({"distributions": {"plnt_M": ("uniform", 1, 2)}}, "plnt_M"),
        ({"distributions": {"plant_M": ("uniform", 2, 1)}}, "low < high"),
        ({"samples": 0}, "samples"),
    ],
)
def test_bad_input(kwargs, match):
    args = {**OPTIONS, **kwargs}
    with pytest.raises(ValueError, match=match):
        monte_carlo("sim1", "oasmc", **args)


def test_initial_pose_can_be_sampled():
    out = monte_carlo(
        "sim1",
        "asmc",
        samples=4,
        t_final=1.0,
        spread={},
        distributions={"initial_x": ("uniform", -0.5, -0.1)},
    )
    assert out["initial_x"].between(-0.5, -0.1).all() and out["int_q1_sq"].nunique() == 4


def test_command_writes_table_summary_figures_manifest(tmp_path, capsys):
    out = tmp_path / "mc"
    status = main(
        [
            "montecarlo",
            "--controller",
            "oasmc,asmc",
            "--samples",
            "6",
            "--seed",
            "0",
            "--t-final",
            "1",
            "--out",
            str(out),
            "--format",
            "csv",
        ]
    )
    assert status == 0
    table = pd.read_csv(out / "montecarlo.csv")
    assert set(table["controller"]) == {"oasmc", "asmc"} and len(table) == 12
    # Common random numbers: both controllers see the same robots.
    a, b = (table[table["controller"] == c]["plant_M"].to_numpy() for c in ("oasmc", "asmc"))
    assert (a == b).all()
    manifest = json.loads((out / "manifest.json").read_text())
    for name in manifest["files"]:
        assert (out / name).stat().st_size > 0
    assert "p95" in capsys.readouterr().out


def test_command_usage_errors_before_any_work(tmp_path, capsys):
    missing = tmp_path / "file"
    missing.write_text("x")
    assert main(["montecarlo", "--samples", "5", "--out", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0]
    assert main(["montecarlo", "--controller", "pid", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


# --------------------------------------------------------------------------
# Studies that cannot mix (issue 16, item 3)
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"samples": True}, "samples = True"),
        ({"seed": -1}, "seed = -1"),
        ({"seed": "1"}, "seed = '1'"),
        ({"t_final": math.inf}, "t_final = inf"),
        ({"t_final": "2"}, "t_final = '2'"),
        ({"chunk_size": True}, "chunk_size = True"),
        ({"spread": {"plant_M": True}}, r"spread\['plant_M'\] = True"),
        ({"spread": {"plant_M": "0.1"}}, r"spread\['plant_M'\] = '0.1'"),
        ({"distributions": {"plant_M": ("uniform", "1", 2)}}, r"\[1\] = '1'"),
        ({"distributions": {"plant_M": ("normal", 6.0, False)}}, r"\[2\] = False"),
        ({"distributions": {"plant_M": lambda rng, n: np.full(n, "6")}}, "real numbers"),
        ({"spread": {"initial_psidot": 0.1}}, "default of 'initial_psidot' is 0"),
        ({"spread": {"plant_M": 0.1}, "distributions": {"plant_M": ("uniform", 1, 2)}}, "both"),
    ],
)
def test_bad_settings_are_refused_before_any_run(kwargs, match, monkeypatch):
    import wmr_control.studies.montecarlo as mc

    monkeypatch.setattr(mc, "_run_chunk", _forbidden)
    with pytest.raises(ValueError, match=match):
        monte_carlo("sim1", "oasmc", **{**OPTIONS, **kwargs})


def _forbidden(*args, **kwargs):
    raise AssertionError("a chunk ran before every setting was checked")


def test_every_sample_is_validated_before_the_first_run_and_named(monkeypatch):
    import wmr_control.studies.montecarlo as mc

    def masses(rng, n):
        m = np.full(n, 6.64)
        m[9] = -1.0  # sample 9 is invalid; it would be in the last chunk
        return m

    monkeypatch.setattr(mc, "_run_chunk", _forbidden)
    with pytest.raises(
        ValueError, match=r"sample 9 \(.*plant_M = -1\) is invalid: plant_M = -1.0.*> 0"
    ):
        monte_carlo("sim1", "oasmc", chunk_size=3, distributions={"plant_M": masses}, **OPTIONS)


def _masses(rng, n):  # a module-level function: its name is stable
    return rng.uniform(6.0, 7.0, n)


def test_callables_resume_with_a_stable_name(tmp_path):
    from wmr_control.studies.montecarlo import named

    opts = dict(OPTIONS, samples=4, t_final=0.5, chunk_size=2)
    with pytest.raises(ValueError, match="stable name"):
        monte_carlo(
            "sim1",
            "asmc",
            checkpoint=tmp_path / "a",
            distributions={"plant_M": lambda rng, n: rng.uniform(6, 7, n)},
            **opts,
        )
    for dist, folder in ((_masses, "b"), (named("masses-v1", _masses), "c")):
        first = monte_carlo(
            "sim1", "asmc", checkpoint=tmp_path / folder, distributions={"plant_M": dist}, **opts
        )
        again = monte_carlo(
            "sim1", "asmc", checkpoint=tmp_path / folder, distributions={"plant_M": dist}, **opts
        )
        pd.testing.assert_frame_equal(first, again)


def test_resume_checks_code_version_and_chunks(tmp_path, monkeypatch):
    import wmr_control.engine.cache as cache
    import wmr_control.studies.montecarlo as mc

    opts = dict(OPTIONS, samples=4, t_final=0.5, chunk_size=2)
    first = monte_carlo("sim1", "asmc", checkpoint=tmp_path, **opts)
    stamp = json.loads((tmp_path / "study.json").read_text())
    assert stamp["code"] == cache.code_key() and stamp["seed"] == 7
    # A chunk that does not hold the drawn samples is recomputed.
    chunk = next(tmp_path.glob("chunk_00001.*"))
    frame = mc._read_chunk(tmp_path, 1)
    frame.loc[0, "plant_M"] = 1.0
    frame.loc[0, "int_q1_sq"] = 99.0
    (mc.write_table if hasattr(mc, "write_table") else __import__(
        "wmr_control.core.atomic", fromlist=["write_table"]
    ).write_table)(frame, chunk)  # fmt: skip
    with pytest.warns(UserWarning, match="chunk 1 does not hold the samples"):
        again = monte_carlo("sim1", "asmc", checkpoint=tmp_path, **opts)
    pd.testing.assert_frame_equal(again, first)
    # Another code version: the chunks are computed again, never mixed.
    monkeypatch.setattr(cache, "_KEY", {"key": "another-code-version"})
    monkeypatch.setattr(mc, "_run_chunk", _counting(mc._run_chunk))
    with pytest.warns(UserWarning, match="another code version"):
        third = monte_carlo("sim1", "asmc", checkpoint=tmp_path, **opts)
    assert mc._run_chunk.calls == 2
    pd.testing.assert_frame_equal(third, first)
    # Another setting: refused, naming it.
    with pytest.raises(ValueError, match="another study.*seed: 7 there, 8 here"):
        monte_carlo("sim1", "asmc", checkpoint=tmp_path, **{**opts, "seed": 8})


def _counting(fn):
    def wrapped(*args, **kwargs):
        wrapped.calls += 1
        return fn(*args, **kwargs)

    wrapped.calls = 0
    return wrapped


def _usage(argv, capsys):
    from wmr_control.cli.main import main as cli

    with pytest.raises(SystemExit) as err:
        raise SystemExit(cli(argv))
    assert err.value.code == 2
    out, errtext = capsys.readouterr()
    lines = errtext.strip().splitlines()
    assert len(lines) == 1, errtext
    return lines[0]


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--controller", "oasmc,oasmc"], ["--controller", "oasmc given twice"]),
        (["--seed", "-1"], ["--seed -1", ">= 0"]),
        (["--t-final", "inf"], ["--t-final inf", "finite"]),
        (["--t-final", "nan"], ["--t-final nan"]),
        (["--spread", "nan"], ["--spread nan"]),
        (["--samples", "0"], ["--samples 0"]),
        (["--cluster-timeout", "0"], ["--cluster-timeout 0"]),
        (["--scheduler", "not an address"], ["--scheduler", "tcp://HOST:PORT"]),
        (
            ["--scheduler", "tcp://127.0.0.1:1", "--cluster-timeout", "2"],
            ["--scheduler", "cannot connect"],
        ),
        (["--samples", "x"], ["--samples", "invalid int"]),
        (["--format", "xlsx"], ["--format", "invalid choice"]),
    ],
)
def test_command_usage_errors_are_one_line_exit_2_before_any_run(
    extra, words, tmp_path, capsys, monkeypatch
):
    import wmr_control.studies.montecarlo as mc

    monkeypatch.setattr(mc, "_run_chunk", _forbidden)
    argv = ["montecarlo", "--samples", "4", "--t-final", "0.5", "--out", str(tmp_path / "o")]
    line = _usage([*argv, *extra], capsys)
    for word in words:
        assert word in line, line


def test_command_another_study_in_the_folder_is_one_line(tmp_path, capsys, monkeypatch):
    argv = ["montecarlo", "--controller", "asmc", "--samples", "2", "--t-final", "0.3"]
    argv += ["--out", str(tmp_path), "--format", "csv"]
    from wmr_control.cli.main import main as cli

    assert cli(argv) == 0
    capsys.readouterr()
    import wmr_control.studies.montecarlo as mc

    monkeypatch.setattr(mc, "_run_chunk", _forbidden)
    line = _usage([*argv[:-4], "--seed", "3", "--out", str(tmp_path)], capsys)
    assert "another study" in line and "seed: 0 there, 3 here" in line


def test_command_refuses_a_second_writer_into_out(tmp_path, capsys, monkeypatch):
    import wmr_control.studies.montecarlo as mc
    from wmr_control.core.atomic import ResultFolder

    monkeypatch.setattr(mc, "_run_chunk", _forbidden)
    with ResultFolder(tmp_path):  # another montecarlo (or reproduce) writing there
        line = _usage(["montecarlo", "--samples", "2", "--out", str(tmp_path)], capsys)
    assert "another wmr-control process" in line


def test_command_removes_files_of_a_previous_run(tmp_path, capsys):
    from wmr_control.cli.main import main as cli
    from wmr_control.core.atomic import read_results

    argv = ["montecarlo", "--controller", "asmc", "--samples", "2", "--t-final", "0.3"]
    argv += ["--out", str(tmp_path)]
    assert cli([*argv, "--format", "parquet"]) == 0
    assert (tmp_path / "montecarlo.parquet").exists()
    assert cli([*argv, "--format", "csv"]) == 0
    assert not (tmp_path / "montecarlo.parquet").exists()
    manifest = read_results(tmp_path)
    assert "montecarlo.csv" in manifest["files"] and manifest["versions"]["code"]
    assert manifest["settings"]["runs"] == 2


def test_histograms_share_an_axis_per_metric_with_log_when_ranges_differ():
    from wmr_control.studies.montecarlo import _shared_bins, figures

    rng = np.random.default_rng(0)
    bins, log = _shared_bins({"a": rng.uniform(1, 2, 50), "b": rng.uniform(30, 60, 50)})
    assert log and bins[0] < 1 and bins[-1] > 60
    bins, log = _shared_bins({"a": rng.uniform(1, 2, 50), "b": rng.uniform(1.5, 3, 50)})
    assert not log
    rows = []
    for c, scale in (("oasmc", 1.0), ("asmc", 40.0)):
        for i in range(30):
            r = {"controller": c, "status": "ok", "sample": i}
            r.update({m: scale * (1 + 0.1 * rng.random()) for m in METRIC_NAMES})
            rows.append(r)
    fig = figures(pd.DataFrame(rows))["distributions"]
    ax = np.array(fig.axes).reshape(2, 2)
    for row in range(2):
        assert ax[row, 0].get_xlim() == ax[row, 1].get_xlim()
        assert ax[row, 0].get_xscale() == "log"


def test_a_checkpoint_of_an_earlier_format_or_a_broken_stamp_is_recomputed(tmp_path):
    opts = dict(OPTIONS, samples=2, t_final=0.3, chunk_size=1)
    first = monte_carlo("sim1", "asmc", checkpoint=tmp_path, **opts)
    for stamp in ('{"scenario": "sim1", "seed": 99}', "{not json"):
        (tmp_path / "study.json").write_text(stamp)
        with pytest.warns(UserWarning, match="another code version"):
            again = monte_carlo("sim1", "asmc", checkpoint=tmp_path, **opts)
        pd.testing.assert_frame_equal(again, first)
        assert json.loads((tmp_path / "study.json").read_text())["seed"] == 7
