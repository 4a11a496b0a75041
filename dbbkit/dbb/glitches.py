"""Recorder glitches in the commanded path: isolated repeated and skipped samples.

Real captures (a recorder task sampling the interpolator's output on a regular
time base) show isolated glitches in the **command**: one sample repeats the
previous position (the path step is zero between two normal steps) and, at once or
some samples later, one sample jumps two steps. The time stamps stay regular and the
feedback is smooth: the recorder took a command sample one period late (or early),
the machine did not stutter. Left in, each glitch makes the path speed read 0 or
twice the feed over the smoothing width, which splits a constant-feed run
(:mod:`dbbkit.dbb.arc`), and the tracking error (command - feedback) jumps by one
path step (48 µm at 2886 mm/min and 1 kHz) at every glitched sample.

Detection (:func:`find_command_glitches`), on the 2-D step vectors ``d_i = p_i -
p_(i-1)`` of the plane's command:

* the reference step ``s_ref`` is the median length of the 8 neighbouring steps
  (4 each side); the neighbourhood is *regular* when at least 6 of them lie within
  10 % of ``s_ref``, ``s_ref`` spans at least 20 counts of the command's resolution
  (its smallest non-zero axis step) and the steps on both sides point the same way
  (cosine > 0.9: no reversal, no corner);
* in a regular neighbourhood a step shorter than 0.1 % of ``s_ref`` is a
  **repeated** sample, and a step of ``2 s_ref`` (within 10 %) along the
  neighbours' direction is a **skipped** sample.

A standstill, a ramp from rest, a reversal, a quantised slow command (steps of 1
and 2 counts) or a command recorded faster than it is updated (every other step
zero) is never regular in this sense, so nothing is flagged on a clean log.

Repair (:func:`repair_command`): sample ``i`` holds the command of the true
sample ``tau_i = i - L_i``, ``L_i`` = repeats minus skips up to ``i``. The repeated
samples are dropped and the command at every integer sample is interpolated
linearly along the remaining ``(tau_i, p_i)`` (a lost sample lies on the chord
between its neighbours: ``s^2 / 8R`` off a circle, 24 nm for a 0.24 mm step on
R 300 mm); a lag still open at the end of the log is extrapolated from the last
two steps. A clean log is returned unchanged (the same object).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbkit.log.model import ServoLog
from dbbkit.metrics import median

NEIGHBOURS = 4
REGULAR_REL = 0.10
REGULAR_MIN = 6
REPEAT_REL = 1e-3
SKIP_REL = 0.10
PARALLEL_COS = 0.9
MIN_COUNTS = 20

__all__ = ["CommandGlitches", "find_command_glitches", "repair_command", "repair_log"]


@dataclass(frozen=True)
class CommandGlitches:
    """Glitched samples of a commanded path (indexes of the log's samples).

    Attributes
    ----------
    repeated : tuple of int
        Samples whose command equals the previous sample's (a zero step inside
        regular motion).
    skipped : tuple of int
        Samples whose command jumped two steps from the previous sample.
    """

    repeated: tuple[int, ...] = ()
    skipped: tuple[int, ...] = ()

    @property
    def count(self) -> int:
        """Number of glitched samples."""
        return len(self.repeated) + len(self.skipped)

    def __bool__(self) -> bool:
        return self.count > 0

    def describe(self, *, limit: int = 20) -> str:
        """The glitches in words, e.g. ``"3 repeated samples (1200, 4803, 7010) and 1 skipped sample (9001)"``.

        Parameters
        ----------
        limit : int
            Most sample indexes listed per kind; more are counted (``... 5 more``).

        Returns
        -------
        str
            Empty when there is no glitch.
        """
        def part(idx: tuple[int, ...], what: str) -> str:
            shown = ", ".join(str(i) for i in idx[:limit])
            more = f", ... {len(idx) - limit} more" if len(idx) > limit else ""
            s = "" if len(idx) == 1 else "s"
            return f"{len(idx)} {what} sample{s} ({shown}{more})"
        bits = [part(self.repeated, "repeated")] if self.repeated else []
        if self.skipped:
            bits.append(part(self.skipped, "skipped"))
        return " and ".join(bits)


def _neighbour_median(x: np.ndarray, k: int, rows: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Per element: median of the ``2k`` neighbours (``k`` each side, self excluded) and
    how many of them lie within ``REGULAR_REL`` of it; NaN/0 where a side is short, and
    outside ``rows`` (element indexes in ``k .. n-k-1``) when given."""
    n = x.size
    med = np.full(n, np.nan)
    close = np.zeros(n, dtype=np.int64)
    if n < 2 * k + 1:
        return med, close
    from numpy.lib.stride_tricks import sliding_window_view
    win = sliding_window_view(x, 2 * k + 1)  # rows centred on k .. n-k-1
    at = np.arange(k, n - k) if rows is None else np.asarray(rows, dtype=np.int64)
    nb = np.delete(win[at - k], k, axis=1)
    m = median(nb, axis=1)
    med[at] = m
    close[at] = np.count_nonzero(np.abs(nb - m[:, None]) <= REGULAR_REL * m[:, None], axis=1)
    return med, close


