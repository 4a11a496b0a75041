"""The ``dbbkit`` command line: a thin layer over the library.

Each ``_cmd_*`` function parses nothing itself: it takes the argparse namespace,
calls one library function and prints. Every :class:`~dbbkit.errors.DbbkitError`
becomes exit code 2 with one line on stderr (a traceback only with ``--debug``);
a regression found by ``batch`` is exit code 1 (DESIGN.md, "Command line").
"""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from dbbkit import __version__
from dbbkit.errors import DbbkitError

def _emit_json(obj: object, dest: str, *, force: bool) -> None:
    """Write JSON to ``dest`` (``-`` = stdout) atomically."""
    text = json.dumps(obj, indent=1, allow_nan=False) + "\n"
    if dest == "-":
        sys.stdout.write(text)
    else:
        from dbbkit._io import write_text
        write_text(dest, text, force=force)


# ---- info / convert ------------------------------------------------------------------
def _cmd_info(args: argparse.Namespace) -> int:
    from dbbkit.log.info import file_info
    from dbbkit.report.text import format_info
    if args.suggest_map:
        from dbbkit.log.survey import suggest_for
        text, note = suggest_for(args.log)
        sys.stdout.write(text)
        print(note, file=sys.stderr)
        return 0
    info = file_info(args.log, map=args.map, allow_time_jumps=args.allow_time_jumps)
    if info.get("needs_map"):
        print(f"dbbkit: {args.log} is not a log dbbkit reads without a map; "
              f"'dbbkit info {args.log} --suggest-map > my.toml' writes a starter map",
              file=sys.stderr)
    if args.json:
        _emit_json(info, "-", force=True)
    else:
        print(format_info(info))
    return 0


def _cmd_convert(args: argparse.Namespace) -> int:
    from dbbkit._io import check_writable
    from dbbkit.log.registry import format_for_output, read_log, write_log
    format_for_output(args.output, args.format)  # fail fast: bad suffix or output path
    check_writable(args.output, force=args.force)
    log = read_log(args.input, map=args.map, allow_time_jumps=args.allow_time_jumps)
    write_log(log, args.output, format=args.format, force=args.force)
    print(f"wrote {args.output} ({log.n_samples} samples)")
    return 0


# ---- analyze ---------------------------------------------------------------------------
def _cmd_analyze(args: argparse.Namespace) -> int:
    from dbbkit.dbb.analyze import analyze
    from dbbkit.report.text import format_summary
    from dbbkit.log.testkey import pair_directions
    from dbbkit.log.registry import read_log
    if args.ballbar_test or args.fuse:
        return _analyze_ballbar(args)
    logs = [read_log(p, map=args.map, allow_time_jumps=args.allow_time_jumps) for p in args.logs]
    pairing = pair_directions([lg.metadata for lg in logs], names=list(args.logs),
                              explicit=True)
    for w in pairing.warnings:
        print(f"note: {w}", file=sys.stderr)
    groups = pairing.groups
    results = [analyze([logs[i] for i in g], path_kind=args.path,
                       allow_partial_arc=args.allow_partial_arc) for g in groups]
    sweeps = []
    if len(results) > 1:  # the same circle at several feeds: the joint feed model
        from dbbkit.report.text import format_feed_sweep
        from dbbkit.dbb.feed_sweep import (feed_sweep, group_sweeps,
                                           with_feed_sweep)
        for idx in group_sweeps(results):
            sw = feed_sweep([results[i] for i in idx])
            sweeps.append(sw)
            for i in idx:
                results[i] = with_feed_sweep(results[i], sw)
    result = results[0] if len(results) == 1 else results
    if args.json != "-":
        print(format_summary(result))
        for sw in sweeps:
            print("\n" + format_feed_sweep(sw))
    if args.json:
        _emit_json(result.to_json() if len(results) == 1 else [r.to_json() for r in results],
                   args.json, force=args.force)
    if args.html:  # the report of the logs and results in hand: nothing is read again
        from dbbkit.report.report import Report
        rep = Report(command_line=_command_line())
        rep.add_analysis(results)
        rep.add_logs(logs)
        rep.save(args.html, force=args.force)
    return 0


