"""Progress of long work: bars with tqdm (count, rate and ETA) and named steps.

Nothing the project does should be silent for more than about two seconds:

- :class:`ProgressBar` counts runs (or frames, starts, grids):
  ``bar.update(label)`` after each, usable as a context manager. On a
  terminal it is tqdm's text bar on stderr; in a notebook tqdm's notebook bar
  (``tqdm.auto``); elsewhere (stderr redirected to a log) nothing.
- :func:`step` says what a long step does *before* it does it, on stderr as
  a plain line (so a terminal and a log file alike show it), and how long it
  took when it ends: ``with step("compiling the Simulation I loop to machine
  code (once per machine, about 15 s)"): ...``. With ``after=`` the line is
  printed only if the step is still running then (for work that is usually
  quick, such as loading compiled code that may have to be compiled first).
- :func:`note` prints one such line (a start of a multi-start, a grid).

Every line goes to the ``wmr_control`` logger too.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time
from collections.abc import Iterator

from tqdm.auto import tqdm

__all__ = ["ProgressBar", "in_notebook", "note", "step"]

LOG = logging.getLogger("wmr_control")
#: Serialises lines written from a timer thread and the main thread.
_LOCK = threading.Lock()


def in_notebook() -> bool:
    """Whether this runs in a Jupyter kernel (where tqdm draws a notebook bar)."""
    shell = sys.modules.get("IPython")
    if shell is None or "ipykernel" not in sys.modules:
        return False
    try:
        ip = shell.get_ipython()
    except AttributeError:  # pragma: no cover - an unusual IPython
        return False
    return ip is not None and "IPKernelApp" in getattr(ip, "config", {})


def _write(line: str, stream) -> None:
    stream = sys.stderr if stream is None else stream
    with _LOCK:
        # tqdm.write keeps an open bar intact (it clears and redraws it).
        tqdm.write(line, file=stream)
        with contextlib.suppress(AttributeError, ValueError):
            stream.flush()
    LOG.info(line)


def note(message: str, *, stream=None, prefix: str = "wmr-control") -> None:
    """Print ``prefix: message`` on stderr (and log it), above any open bar.

    Parameters
    ----------
    message : str
        One line (``"bound: grid n = 80, start 2 of 4"``).
    stream : file, optional
        Default stderr.
    prefix : str, optional
        In front of the message; ``""`` for none.

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> note("grid n = 80, start 2 of 4", stream=out, prefix="wmr-control bound")
    >>> out.getvalue()
    'wmr-control bound: grid n = 80, start 2 of 4\\n'
    """
    _write(f"{prefix}: {message}" if prefix else str(message), stream)


@contextlib.contextmanager
def step(
    message: str,
    *,
    stream=None,
    after: float | None = None,
    prefix: str = "wmr-control",
    done: bool = True,
) -> Iterator[None]:
    """Say what a long step does, then how long it took.

    Parameters
    ----------
    message : str
        What the step does, with what the user should know about it:
        ``"compiling the Simulation I loop to machine code (once per
        machine, about 15 s)"``.
    stream : file, optional
        Default stderr (a plain line: a terminal and a log show the same).
    after : float, optional
        Print the message only if the step is still running after this many
        seconds (from a timer thread); by default at once.
    prefix : str, optional
        In front of every line.
    done : bool, optional
        When the message was printed, end with ``"... done in 14.2 s"``.

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> with step("compiling the loop (once per machine)", stream=out):
    ...     pass
    >>> print(out.getvalue().replace("0.0 s", "T"), end="")
    wmr-control: compiling the loop (once per machine) ...
    wmr-control: compiling the loop (once per machine): done in T
    >>> out = io.StringIO()
    >>> with step("usually quick", stream=out, after=5.0):
    ...     pass
    >>> out.getvalue()
    ''
    """
    start = time.perf_counter()
    said = threading.Event()
    head = f"{prefix}: " if prefix else ""

    def say() -> None:
        said.set()
        _write(f"{head}{message} ...", stream)

    timer = None
    if after is None or after <= 0:
        say()
    else:
        timer = threading.Timer(after, say)
        timer.daemon = True
        timer.start()
    try:
        yield
    finally:
        if timer is not None:
            timer.cancel()
            timer.join()
        if said.is_set() and done:
            _write(f"{head}{message}: done in {time.perf_counter() - start:.1f} s", stream)


class ProgressBar:
    """``reproduce:  50%|#####     | 2/4 [00:03<00:03, 1.6s/run] sim1 asmc``.

    Parameters
    ----------
    total : int
        Number of steps.
    stream : file, optional
        Default stderr.
    desc : str, optional
        Label in front of the bar.
    disable : bool, optional
        Default: shown on a terminal and in a notebook (tqdm's notebook
        bar), not when stderr goes to a file.
    unit : str, optional
        What is counted (``"run"``, ``"frame"``).
    log_lines : bool, optional
        When the bar is not shown because stderr is not a terminal (a log
        file), write one plain line per update instead
        (``reproduce: 2/4 sim1 asmc``), so that a log is never silent either.
    """

    def __init__(
        self,
        total: int,
        stream=None,
        desc: str = "",
        disable: bool | None = None,
        unit: str = "run",
        log_lines: bool = False,
    ):
        notebook = in_notebook() and stream is None
        stream = sys.stderr if stream is None else stream
        if disable is None:
            disable = not (notebook or getattr(stream, "isatty", lambda: False)())
        self.total = max(1, int(total))
        self.done = 0
        self.desc = desc
        self._lines = stream if (disable and log_lines) else None
        kwargs = {} if notebook else {"file": stream}
        self._bar = tqdm(total=self.total, desc=desc or None, unit=unit, disable=disable, **kwargs)

    def update(self, label: str = "", step: int = 1) -> None:
        """Advance by ``step`` and show ``label`` (the run just finished)."""
        self.done = min(self.total, self.done + step)
        if label:
            self._bar.set_postfix_str(str(label)[:50], refresh=False)
        self._bar.update(step)
        if self._lines is not None:
            head = f"{self.desc}: " if self.desc else ""
            _write(f"{head}{self.done}/{self.total} {label}".rstrip(), self._lines)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
