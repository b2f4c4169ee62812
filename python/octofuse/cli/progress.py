"""A one-line progress report on stderr for long commands."""

from __future__ import annotations

import sys
import time
from typing import Optional


class Progress:
    """A one-line progress report on stderr: frames done, total and frames per second."""

    def __init__(self, total: Optional[int], enabled: bool) -> None:
        self.total, self.enabled, self.start, self.done = total, enabled, time.perf_counter(), 0

    def step(self, label: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        fps = self.done / max(time.perf_counter() - self.start, 1e-9)
        if self.total:
            filled = int(30 * min(self.done / self.total, 1.0))
            bar = f"[{'#' * filled}{'.' * (30 - filled)}] {self.done}/{self.total}"
        else:
            bar = f"frame {self.done}"
        sys.stderr.write(f"\r{label}: {bar}  {fps:6.1f} frames/s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.done:
            sys.stderr.write("\n")