def _ballbar_analysis(args: argparse.Namespace, capture_path: str, encoder_logs=None):
    from dbbkit.dbb.ballbar import analyze_ballbar
    from dbbkit.errors import UsageError
    from dbbkit.log.ballbar import load_ballbar_test
    from dbbkit.log.ballbar_capture import read_capture
    from dbbkit.log.registry import read_log
    if not args.ballbar_test:
        raise UsageError("--fuse needs the ballbar capture and --ballbar-test TEST.toml",
                         field="--ballbar-test")
    test = load_ballbar_test(args.ballbar_test)
    capture = read_capture(capture_path)
    enc = [read_log(p, map=args.map, allow_time_jumps=getattr(args, "allow_time_jumps", False))
           for p in (args.fuse or [])]
    if encoder_logs is not None:  # the caller reports them too
        encoder_logs.extend(enc)
    return analyze_ballbar(capture, test, enc,
                           allow_partial_arc=getattr(args, "allow_partial_arc", False))


def _analyze_ballbar(args: argparse.Namespace) -> int:
    from dbbkit.report.text import format_fusion, format_summary
    from dbbkit.errors import UsageError
    if len(args.logs) != 1:
        raise UsageError(f"--ballbar-test takes one capture (ballbar.csv), got {len(args.logs)} "
                         f"files; pass encoder logs with --fuse", field="--ballbar-test")
    enc: list = []
    ba = _ballbar_analysis(args, args.logs[0], enc)
    result = ba.to_json()
    if args.json != "-":
        print(format_summary(result))
        if "fusion" in result:
            print(format_fusion(result["fusion"]))
    if args.json:
        _emit_json(result, args.json, force=args.force)
    if args.html:  # the encoder logs as read for the fusion: nothing is read again
        from dbbkit.report.report import Report
        rep = Report(command_line=_command_line())
        if enc:
            rep.add_logs(enc)
        rep.add_ballbar(ba)
        rep.save(args.html, force=args.force)
    return 0


# ---- identify / design -----------------------------------------------------------------
def _cmd_identify(args: argparse.Namespace) -> int:
    from dbbkit.ident.identify import identify
    from dbbkit.report.text import format_identification
    from dbbkit.log.registry import read_log
    from dbbkit.errors import UsageError
    orders = None
    if args.orders:
        try:
            orders = tuple(int(v) for v in args.orders.split(","))
        except ValueError:
            orders = ()
        if len(orders) != 3:
            raise UsageError(f"--orders must be NA,NB,NK (three integers), got {args.orders!r}",
                             field="--orders")
    logs = [read_log(p, map=args.map) for p in args.logs]
    report = identify(logs, machine=args.machine, lead_mm=args.lead_mm, orders=orders,
                      criterion=args.criterion, continuous=args.continuous)
    report.profile.save(args.output, force=args.force)
    print(format_identification(report))
    print(f"wrote {args.output}")
    return 0


def _cmd_design(args: argparse.Namespace) -> int:
    from dbbkit.control.design import design, design_to_json
    from dbbkit.report.text import format_design
    from dbbkit.ident.profile import load_profile
    if (args.profile is None) == (args.machine is None):
        from dbbkit.errors import UsageError
        raise UsageError("give either PROFILE.json or --machine NAME")
    profile = load_profile(args.profile if args.profile is not None else args.machine)
    try:
        result = design(profile, ddob_cutoff_hz=args.cutoff_hz, ccc_gain=args.ccc_gain,
                        kv_per_s=args.kv, zpetc_source=args.zpetc_source)
    except DbbkitError as exc:
        if exc.path is None and args.profile is not None:
            exc.path = str(args.profile)          # name the profile file in the one line
        raise
    if args.export_profile:
        profile.save(args.export_profile, force=args.force)
    if args.output:
        _emit_json(design_to_json(result), args.output, force=args.force)
    print(format_design(result))
    return 0


