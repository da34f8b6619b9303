"""Progress on stderr for long work: a redrawn bar on a terminal, plain lines in a log.

The one progress helper of the package, below everything that reports progress (FMU builds,
scenario runs, sweeps, closed-loop campaigns, characteristic plots), so that none of them
imports another only for its bar. Light at import: the standard library only.

On a terminal (``stream.isatty()``) one line is redrawn in place::

    [###########                   ] 12/32 runs, 1 failed  0:30 elapsed, ETA 0:50  wrap/H2_1.0A

In a log file or a pipe every step is a plain line, without the bar's characters (at most one
every ``every`` seconds, and always the last)::

    runs: 32 to do
    [12/32] runs, 1 failed 30.2 s, ETA 0:50  wrap/H2_1.0A
"""

from __future__ import annotations

import shutil
import sys
import time

__all__ = ["Progress", "status"]

BAR_WIDTH = 30  # characters of the terminal bar


def status(message: str, stream=None) -> None:
    """One progress line on stderr (stdout keeps the results)."""
    stream = stream or sys.stderr
    stream.write(message + "\n")
    stream.flush()


def clock(seconds: float) -> str:
    """``75.4`` -> ``"1:15"``, ``3725`` -> ``"1:02:05"``."""
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


class Progress:
    """Progress of ``total`` steps of work on ``stream`` (default stderr).

    Parameters
    ----------
    total : int
        Steps to do (0 is allowed: nothing to show but the header).
    label : str
        What is counted ("runs", "C files compiled", ...).
    stream : file-like, optional
        Where to write; default ``sys.stderr`` (a bar if it is a terminal, lines if not).
    every : float
        [s] In a log, the least time between two lines (the last step is always written);
        0 writes every step. On a terminal every step redraws the bar.
    eta : bool
        Show the estimated time to completion (from the mean time per step so far).
    """

    def __init__(self, total: int, label: str = "runs", stream=None, every: float = 0.0,
                 eta: bool = True):
        self.total, self.done, self.failed, self.label = int(total), 0, 0, label
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every, self.eta = float(every), eta
        self.t0 = self._last = time.monotonic()
        self._shown = 0  # length of the bar line drawn last (to blank what it leaves)
        if self.tty:
            self._draw("")
        else:
            self._write(f"{self.label}: {self.total} to do\n")

    def _write(self, text: str) -> None:
        self.stream.write(text)
        self.stream.flush()

    def _counts(self) -> str:
        fail = f", {self.failed} failed" if self.failed else ""
        return f"{self.done}/{self.total} {self.label}{fail}"

    def _eta(self, elapsed: float) -> str:
        if not self.eta or self.done >= self.total:
            return ""
        if not self.done:
            return ", ETA ?"
        return f", ETA {clock(elapsed / self.done * (self.total - self.done))}"

    def _draw(self, note: str) -> None:
        elapsed = time.monotonic() - self.t0
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(frac * BAR_WIDTH))
        msg = (f"[{bar:<{BAR_WIDTH}}] {self._counts()}  {clock(elapsed)} elapsed"
               f"{self._eta(elapsed)}  {note}").rstrip()
        msg = msg[: max(20, shutil.get_terminal_size().columns - 1)]
        pad = max(0, self._shown - len(msg))  # blank what a longer line left
        self._shown = len(msg)
        self._write("\r" + msg + " " * pad)

    def step(self, note: str = "", ok: bool = True) -> None:
        """One step done (``ok=False``: it failed, and is counted as such); ``note`` says
        which."""
        self.done += 1
        self.failed += 0 if ok else 1
        last = self.done >= self.total
        if self.tty:
            self._draw(note)
            if last:
                self._write("\n")
            return
        now = time.monotonic()
        if last or now - self._last >= self.every:
            elapsed = now - self.t0
            self._write(f"[{self._counts().replace(' ', '] ', 1)} {elapsed:.1f} s"
                        f"{self._eta(elapsed)}  {note}".rstrip() + "\n")
            self._last = now
