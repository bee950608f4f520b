"""Worker processes die with their parent; SIGTERM cleans up as Ctrl-C does.

Each test waits for an event (a file appears, a process is gone) with a
generous deadline: the deadline only turns a hang into a failure, it is not
what is measured.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from wmr_control.core.atomic import LOCK, STAGE_PREFIX
from wmr_control.core.processes import Terminated, terminate_as_interrupt, worker_pool

DEADLINE = 120.0  # s: the most any wait below may take on a loaded machine


def _wait_for(condition, what: str) -> None:
    end = time.monotonic() + DEADLINE
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"waited {DEADLINE:g} s for {what}")
        time.sleep(0.05)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by its new parent) is gone
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _pid(_) -> int:
    return os.getpid()


def test_a_pool_works_and_its_workers_ignore_ctrl_c():
    with worker_pool(2) as pool:
        pids = set(pool.map(_pid, range(8)))
        assert pids and os.getpid() not in pids
        for pid in pids:  # Ctrl-C reaches the whole process group: the parent decides
            os.kill(pid, signal.SIGINT)
        assert sorted(pool.map(abs, [-3, 1, -2])) == [1, 2, 3]


def test_the_workers_of_a_killed_parent_exit(tmp_path):
    script = textwrap.dedent(
        """
        import os, sys, time
        from wmr_control.core.processes import worker_pool

        def pid(_):
            return os.getpid()

        if __name__ == "__main__":
            pool = worker_pool(2)
            pids = sorted(set(pool.map(pid, range(6))))
            print(" ".join(map(str, pids)), file=sys.stderr, flush=True)
            time.sleep(600)  # until killed
        """
    )
    path = tmp_path / "parent.py"
    path.write_text(script)
    parent = subprocess.Popen(
        [sys.executable, str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        workers = [int(p) for p in parent.stderr.readline().split()]  # the pool has started
        assert workers and all(_alive(p) for p in workers)
        exits = [os.pidfd_open(p) for p in workers]  # readable once that process has exited
        parent.kill()  # SIGKILL: no handler of the parent runs
        parent.wait()
        pending = list(exits)
        while pending:  # an event per worker; DEADLINE only turns a hang into a failure
            ready, _, _ = select.select(pending, [], [], DEADLINE)
            assert ready, f"the orphaned workers {workers} did not exit within {DEADLINE:g} s"
            pending = [fd for fd in pending if fd not in ready]
        for fd in exits:
            os.close(fd)
        # and they held the parent's stdout: a reader reaches its end
        assert parent.stdout.read() == b""
    finally:
        parent.kill()


def test_sigterm_raises_terminated_in_the_main_thread():
    previous = signal.getsignal(signal.SIGTERM)
    try:
        terminate_as_interrupt()
        with pytest.raises(Terminated, match="SIGTERM"):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler runs at the next bytecode
        assert issubclass(Terminated, KeyboardInterrupt)
    finally:
        signal.signal(signal.SIGTERM, previous)


@pytest.mark.slow
def test_sigterm_during_montecarlo_removes_the_lock_and_the_stage(tmp_path):
    out = tmp_path / "mc"
    cmd = [sys.executable, "-m", "wmr_control.cli.main", "montecarlo", "--samples", "100000"]
    proc = subprocess.Popen(
        [*cmd, "--out", str(out), "--format", "csv"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for(lambda: any(out.glob(STAGE_PREFIX + "*")), "montecarlo to take its folder")
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=DEADLINE)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1].endswith("terminated")
    assert not (out / LOCK).exists()
    assert not list(out.glob(STAGE_PREFIX + "*"))


@pytest.mark.parametrize(
    ("sample_time", "t_final", "run"),
    [(1e6, 1e6, {}), (0.005, 1.0, {"max_step": 1e-12})],
    ids=["a-million-seconds", "a-tiny-step"],
)
def test_a_sampled_run_too_long_to_do_is_refused_before_it_starts(sample_time, t_final, run):
    """Probe: 10^9 plant steps ran for more than 240 s, ignoring SIGALRM."""
    from wmr_control.loop.closed_loop import closed_loop

    loop = closed_loop("sim1", sample_time=sample_time, fused=False)
    with pytest.raises(ValueError, match=r"RK4 needs \d+ right-hand-side calls, more than"):
        loop.simulate(t_final, compiled=False, **run)


def test_the_default_budget_is_bounded_whatever_the_horizon():
    from wmr_control.loop.budget import (
        MAX_DEFAULT_RHS_BUDGET,
        MIN_RHS_BUDGET,
        check_budget,
        default_budget,
    )

    assert default_budget(1.0) == MIN_RHS_BUDGET
    assert default_budget(20.0) == 1_000_000
    assert default_budget(1e6) == default_budget(1e300) == MAX_DEFAULT_RHS_BUDGET
    assert check_budget(None, 20.0, "rk4", 1e-3) == 1_000_000
    assert check_budget(5 * 10**9, 1e6, "rk4", 1e-3) == 5 * 10**9  # asked for: allowed
    for bad in (0, -5, 2.5, True, "100"):
        with pytest.raises(ValueError, match=r"max_rhs_calls = .* must be a positive int"):
            check_budget(bad, 1.0)