# ---- simulate / replay -----------------------------------------------------------------
def _cmd_simulate(args: argparse.Namespace) -> int:
    from dbbkit._io import check_writable
    from dbbkit.log.registry import format_for_output, write_log
    from dbbkit.sim.simulate import simulate
    format_for_output(args.output)
    check_writable(args.output, force=args.force)
    design = args.design
    if design not in ("auto", "paper-printed"):   # a DESIGN.json applies to any --machine
        from dbbkit.control.design import load_design
        design = load_design(design)
    log = simulate(machine=args.machine, test=args.test, feed_mm_min=args.feed,
                   radius_mm=args.radius, direction=args.direction,
                   controller=_configuration(args.controller),
                   seed=args.seed, design=design, axis=args.axis,
                   center_mm=tuple(args.center))
    write_log(log, args.output, force=args.force)
    print(f"wrote {args.output} ({log.n_samples} samples, {log.metadata.test}, "
          f"{log.metadata.controller}, {log.metadata.machine})")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from dbbkit.ident.profile import load_profile
    from dbbkit.log.registry import read_log
    from dbbkit.sim.replay_folder import replay_to_folder
    from dbbkit.report.text import format_comparison
    profile = load_profile(args.profile)
    logs = [read_log(p, map=args.map) for p in args.logs]
    controllers = _configurations(args.controllers)
    design = "recorded-gains" if args.gains == "recorded" else None
    if args.design:
        from dbbkit.control.design import load_design
        design = load_design(args.design)
    comparison = replay_to_folder(logs, profile, args.output, controllers=controllers,
                                  force=args.force, seed=args.seed, smooth_hz=args.smooth_hz,
                                  design=design, jobs=args.jobs, n_draws=args.draws)
    print(format_comparison(comparison))
    print(f"wrote {Path(args.output) / 'comparison.json'}")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from dbbkit._io import check_writable
    from dbbkit.control.design import design_to_json
    from dbbkit.control.tune import TuningConstraints, TuningSpace
    from dbbkit.ident.profile import load_profile
    from dbbkit.log.registry import read_log
    from dbbkit.sim.tuning import tune
    from dbbkit.report.text import format_tuning
    check_writable(args.output, force=args.force)        # fail before the search
    profile = load_profile(args.profile)
    logs = [read_log(p, map=args.map) for p in args.logs]
    space = TuningSpace(kv_per_s=args.kv_bounds, ccc_gain=args.ccc_bounds,
                        ddob_cutoff_hz=args.cutoff_bounds,
                        ddob_order=tuple(int(v) for v in args.order_bounds),
                        nc_blend_rpm=args.blend_bounds)
    cons = TuningConstraints(gain_margin_db=args.gain_margin_db,
                             phase_margin_deg=args.phase_margin_deg,
                             extra_delay_samples=args.extra_delay, gain_error=args.gain_error,
                             limit_factor=args.limit_factor, noise_ratio=args.noise_ratio)
    result = tune(logs, profile, space=space, constraints=cons, maxiter=args.maxiter,
                  popsize=args.popsize, seed=args.seed, n_draws=args.draws,
                  controller=_configuration(args.controller), progress=print)
    _emit_json(design_to_json(result.design), args.output, force=args.force)
    print(format_tuning(result.record))
    print(f"wrote {args.output}")
    return 0


