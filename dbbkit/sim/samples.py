"""The generator of ``sample_logs/``: ``python -m dbbkit.sim.samples sample_logs [--force]``.

Everything is simulated on the built-in ``paper-vmc`` (:func:`dbbkit.sim.machine.paper_vmc`)
with the controller designed by :func:`dbbkit.control.design.design` from its profile,
seed 0, deterministic (the same command writes byte-identical files):

Signals are rounded to the recorder resolution of
:data:`dbbkit.sim.simulate.RECORDER_LSB` before writing (keeps the folder under 40 MB).

* identification runs, velocity-command mode, PMC6000 traces: ``sweep_X.pmc``,
  ``sweep_Y.pmc`` (friction plateaus -800..+800 rpm) and ``prbs_X.pmc``, ``prbs_Y.pmc``
  (PRBS around 200 rpm);
* circle tests R50 at F1000/3000/5000/8000 for every configuration CCW, and for ``P+VFF``
  and the full controller also CW: ``circle_R50_F3000_CCW_P-ZPETC-DDOB.mcap``...;
* DBB tests R150 at the same feeds for ``P+VFF`` and the full controller, both
  directions: ``dbb_R150_F8000_CW_P-ZPETC-DDOB-CCC-NC.mcap``...

``P+VFF`` (what a user records on the machine today) and the identification runs are
PMC6000 traces (``.pmc``); the other configurations MCAP (``.mcap``, zstd).
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from dbbkit.errors import DbbkitError
from dbbkit.log.configuration import Configuration
from dbbkit.sim.simulate import CONFIGURATIONS, FULL

FEEDS_MM_MIN = (1000, 3000, 5000, 8000)
VFF = "P+VFF"
#: MCAP: zstd chunks of 4 MB, a 25 Hz Foxglove preview channel (the bulk blocks hold
#: every sample). PMC6000: 1 count = 1 um, 0.1 rpm and 1 mA per DAC count.
MCAP_OPTIONS = {"compression": "zstd", "preview_hz": 25.0, "chunk_bytes": 4 << 20}
PMC_OPTIONS = {"counts_per_mm": 1000.0, "rpm_per_count": 0.1, "amps_per_count": 0.001}


@dataclass(frozen=True)
class SampleSpec:
    """One sample file: its name and the :func:`dbbkit.sim.simulate.simulate` arguments.

    Attributes
    ----------
    name : str
        File name in ``sample_logs/`` (its suffix picks the format).
    test : str
        ``circle``, ``sweep``, ``prbs``...
    controller : str
        Controller configuration simulated (default the full integrated controller).
    feed_mm_min : float
        Feed [mm/min].
    radius_mm : float
        Circle radius [mm].
    direction : {'ccw', 'cw'}
        Direction of a circle.
    axis : str
        Axis of a sweep or PRBS test.
    """

    name: str
    test: str
    controller: str = FULL
    feed_mm_min: float = 3000.0
    radius_mm: float = 50.0
    direction: str = "ccw"
    axis: str = "x"

    def kwargs(self) -> dict:
        """The keyword arguments of :func:`dbbkit.sim.simulate.simulate` for this file.

        Returns
        -------
        dict
            ``test``, ``controller``, ``feed_mm_min``, ``radius_mm``, ``direction`` (and
            ``axis`` for sweep and PRBS tests).
        """
        kw = {"test": self.test, "controller": self.controller, "feed_mm_min": self.feed_mm_min,
              "radius_mm": self.radius_mm, "direction": self.direction}
        if self.test in ("sweep", "prbs"):
            kw["axis"] = self.axis
        return kw


def specs() -> Iterator[SampleSpec]:
    """Every file of ``sample_logs/``, in generation order.

    Yields
    ------
    SampleSpec
        One per file.
    """
    for axis in ("x", "y"):
        yield SampleSpec(f"sweep_{axis.upper()}.pmc", "sweep", axis=axis)
        yield SampleSpec(f"prbs_{axis.upper()}.pmc", "prbs", axis=axis)
    for feed in FEEDS_MM_MIN:
        for ctrl in CONFIGURATIONS:
            dirs = ("ccw", "cw") if ctrl in (VFF, FULL) else ("ccw",)
            slug = Configuration.parse(ctrl).slug
            for d in dirs:
                ext = "pmc" if ctrl == VFF else "mcap"
                yield SampleSpec(f"circle_R50_F{feed}_{d.upper()}_{slug}.{ext}", "circle",
                                 ctrl, feed, 50.0, d)
    for feed in FEEDS_MM_MIN:
        for ctrl in (VFF, FULL):
            slug = Configuration.parse(ctrl).slug
            for d in ("ccw", "cw"):
                ext = "pmc" if ctrl == VFF else "mcap"
                yield SampleSpec(f"dbb_R150_F{feed}_{d.upper()}_{slug}.{ext}", "circle",
                                 ctrl, feed, 150.0, d)


def generate(folder: str | Path, *, force: bool = False, only: list[str] | None = None,
             verbose: bool = False) -> list[Path]:
    """Write the sample logs (or those whose names are in ``only``) into ``folder``.

    Every log is simulated on the paper's machine (:func:`dbbkit.sim.machine.paper_vmc`)
    with seed 0 and rounded to the recorder's resolution, so regenerating gives the same
    files.

    Parameters
    ----------
    folder : str or pathlib.Path
        Output folder (created if missing).
    force : bool
        Overwrite existing files.
    only : list of str, optional
        File names to write (default all of :func:`specs`).
    verbose : bool
        Print each file written, its samples and size.

    Returns
    -------
    list of pathlib.Path
        The files written.

    Raises
    ------
    DbbkitError
        A file exists and ``force`` is False, or the folder is not writable.
    """
    from dbbkit.control.design import design
    from dbbkit.log.registry import write_log
    from dbbkit.sim.machine import paper_vmc
    from dbbkit.sim.simulate import round_to_recorder, simulate

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    plant = paper_vmc()
    des = design(plant.profile)
    written = []
    for spec in specs():
        if only is not None and spec.name not in only:
            continue
        log = round_to_recorder(simulate(plant, seed=0, design=des, **spec.kwargs()))
        opts = MCAP_OPTIONS if spec.name.endswith(".mcap") else PMC_OPTIONS
        path = write_log(log, out / spec.name, force=force, **opts)
        written.append(path)
        if verbose:
            print(f"{path}  {log.n_samples} samples  {path.stat().st_size / 1e6:.2f} MB")
    return written


def main(argv: list[str] | None = None) -> int:
    """``python -m dbbkit.sim.samples [FOLDER] [--force] [--only NAME ...] [--list]``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0, or 2 on a :class:`~dbbkit.errors.DbbkitError` (one line on stderr).
    """
    p = argparse.ArgumentParser(prog="python -m dbbkit.sim.samples",
                                description="regenerate dbbkit's sample logs")
    p.add_argument("folder", nargs="?", default="sample_logs")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument("--only", nargs="+", metavar="NAME", help="just these file names")
    p.add_argument("--list", action="store_true", help="list the file names and exit")
    args = p.parse_args(argv)
    if args.list:
        for s in specs():
            print(s.name)
        return 0
    try:
        files = generate(args.folder, force=args.force, only=args.only, verbose=True)
    except DbbkitError as exc:
        print(f"dbbkit: error: {exc}", file=sys.stderr)
        return 2
    total = sum(f.stat().st_size for f in files)
    print(f"{len(files)} files, {total / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