def _candidate_steps(step: np.ndarray, k: int) -> np.ndarray:
    """Indexes of the steps that can be repeated or skipped whatever their neighbours'
    median is: the median lies between the window's min and max, so a step outside both
    the repeat band (<= REPEAT_REL max) and a widened skip band (1.8 min .. 2.2 max) is no
    glitch. Only these steps need the (costly) median."""
    n = step.size
    if n < 2 * k + 1:
        return np.zeros(0, dtype=np.int64)
    lo, hi = _running(np.minimum, step, 2 * k + 1), _running(np.maximum, step, 2 * k + 1)
    s = step[k:n - k]
    maybe = (s <= REPEAT_REL * hi) | ((s >= 1.8 * lo) & (s <= 2.2 * hi))
    return np.flatnonzero(maybe) + k


def _running(op, x: np.ndarray, width: int) -> np.ndarray:
    """``op`` (``numpy.minimum`` or ``numpy.maximum``) over each window of ``width``
    consecutive elements, ``x.size - width + 1`` of them: the windows' min or max exactly
    (as ``sliding_window_view(x, width).min(axis=1)``), by doubling (windows of 1, 2, 4,
    ... elements combined: about ``2 log2(width)`` passes instead of ``width``)."""
    acc = None   # op over the windows of the bits of ``width`` taken so far
    span = 0
    cur, size = x, 1  # op over windows of ``size`` elements
    w = width
    while True:
        if w & 1:
            if acc is None:
                acc, span = cur, size
            else:
                m = x.size - span - size + 1
                acc = op(acc[:m], cur[span:span + m])
                span += size
        w >>= 1
        if not w:
            return acc
        cur = op(cur[:-size], cur[size:])
        size *= 2


def _resolution(d: np.ndarray) -> float:
    """The command's resolution: its smallest non-zero step [mm] (0 when it never moves)."""
    a = np.abs(d[d != 0])
    return float(a.min()) if a.size else 0.0


def find_command_glitches(u_cmd_mm: np.ndarray, v_cmd_mm: np.ndarray) -> CommandGlitches:
    """Isolated repeated and skipped samples of a 2-D commanded path (module docstring).

    Parameters
    ----------
    u_cmd_mm, v_cmd_mm : arrays
        Commanded positions of the plane's two axes [mm], on a regular time base.

    Returns
    -------
    CommandGlitches
        Sample indexes (the sample whose step into it is glitched).
    """
    u = np.asarray(u_cmd_mm, float)
    v = np.asarray(v_cmd_mm, float)
    du, dv = np.diff(u), np.diff(v)
    step = np.hypot(du, dv)
    k = NEIGHBOURS
    ref, close = _neighbour_median(step, k, _candidate_steps(step, k))
    # a quantised command (integer counts) steps by whole counts: near standstill its
    # steps of 0 and 1 count are no glitch, so the reference step must span many counts
    quantum = max(_resolution(du), _resolution(dv))
    regular = (close >= REGULAR_MIN) & (ref > 0) & (ref >= MIN_COUNTS * quantum)
    n = step.size
    if not regular.any():
        return CommandGlitches()
    # direction of travel on each side: the sum of the k steps before / after (only at
    # the regular steps: every test below needs one)
    cu, cv = np.concatenate([[0.0], np.cumsum(du)]), np.concatenate([[0.0], np.cumsum(dv)])
    idx = np.flatnonzero(regular)
    lo, hi = np.clip(idx - k, 0, n), np.clip(idx + k + 1, 0, n)
    bu, bv = cu[idx] - cu[lo], cv[idx] - cv[lo]              # steps lo .. i-1
    au, av = cu[hi] - cu[idx + 1], cv[hi] - cv[idx + 1]      # steps i+1 .. hi-1
    nb, na = np.hypot(bu, bv), np.hypot(au, av)
    st, rf = step[idx], ref[idx]
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_sides = (bu * au + bv * av) / (nb * na)
        tu, tv = (bu + au), (bv + av)
        cos_step = (du[idx] * tu + dv[idx] * tv) / (st * np.hypot(tu, tv))
    parallel = np.nan_to_num(cos_sides) > PARALLEL_COS
    rep = parallel & (st <= REPEAT_REL * rf)
    skip = parallel & (np.abs(st - 2.0 * rf) <= SKIP_REL * rf) & (
        np.nan_to_num(cos_step) > PARALLEL_COS)
    # step i (0-based) leads into sample i + 1
    return CommandGlitches(repeated=tuple(int(i) + 1 for i in idx[rep]),
                           skipped=tuple(int(i) + 1 for i in idx[skip]))


