"""Monte Carlo: determinism, resumption, Dask, the command line."""

from __future__ import annotations

import json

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
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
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
