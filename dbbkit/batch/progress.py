"""Progress on stderr: a bar on a terminal, plain lines otherwise.

On an interactive terminal one line is redrawn in place (at most ten times a
second): ``[#####-----] 12/52 files  3.4 files/s  ETA 0:12  current/file.mcap``.
When stderr is not a terminal (CI logs, pipes) each finished file prints one
plain line, ``batch: 12/52 circles/r50.mcap ok (3.4 files/s, ETA 12 s)``, so a
log file stays readable.
"""
from __future__ import annotations

import sys
import time
from typing import TextIO


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    """Files done, rate and ETA for ``total`` files.

    Parameters
    ----------
    total : int
    stream : text stream, default ``sys.stderr``
    enabled : bool, optional
        False prints nothing. None (default) prints.
    interactive : bool, optional
        Draw a bar; default: ``stream.isatty()``.
    label : str
        Prefix of each line.
    """

    WIDTH = 24

    def __init__(self, total: int, *, stream: TextIO | None = None, enabled: bool | None = None,
                 interactive: bool | None = None, label: str = "batch") -> None:
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = True if enabled is None else bool(enabled)
        if interactive is None:
            try:
                interactive = self.stream.isatty()
            except (AttributeError, ValueError):
                interactive = False
        self.interactive = interactive
        self.label = label
        self.done = 0
        self.t0 = time.perf_counter()
        self._last_draw = 0.0

    def rate(self) -> float:
        """Files per second so far.

        Returns
        -------
        float
            Files finished per second of wall time since the start [1/s].
        """
        dt = time.perf_counter() - self.t0
        return self.done / dt if dt > 0 else 0.0

    def eta_s(self) -> float | None:
        """Estimated time to finish at the rate so far.

        Returns
        -------
        float or None
            Seconds left [s]; None before the first file is done.
        """
        r = self.rate()
        return (self.total - self.done) / r if r > 0 else None

    def update(self, name: str, status: str = "ok") -> None:
        """One more file finished: count it and draw the bar or print a line.

        Parameters
        ----------
        name : str
            The file's name, shown on the line.
        status : str
            ``'ok'`` or ``'BAD'``.
        """
        self.done += 1
        if not self.enabled:
            return
        eta = self.eta_s()
        eta_txt = "?" if eta is None else _clock(eta) if self.interactive else f"{eta:.0f} s"
        if self.interactive:
            now = time.perf_counter()
            if self.done < self.total and now - self._last_draw < 0.1:
                return
            self._last_draw = now
            frac = self.done / self.total if self.total else 1.0
            fill = int(round(frac * self.WIDTH))
            bar = "#" * fill + "-" * (self.WIDTH - fill)
            line = (f"{self.label} [{bar}] {self.done}/{self.total} files  {self.rate():.1f} "
                    f"files/s  ETA {eta_txt}  {name}")
            self.stream.write("\r" + line[:120].ljust(120))
        else:
            self.stream.write(f"{self.label}: {self.done}/{self.total} {name} {status} "
                              f"({self.rate():.1f} files/s, ETA {eta_txt})\n")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line (terminal only)."""
        if self.enabled and self.interactive and self.total:
            self.stream.write("\n")
            self.stream.flush()
