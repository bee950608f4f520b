"""Progress of long batches of runs, with tqdm (count, rate and ETA).

:class:`ProgressBar` keeps the small interface the command line and the
sub-commands use: ``bar.update(label)`` after each run, usable as a context
manager. It writes to stderr, and not at all when stderr is not a terminal
unless ``disable=False`` is given.
"""

from __future__ import annotations

import sys

from tqdm.auto import tqdm

__all__ = ["ProgressBar"]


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
        Default: only on a terminal.
    """

    def __init__(self, total: int, stream=None, desc: str = "", disable: bool | None = None):
        stream = sys.stderr if stream is None else stream
        if disable is None:
            disable = not getattr(stream, "isatty", lambda: False)()
        self.total = max(1, int(total))
        self.done = 0
        self._bar = tqdm(
            total=self.total, file=stream, desc=desc or None, unit="run", disable=disable
        )

    def update(self, label: str = "", step: int = 1) -> None:
        """Advance by ``step`` and show ``label`` (the run just finished)."""
        self.done = min(self.total, self.done + step)
        if label:
            self._bar.set_postfix_str(str(label)[:50], refresh=False)
        self._bar.update(step)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