def _pair(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI (two numbers), got {text!r}") from None
    return lo, hi


# ---- report / batch --------------------------------------------------------------------
def _cmd_report(args: argparse.Namespace) -> int:
    from dbbkit.report.html import render_report
    inputs, ballbar = list(args.inputs), []
    if args.ballbar_test or args.fuse:  # the QC20-W captures among the inputs, with the test
        from dbbkit.log.registry import sniff_format
        captures = [p for p in inputs if Path(p).is_file() and sniff_format(p).name == "qc20"]
        if not captures:
            from dbbkit.errors import UsageError
            raise UsageError("--ballbar-test needs a QC20-W capture (ballbar.csv) among the "
                             "inputs", field="--ballbar-test")
        ballbar = [_ballbar_analysis(args, p) for p in captures]
        inputs = [p for p in inputs if p not in captures]
    if ballbar:
        from dbbkit.report.html import render_ballbar_report
        out = render_ballbar_report(inputs, args.output, ballbar, force=args.force,
                                    command_line=_command_line(), title=args.title,
                                    map=args.map, allow_partial_arc=args.allow_partial_arc)
    else:
        out = render_report(inputs, args.output, force=args.force,
                            command_line=_command_line(), title=args.title, map=args.map,
                            allow_partial_arc=args.allow_partial_arc)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB)")
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from dbbkit.batch import run_batch
    from dbbkit.report.text import format_batch
    result = run_batch(args.dir, args.output, baseline=args.baseline,
                       update_baseline=args.update_baseline, tolerance=args.tolerance,
                       junit=args.junit, jobs=args.jobs, dask=args.dask, force=args.force,
                       reports=not args.no_reports, pairs=not args.no_pairs,
                       progress=False if args.quiet else None,
                       allow_partial_arc=args.allow_partial_arc)
    print(format_batch(result))
    return result.exit_code


def _cmd_pipeline(args: argparse.Namespace) -> int:
    from dbbkit.pipeline import run_pipeline
    controllers = _configurations(args.controllers)
    result = run_pipeline(args.dir, args.output, force=args.force, controllers=controllers,
                          recorded=args.recorded.split(","), command_line=_command_line(),
                          jobs=args.jobs, progress=print,
                          allow_partial_arc=args.allow_partial_arc, tune=args.tune)
    print(f"open {result.report}")
    return 0


def _configuration(text: str):
    """A ``--controller`` value, parsed where it enters (a bad block is exit code 2)."""
    from dbbkit.log.configuration import Configuration
    return Configuration.parse(text)


def _configurations(text: str | None) -> list | None:
    """A comma-separated ``--controllers`` list, parsed (None when not given)."""
    if not text:
        return None
    return [_configuration(c) for c in text.split(",") if c.strip()] or None


