"""A one-line progress bar on stderr: generation, best fitness, evaluations per second, ETA.

On a terminal the line is redrawn in place; otherwise (logs, pipes) a plain line is written
about every 5% of the run and at the end, so logs stay short.
"""
from __future__ import annotations

import math
import sys
import time


def _fmt_time(s: float) -> str:
    if not math.isfinite(s) or s < 0:
        return "?"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")


class ProgressBar:
    """Progress of generations `start`..`total`; `update` after each finished generation."""

    def __init__(self, total: int, start: int = 0, stream=None, enabled: bool = True,
                 width: int = 24, unit_scale: float = 1e3, unit: str = "mm"):
        self.total = max(int(total), 1)
        self.start = int(start)
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.width = width
        self.scale, self.unit = unit_scale, unit
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self._last_pct = -1
        self._drawn = False

    def line(self, done: int, best: float, evals_per_s: float, failed: int = 0) -> str:
        frac = min(max(done / self.total, 0.0), 1.0)
        full = int(round(frac * self.width))
        bar = "#" * full + "-" * (self.width - full)
        b = f"{best * self.scale:+.4f} {self.unit}" if math.isfinite(best) else "n/a"
        elapsed = time.perf_counter() - self.t0
        rate = (done - self.start) / elapsed if elapsed > 0 else float("nan")
        eta = (self.total - done) / rate if rate and rate > 0 else float("nan")
        fail = f"  failed {failed}" if failed else ""
        return (f"gen {done}/{self.total} [{bar}] best {b}  {evals_per_s:.1f} evals/s{fail}  "
                f"ETA {_fmt_time(eta)}")

    def update(self, done: int, best: float, evals_per_s: float, failed: int = 0) -> None:
        """`done` generations finished; `best` is the best fitness so far (m)."""
        if not self.enabled:
            return
        text = self.line(done, best, evals_per_s, failed)
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
            self._drawn = True
        else:
            pct = int(20 * done / self.total)
            if pct == self._last_pct and done < self.total:
                return
            self._last_pct = pct
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False

    def message(self, text: str) -> None:
        """A line of text that does not break the bar."""
        if not self.enabled:
            return
        if self.tty and self._drawn:
            self.stream.write("\r\x1b[K")
        self.stream.write(text + "\n")
        self.stream.flush()
