"""A dependency-free text progress bar for long batches of runs."""

from __future__ import annotations

import sys
import time

__all__ = ["ProgressBar"]


class ProgressBar:
    """``[#####.....] 12/56  0:14 elapsed  label`` on one line of ``stream``."""

    def __init__(self, total: int, stream=None, width: int = 30) -> None:
        self.total, self.done, self.width = max(1, int(total)), 0, width
        self.stream = sys.stderr if stream is None else stream
        self.start = time.perf_counter()

    def update(self, label: str = "", step: int = 1) -> None:
        self.done = min(self.total, self.done + step)
        filled = int(self.width * self.done / self.total)
        elapsed = time.perf_counter() - self.start
        bar = "#" * filled + "." * (self.width - filled)
        line = f"\r[{bar}] {self.done}/{self.total} {elapsed:5.1f} s  {label[:50]:<50}"
        self.stream.write(line)
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()