def _command_line() -> str:
    import shlex
    return "dbbkit " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _ballbar_options(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--ballbar-test", metavar="TEST.toml",
                    help="test description of a QC20-W capture (ballbar.csv): docs/fusion.md")
    sp.add_argument("--fuse", nargs="+", metavar="ENCODER_LOG",
                    help="encoder log(s) of the same run (one per direction or one for all): "
                         "inside- and outside-loop errors")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for the docs and tests).

    Returns
    -------
    argparse.ArgumentParser
        ``dbbkit`` with every subcommand of DESIGN.md.
    """
    from dbbkit.log.configuration import CONFIGURATIONS, FULL
    names = ", ".join(c.name for c in CONFIGURATIONS)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show tracebacks")
    common.add_argument("--force", action="store_true", help="overwrite existing outputs")
    # the same flags after the command; SUPPRESS keeps a flag given before the command
    # (a subparser's own default would otherwise overwrite it)
    after = argparse.ArgumentParser(add_help=False)
    after.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks")
    after.add_argument("--force", action="store_true", default=argparse.SUPPRESS,
                       help="overwrite existing outputs")
    p = argparse.ArgumentParser(prog="dbbkit", parents=[common],
                                description="Motion-accuracy analysis for CNC machine tools.")
    p.add_argument("--version", action="version", version=f"dbbkit {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, func, help: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, parents=[after], help=help, description=help)
        sp.set_defaults(func=func)
        return sp

    def partial_arc(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--allow-partial-arc", action="store_true",
                        help="evaluate circles with less than 360 deg at constant feed "
                             "(the whole constant-feed arc, flagged)")

    def reading(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--map", metavar="MAP.toml", help="column map for a foreign layout")
        sp.add_argument("--allow-time-jumps", action="store_true",
                        help="accept gaps in the time base (reported as warnings)")

    sp = add("info", _cmd_info, "signals, samples, period, metadata and warnings of a log")
    sp.add_argument("log")
    sp.add_argument("--json", action="store_true", help="print JSON")
    sp.add_argument("--suggest-map", action="store_true",
                    help="print a starter TOML column map for a file that needs one (stdout)")
    reading(sp)

    sp = add("convert", _cmd_convert, "convert a log between formats (by output suffix)")
    sp.add_argument("input")
    sp.add_argument("output")
    sp.add_argument("--format", help="output format name (default: from the suffix)")
    reading(sp)

    sp = add("analyze", _cmd_analyze, "tracking and contour error, ISO 230-4, diagnosis")
    sp.add_argument("logs", nargs="+", metavar="LOG")
    sp.add_argument("--json", metavar="OUT|-", help="write the results as JSON ('-' = stdout)")
    sp.add_argument("--html", metavar="OUT", help="write an HTML report")
    sp.add_argument("--path", choices=("circle", "line", "polyline"),
                    help="commanded-path model (default: metadata 'test', else detected)")
    partial_arc(sp)
    _ballbar_options(sp)
    reading(sp)

    sp = add("identify", _cmd_identify, "ARX velocity and friction models -> machine profile")
    sp.add_argument("logs", nargs="+", metavar="LOG")
    sp.add_argument("-o", "--output", required=True, metavar="PROFILE.json")
    sp.add_argument("--machine", help="machine name for the profile")
    sp.add_argument("--map", metavar="MAP.toml")
    sp.add_argument("--orders", metavar="NA,NB,NK",
                    help="fixed ARX orders for every axis (default: chosen by BIC)")
    sp.add_argument("--criterion", default="bic", choices=("bic", "aic", "fpe"),
                    help="order-selection criterion (default bic, with a parsimony rule)")
    sp.add_argument("--lead-mm", type=float, metavar="MM",
                    help="table travel per motor revolution (default: log metadata)")
    sp.add_argument("--continuous", action="store_true",
                    help="force the piecewise friction model continuous at the joints")

    sp = add("design", _cmd_design, "design the integrated controller from a profile")
    sp.add_argument("profile", nargs="?", metavar="PROFILE.json")
    sp.add_argument("--machine", help="a built-in machine instead of a profile (paper-vmc)")
    sp.add_argument("-o", "--output", metavar="DESIGN.json")
    sp.add_argument("--cutoff-hz", type=float, default=30.0, help="DDOB low-pass cut-off")
    sp.add_argument("--ccc-gain", type=float, default=1.3,
                    help="CCC gain C at position-error level (paper: 1.3)")
    sp.add_argument("--kv", type=float, default=None, metavar="PER_S",
                    help="match this velocity constant [1/s] on both axes (default: the "
                         "paper's Kp for paper-vmc, else 30.5)")
    sp.add_argument("--zpetc-source", default="velocity-model",
                    choices=("velocity-model", "printed"),
                    help="invert the loop built from V (default) or the paper's printed P")
    sp.add_argument("--export-profile", metavar="PROFILE.json",
                    help="also write the (built-in) profile used")

    sp = add("simulate", _cmd_simulate, "closed-loop simulation of a machine and controller")
    sp.add_argument("--machine", default="paper-vmc", help="built-in name or PROFILE.json")
    sp.add_argument("--test", default="circle")
    sp.add_argument("--feed", type=float, default=3000.0, help="feed [mm/min]")
    sp.add_argument("--radius", type=float, default=50.0, help="radius [mm]")
    sp.add_argument("--direction", default="ccw", choices=("ccw", "cw"))
    sp.add_argument("--controller", default=FULL.name, help=names)
    sp.add_argument("--seed", type=int, default=0, help="measurement-noise seed")
    sp.add_argument("--design", default="auto", metavar="auto|paper-printed|DESIGN.json",
                    help="controller design: from the profile (dbbkit design), the paper's "
                         "printed coefficients, or a DESIGN.json (dbbkit design/tune), applied "
                         "to the machine --machine names")
    sp.add_argument("--axis", default="x", help="axis of a sweep/prbs/chirp run")
    sp.add_argument("--center", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                    help="circle centre [mm]")
    sp.add_argument("-o", "--output", required=True, metavar="OUT",
                    help="output log (.mcap, .pmc, .csv, .parquet)")

    sp = add("replay", _cmd_replay, "replay recorded commands through controller configurations")
    sp.add_argument("logs", nargs="+", metavar="LOG")
    sp.add_argument("--profile", required=True, metavar="PROFILE.json")
    sp.add_argument("--controllers", metavar="LIST", help="comma-separated configurations")
    sp.add_argument("-o", "--output", required=True, metavar="OUTDIR")
    sp.add_argument("--map", metavar="MAP.toml")
    sp.add_argument("--gains", choices=("design", "recorded"), default="design",
                    help="position gains of the predicted configurations: designed from the "
                         "profile (default) or fitted from the recorded P/P+VFF log")
    sp.add_argument("--smooth-hz", type=float, default=None, metavar="HZ",
                    help="zero-phase low-pass of the command (default: 20 Hz if the command "
                         "is quantised, else none; 0 = never)")
    sp.add_argument("--seed", type=int, default=0, help="measurement-noise seed")
    sp.add_argument("--jobs", type=int, default=1,
                    help="logs replayed at once in worker processes (default 1)")
    sp.add_argument("--design", metavar="DESIGN.json",
                    help="replay this design (dbbkit design/tune) instead of designing one "
                         "from the profile")
    sp.add_argument("--draws", type=int, default=12,
                    help="plant draws for the 95 %% prediction intervals (default 12; 0 = none)")

    sp = add("tune", _cmd_tune, "tune the integrated controller on recorded tests "
             "(margins, robust stability, prediction intervals)")
    sp.add_argument("logs", nargs="+", metavar="LOG")
    sp.add_argument("--profile", required=True, metavar="PROFILE.json")
    sp.add_argument("-o", "--output", required=True, metavar="DESIGN.json")
    sp.add_argument("--map", metavar="MAP.toml")
    sp.add_argument("--controller", default=FULL.name,
                    help="configuration tuned (default the full integrated controller)")
    sp.add_argument("--gain-margin-db", type=float, default=6.0,
                    help="gain margin every loop must keep (default 6 dB)")
    sp.add_argument("--phase-margin-deg", type=float, default=40.0,
                    help="phase margin every loop must keep (default 40 deg)")
    sp.add_argument("--extra-delay", type=int, default=1, metavar="SAMPLES",
                    help="unmodelled delay of the robust-stability weight (default 1)")
    sp.add_argument("--gain-error", type=float, default=0.1,
                    help="unmodelled gain error of the robust-stability weight (default 0.1)")
    sp.add_argument("--limit-factor", type=float, default=1.2,
                    help="velocity command and current within the recorded maxima times this "
                         "(default 1.2)")
    sp.add_argument("--noise-ratio", type=float, default=2.0,
                    help="standstill velocity-command RMS at most this times the paper "
                         "design's (default 2)")
    sp.add_argument("--kv-bounds", type=_pair, default=(15.0, 60.0), metavar="LO,HI",
                    help="per-axis velocity constant [1/s] (default 15,60)")
    sp.add_argument("--ccc-bounds", type=_pair, default=(0.0, 4.0), metavar="LO,HI",
                    help="CCC gain C (default 0,4)")
    sp.add_argument("--cutoff-bounds", type=_pair, default=(10.0, 250.0), metavar="LO,HI",
                    help="DDOB low-pass cut-off [Hz] (default 10,250)")
    sp.add_argument("--order-bounds", type=_pair, default=(1, 4), metavar="LO,HI",
                    help="DDOB low-pass order (default 1,4)")
    sp.add_argument("--blend-bounds", type=_pair, default=(0.5, 10.0), metavar="LO,HI",
                    help="friction-compensation joint blend [rpm] (default 0.5,10)")
    sp.add_argument("--maxiter", type=int, default=12, help="generations (default 12)")
    sp.add_argument("--popsize", type=int, default=6,
                    help="population per parameter (default 6)")
    sp.add_argument("--seed", type=int, default=0, help="optimiser seed (default 0)")
    sp.add_argument("--draws", type=int, default=16,
                    help="plant draws for the prediction intervals (default 16)")

    sp = add("report", _cmd_report, "self-contained HTML report")
    sp.add_argument("inputs", nargs="+", metavar="INPUT",
                    help="logs, folders of logs, analysis/profile/design JSON, replay folders")
    sp.add_argument("-o", "--output", required=True, metavar="REPORT.html")
    sp.add_argument("--title", help="report title (default: from the machine name)")
    sp.add_argument("--map", metavar="MAP.toml", help="column map for logs of a foreign layout")
    partial_arc(sp)
    _ballbar_options(sp)

    sp = add("pipeline", _cmd_pipeline,
             "the main job: identify, design, replay and report a folder of logs")
    sp.add_argument("dir", metavar="DIR", help="folder of logs (e.g. sample_logs)")
    sp.add_argument("-o", "--output", required=True, metavar="OUTDIR")
    sp.add_argument("--controllers", metavar="LIST", help="comma-separated configurations")
    sp.add_argument("--jobs", type=int, default=None,
                    help="worker processes for the replay (default: one per core)")
    sp.add_argument("--recorded", default="P+VFF", metavar="LIST",
                    help="the machine's existing controller(s): path tests recorded with "
                         "them are replayed (default P+VFF)")
    partial_arc(sp)
    sp.add_argument("--tune", action="store_true",
                    help="also tune the controller on the recorded circles (dbbkit tune) -> "
                         "tuned_design.json, replayed and reported beside the paper design")

    sp = add("batch", _cmd_batch, "analyse a folder of logs, compare with a baseline")
    sp.add_argument("dir", metavar="DIR")
    sp.add_argument("--baseline", metavar="FILE", help="baseline to compare with (or write)")
    sp.add_argument("--update-baseline", action="store_true",
                    help="write --baseline FILE from this run (not if an input is bad)")
    sp.add_argument("--tolerance", metavar="SPEC", action="append",
                    help="per-metric tolerance, e.g. 'contour_um.max=abs:0.5,rel:5%%' "
                         "(repeatable; docs/batch.md lists the defaults)")
    sp.add_argument("--junit", metavar="FILE", help="also write JUnit XML for CI")
    sp.add_argument("--jobs", type=int, default=None,
                    help="worker processes (default: the number of cores)")
    sp.add_argument("--dask", metavar="ADDRESS",
                    help="run the analysis on a Dask scheduler (needs dask[distributed])")
    sp.add_argument("--no-reports", action="store_true", help="skip the per-log HTML reports")
    sp.add_argument("--no-pairs", action="store_true",
                    help="do not analyse CCW/CW pairs of a circle together")
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    partial_arc(sp)
    sp.add_argument("-o", "--output", required=True, metavar="OUTDIR")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit code.

    Every :class:`~dbbkit.errors.DbbkitError` becomes exit code 2 and one line on stderr
    (a traceback only with ``--debug``); a batch regression beyond its tolerance is exit
    code 1.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 1 for a regression, 2 for bad input.
    """
    from dbbkit._blas import single_threaded_blas_for_process
    from dbbkit._pages import no_hugepage_advice, reuse_freed_memory
    # small matrices: BLAS threads only spin (limited before the parser loads numpy: the
    # thread variables then suffice, no threadpoolctl); large arrays touched once: huge
    # pages only stall, and freed ones are better kept for the next (dbbkit._pages)
    with single_threaded_blas_for_process():
        parser = build_parser()
        args = parser.parse_args(argv)
        try:
            with no_hugepage_advice(), reuse_freed_memory():
                return int(args.func(args))
        except DbbkitError as exc:
            if args.debug:
                raise
            print(f"dbbkit: error: {exc}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            return 0
        except KeyboardInterrupt:
            print("dbbkit: interrupted", file=sys.stderr)
            return 130


if __name__ == "__main__":
    sys.exit(main())
