"""Read speed of foreign captures through column maps.

Usage::

    python benchmarks/bench_foreign.py [--samples 300000] [--repeat 5]

Writes, in a temporary folder, a 7-column CSV (t plus six signals, shortest-repr floats)
and a semicolon/decimal-comma copy of it, a headerless TSV, and a dSPACE ControlDesk
capture (12 signals, MAT v5, the layout of ``tests/log/matlab_fixtures.py``), then reads
each with :func:`dbbkit.read_log` and a map of 4 signals plus the time (what a user gets:
map checks, parsing and validation). Baselines measured in the same run on the same
files: ``pandas.read_csv`` of the same columns as float64 (text) and
``scipy.io.loadmat`` (MATLAB). Prints rows/s (median of ``--repeat``) and the ratio to
the baseline, and ends with one JSON line ``{"benchmark": "foreign", "figures": {...}}``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dbbkit import read_log  # noqa: E402


def _median_s(func, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        func()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=300_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    import pandas as pd
    import scipy.io
    from tests.log.matlab_fixtures import write_dspace
    n = args.samples
    rng = np.random.default_rng(0)
    t = np.arange(n) * 1e-3
    th = 2 * np.pi * t / t[-1]
    cols = [t, 50 * np.cos(th), 50 * np.cos(th) + rng.normal(0, 1e-3, n), 50 * np.sin(th),
            50 * np.sin(th) + rng.normal(0, 1e-3, n), rng.normal(0, 300, n), rng.normal(0, 1, n)]
    rows = [",".join(repr(float(v)) for v in r) for r in np.column_stack(cols)]
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        csv = d / "export.csv"
        csv.write_text("t,xc,xa,yc,ya,v,i\n" + "\n".join(rows) + "\n")
        semi = d / "semi.csv"
        semi.write_text("Export\nt;xc;xa;yc;ya;v;i\n" + "\n".join(
            r.replace(",", ";").replace(".", ",") for r in rows) + "\n")
        tsv = d / "drive.tsv"
        tsv.write_text("\n".join(r.replace(",", "\t") for r in rows) + "\n")
        maps = {
            "csv": (csv, '[time]\ncolumn = "t"\n[columns]\nx_cmd = "xc"\nx_fb = "xa"\n'
                         'y_cmd = "yc"\ny_fb = "ya"\n'),
            "semicolon_decimal_comma": (semi, '[read]\ndelimiter = ";"\ndecimal = ","\n'
                                              'skip_rows = 1\n[time]\ncolumn = "t"\n[columns]\n'
                                              'x_cmd = "xc"\nx_fb = "xa"\ny_cmd = "yc"\n'
                                              'y_fb = "ya"\n'),
            "headerless_tsv": (tsv, 'format = "tsv"\n[read]\nheader = false\n[time]\n'
                                    'column = 1\n[columns]\nx_cmd = 2\nx_fb = 3\ny_cmd = 4\n'
                                    'y_fb = 5\n'),
        }
        base = _median_s(lambda: pd.read_csv(csv, usecols=[0, 1, 2, 3, 4], dtype=np.float64),
                         args.repeat)
        print(f"{'text layout':<26} {'rows/s':>12} {'ratio vs pandas.read_csv':>26}")
        print(f"{'pandas.read_csv (float64)':<26} {n / base:12,.0f} {1.0:26.2f}")
        figures["pandas_read_csv_rows_per_s"] = round(n / base)
        for key, (path, text) in maps.items():
            m = d / f"{key}.toml"
            m.write_text(text)
            s = _median_s(lambda: read_log(path, map=m), args.repeat)
            print(f"{key:<26} {n / s:12,.0f} {base / s:26.2f}")
            figures[f"{key}_rows_per_s"] = round(n / s)
            figures[f"{key}_ratio_vs_pandas_read_csv"] = round(base / s, 3)
        cap = d / "capture.mat"
        write_dspace(cap, n=n)
        m = d / "dspace.toml"
        m.write_text('format = "dspace"\n[columns]\nx_cmd = "xposr"\ny_cmd = "yposr"\n'
                     'x_fb = "EncoderX"\ny_fb = "EncoderY"\n')
        load_s = _median_s(lambda: scipy.io.loadmat(cap), args.repeat)
        s = _median_s(lambda: read_log(cap, map=m), args.repeat)
        print(f"{'dspace (12 signals, v5)':<26} {n / s:12,.0f} "
              f"{'ratio vs scipy.io.loadmat':>14} {load_s / s:.2f}")
        figures["dspace_rows_per_s"] = round(n / s)
        figures["dspace_ratio_vs_scipy_loadmat"] = round(load_s / s, 3)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{n} samples, median of {args.repeat}; load average {load:.2f} on "
          f"{os.cpu_count()} cores")
    figures["load_average"] = round(load, 2)
    print(json.dumps({"benchmark": "foreign", "figures": figures}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
