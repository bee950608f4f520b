"""Clusters that cannot hang (issue 16, item 4): a real multi-process Dask
cluster on loopback (a ``dask scheduler`` process and ``dask worker``
processes without nannies, so a killed worker stays dead)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from wmr_control.studies.montecarlo import ClusterError, monte_carlo

distributed = pytest.importorskip("distributed")

OPTIONS = dict(samples=16, seed=3, t_final=0.5, chunk_size=2)
#: s: a study that stops on its cluster timeout (2-5 s here) has not hung if
#: it ends within this. A guard against a hang, not a timing claim: the
#: claim is the ClusterError naming the timeout. Under load (two CPU-bound
#: processes beside the suite on 2 cores) starting the study alone took 28 s,
#: so a bound near the timeout would race the machine.
HANG_GUARD = 300.0


class LoopbackCluster:
    """A scheduler and ``n`` workers, each its own process, on 127.0.0.1."""

    def __init__(self, folder: Path, n: int) -> None:
        self.folder = folder
        self.file = folder / "scheduler.json"
        self.env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
        self.scheduler = self._spawn(
            "dask_scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(self.file),
        )
        self.address = self._address(deadline=time.monotonic() + 120)
        self.workers = [self.add_worker() for _ in range(n)]

    def _address(self, deadline: float) -> str:
        """The scheduler's address once its file is complete: the file appears
        before it is written in full, so it is read until it parses (the
        deadline only guards against a scheduler that never starts)."""
        while True:
            assert self.scheduler.poll() is None, "the scheduler exited"
            try:
                return json.loads(self.file.read_text())["address"]
            except (FileNotFoundError, json.JSONDecodeError, KeyError):
                assert time.monotonic() < deadline, "the scheduler did not start"
                time.sleep(0.05)

    def _spawn(self, what: str, *args: str) -> subprocess.Popen:
        return subprocess.Popen(
            [sys.executable, "-m", f"distributed.cli.{what}", *args],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )

    def add_worker(self) -> subprocess.Popen:
        return self._spawn(
            "dask_worker",
            "--scheduler-file",
            str(self.file),
            "--no-nanny",
            "--nthreads",
            "1",
            "--host",
            "127.0.0.1",
            "--no-dashboard",
        )

    def client(self, n_workers: int):
        """A client once ``n_workers`` are there and have loaded the compiled
        code (a two-run study on each), so that a short timeout measures
        the cluster, not a cold start."""
        client = distributed.Client(self.address, timeout="30s")
        client.wait_for_workers(n_workers, timeout=120)
        warm = dict(OPTIONS, samples=2 * n_workers, chunk_size=1)
        monte_carlo("sim1", "asmc", client=client, cluster_timeout=120, **warm)
        return client

    def kill(self, proc: subprocess.Popen) -> None:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)

    def close(self) -> None:
        for proc in [*self.workers, self.scheduler]:
            self.kill(proc)


@pytest.fixture(scope="module")
def reference():
    return monte_carlo("sim1", "asmc", **OPTIONS)


@pytest.fixture
def cluster(tmp_path):
    c = LoopbackCluster(tmp_path, 2)
    yield c
    c.close()


@pytest.mark.slow  # processes start, import and load the compiled code: 20-40 s
def test_a_worker_killed_mid_study_gives_the_same_table(cluster, reference, tmp_path):
    killed = []

    def kill_one(k, frame):
        if not killed:
            killed.append(k)
            cluster.kill(cluster.workers[0])

    with cluster.client(2) as client:
        table = monte_carlo(
            "sim1",
            "asmc",
            client=client,
            checkpoint=tmp_path / "chunks",
            cluster_timeout=60,
            on_chunk=kill_one,
            **OPTIONS,
        )
    assert killed and cluster.workers[0].poll() is not None
    pd.testing.assert_frame_equal(table, reference)


@pytest.mark.slow  # 20-40 s
def test_all_workers_killed_stops_within_the_timeout_then_resumes(cluster, reference, tmp_path):
    folder = tmp_path / "chunks"

    def kill_all(k, frame):
        for worker in cluster.workers:
            cluster.kill(worker)

    with cluster.client(2) as client:
        start = time.monotonic()
        with pytest.raises(ClusterError, match=r"no worker is connected for 3 s.*resume"):
            monte_carlo(
                "sim1",
                "asmc",
                client=client,
                checkpoint=folder,
                cluster_timeout=3,
                on_chunk=kill_all,
                **OPTIONS,
            )
        stopped = time.monotonic() - start
    saved = sorted(folder.glob("chunk_*"))
    assert 1 <= len(saved) < 8
    assert stopped < HANG_GUARD
    cluster.workers = [cluster.add_worker()]
    with cluster.client(1) as client:
        resumed = monte_carlo(
            "sim1", "asmc", client=client, checkpoint=folder, cluster_timeout=60, **OPTIONS
        )
    pd.testing.assert_frame_equal(resumed, reference)


@pytest.mark.slow  # 10-30 s
def test_no_worker_at_all_stops_within_the_timeout(tmp_path):
    c = LoopbackCluster(tmp_path, 0)
    try:
        client = distributed.Client(c.address, timeout="30s")
        start = time.monotonic()
        with pytest.raises(ClusterError, match="no worker is connected for 2 s"):
            monte_carlo("sim1", "asmc", client=client, cluster_timeout=2, **OPTIONS)
        assert time.monotonic() - start < HANG_GUARD
        client.close()
    finally:
        c.close()


@pytest.mark.slow  # 10-30 s
def test_a_lost_scheduler_is_one_line(cluster, tmp_path, capsys, monkeypatch):
    import wmr_control.studies.montecarlo as mc
    from wmr_control.cli.main import main

    real = mc.run_study

    def run_and_lose(study, **kwargs):
        return real(study, on_chunk=lambda k, f: cluster.kill(cluster.scheduler), **kwargs)

    monkeypatch.setattr(mc, "run_study", run_and_lose)
    argv = ["montecarlo", "--controller", "asmc", "--samples", "16", "--chunk-size", "2"]
    argv += ["--t-final", "0.5", "--scheduler", cluster.address, "--cluster-timeout", "5"]
    argv += ["--out", str(tmp_path / "out"), "--format", "csv"]
    start = time.monotonic()
    status = main(argv)
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1
    assert len([line for line in err if "wmr-control montecarlo:" in line]) == 1, err
    assert any("resume" in line for line in err), err
    assert elapsed < HANG_GUARD
    assert not (tmp_path / "out" / "manifest.json").exists()