def repair_command(u_cmd_mm: np.ndarray, v_cmd_mm: np.ndarray, glitches: CommandGlitches
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The commanded path re-timed at its glitches (module docstring, "Repair").

    Returns the inputs themselves when ``glitches`` is empty.

    Parameters
    ----------
    u_cmd_mm, v_cmd_mm : numpy.ndarray
        Commanded positions of the plane's two axes [mm].
    glitches : CommandGlitches
        The glitches found by :func:`find_command_glitches`.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The repaired commands [mm], of the inputs' length.
    """
    if not glitches:
        return u_cmd_mm, v_cmd_mm
    u = np.asarray(u_cmd_mm, float)
    v = np.asarray(v_cmd_mm, float)
    n = u.size
    delta = np.zeros(n, dtype=np.int64)
    np.add.at(delta, np.asarray(glitches.repeated, dtype=np.int64), 1)
    np.add.at(delta, np.asarray(glitches.skipped, dtype=np.int64), -1)
    tau = np.arange(n) - np.cumsum(delta)
    keep = np.ones(n, dtype=bool)
    keep[list(glitches.repeated)] = False
    # a lag that never returns to zero leaves tau strictly increasing anyway; guard the
    # pathological case of two adjacent repeats against a non-monotonic tau
    keep &= np.concatenate([[True], np.diff(tau) > 0])
    tk, uk, vk = tau[keep].astype(float), u[keep], v[keep]
    j = np.arange(n, dtype=float)
    out = []
    for p in (uk, vk):
        q = np.interp(j, tk, p)
        for side in (j < tk[0], j > tk[-1]):  # extrapolate an open lag at either end
            if side.any() and tk.size >= 2:
                if side[0]:
                    slope = (p[1] - p[0]) / (tk[1] - tk[0])
                    q[side] = p[0] + slope * (j[side] - tk[0])
                else:
                    slope = (p[-1] - p[-2]) / (tk[-1] - tk[-2])
                    q[side] = p[-1] + slope * (j[side] - tk[-1])
        out.append(q)
    return out[0], out[1]


def repair_log(log: ServoLog, plane: tuple[str, str]) -> tuple[ServoLog, CommandGlitches]:
    """``log`` with the commands of ``plane`` repaired, and the glitches found.

    The log is returned unchanged (the same object) when no glitch is found.

    Parameters
    ----------
    log : ServoLog
        The log, with ``<axis>_cmd`` columns [mm] for both axes of ``plane``.
    plane : (str, str)
        The two axes of the circle's plane, e.g. ``("x", "y")``.

    Returns
    -------
    (ServoLog, CommandGlitches)
        The repaired log and the glitches found.
    """
    a, b = f"{plane[0]}_cmd", f"{plane[1]}_cmd"
    g = find_command_glitches(log[a], log[b])
    if not g:
        return log, g
    u, v = repair_command(log[a], log[b], g)
    return log.replace(columns={**log.columns, a: u, b: v}), g
