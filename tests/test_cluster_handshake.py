"""A --scheduler that is not a Dask scheduler is refused in one line, not waited
on for good (probe: an HTTP server's port hung past every timeout)."""

from __future__ import annotations

import socket
import threading

import pytest

pytest.importorskip("distributed")

from wmr_control.cli.montecarlo import _connect  # noqa: E402
from wmr_control.core.atomic import UsageError  # noqa: E402


@pytest.fixture
def silent_port():
    """A TCP port that accepts connections and never speaks Dask's protocol."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    accepted = []
    stop = threading.Event()

    def serve():
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            accepted.append(conn)  # held open, never answered

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield server.getsockname()[1], accepted
    stop.set()
    thread.join()
    for conn in accepted:
        conn.close()
    server.close()


def test_a_port_that_is_not_a_scheduler_is_refused_in_one_line(silent_port):
    port, accepted = silent_port
    refused = r"--scheduler tcp://127\.0\.0\.1:\d+: (no Dask scheduler answered|cannot connect)"
    with pytest.raises(UsageError, match=refused) as err:
        _connect(f"tcp://127.0.0.1:{port}", timeout=1.0)
    assert "\n" not in str(err.value)
    assert accepted  # it did connect: the wait was the handshake's
