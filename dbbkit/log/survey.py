"""What a file that is not a log yet holds, and a starter column map for it.

:func:`survey` looks at a file no format recognises (or a dSPACE capture, which needs a
map) and lists what it holds: the variables of a MATLAB file with their shapes, the
signals of a capture, or the columns of a delimited text file with its detected layout
(delimiter, decimal comma, comment lines, preamble, header or none) and first values.
:func:`suggest_map` turns that into a TOML map: canonical names guessed from the usual
words in the names (:func:`guess_signal`), anything unsure left as a commented line.
"""
from __future__ import annotations

import os
import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.errors import UnknownFormatError
from dbbkit.log.formats import _matfile as mf
from dbbkit.log.formats._text import TextLayout, first_rows

SAMPLE_LINES = 2000
DELIMITERS = ("\t", ";", ",", "|", "whitespace")
COMMENTS = ("#", "%", "!")

#: role words, checked in this order (a name with a velocity word and a command word is
#: a velocity command); matched as parts of the lower-cased tokens of a name
ROLE_WORDS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("cur", ("cur", "iq", "torque", "amp")),
    ("vel", ("vel", "speed", "rpm")),
    ("cmd", ("cmd", "command", "ref", "set", "target", "soll", "demand")),
    ("fb", ("act", "enc", "fb", "feedback", "pos", "ist", "meas")),
)
TIME_NAMES = ("t", "time", "times", "zeit", "timestamp", "sec", "seconds", "ms", "us")


def _tokens(name: str) -> list[str]:
    """``'X1_CommandPosition'`` -> ``['x', '1', 'command', 'position']``."""
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", name)
    spaced = re.sub(r"([A-Za-z])(\d)|(\d)([A-Za-z])", lambda m: " ".join(g for g in m.groups()
                                                                           if g), spaced)
    return [t for t in re.split(r"[^A-Za-z0-9]+", spaced.lower()) if t]


def guess_signal(name: str) -> tuple[str | None, str]:
    """The canonical signal a source name suggests, and why.

    The axis is a token ``x``, ``y`` or ``z``, or that letter starting or ending a token
    holding a role word (``xposr``, ``posx``); the role comes from the usual words:
    cmd/command/ref/set/target -> ``_cmd``; act/enc/fb/pos -> ``_fb``; cur/iq/torque ->
    ``_cur``; vel/speed -> ``_vel`` (with a command word: ``_vcmd``). A position or
    velocity word ending in ``r`` (``xposr``, Simulink's reference naming) is a command.

    Parameters
    ----------
    name : str
        A source name (column header, MATLAB path or ControlDesk block path).

    Returns
    -------
    (str or None, str)
        The canonical name, or None when the axis or the role is not clear, and a short
        reason for the commented line.
    """
    toks = _tokens(name)
    axes = set()
    words = [w for _, ws in ROLE_WORDS for w in ws]
    for t in toks:
        if t in ("x", "y", "z"):
            axes.add(t)
        elif len(t) > 1 and t[0] in "xyz" and any(t[1:].startswith(w) for w in words):
            axes.add(t[0])
        elif len(t) > 1 and t[-1] in "xyz" and any(t[:-1].endswith(w) for w in words):
            axes.add(t[-1])
    roles = []
    text = " ".join(toks)
    for role, words in ROLE_WORDS:
        if any(w in t for t in toks for w in words):
            roles.append(role)
    if re.search(r"(pos|vel|speed)r\b", text) and "cmd" not in roles:
        roles.insert(0, "cmd")
    if not roles:
        return None, "no usual word (cmd/ref/set/target, act/enc/fb/pos, cur/iq/torque, " \
                     "vel/speed)"
    if roles[0] == "cur":
        suffix = "cur"
    elif roles[0] == "vel":
        suffix = "vcmd" if "cmd" in roles else "vel"
    elif roles[0] == "cmd":
        suffix = "cmd"
    else:
        suffix = "fb"
    if len(axes) != 1:
        return None, f"looks like _{suffix} but the axis is unclear"
    return f"{axes.pop()}_{suffix}", "guessed from the name"


# ---- text files ----------------------------------------------------------------------
def _numeric(token: str, decimal: str) -> bool:
    tok = token.strip().strip('"')
    if decimal == ",":
        if "." in tok:
            return False
        tok = tok.replace(",", ".")
    try:
        return np.isfinite(float(tok))
    except ValueError:
        return False


def detect_layout(lines: list[str]) -> tuple[TextLayout, int, int] | None:
    """The layout of a delimited text file from its first lines.

    Parameters
    ----------
    lines : list of str
        The file's first lines (without line ends).

    Returns
    -------
    (TextLayout, int, int) or None
        The layout (``skip_rows`` = lines before the header or the first data row), the
        0-based index of the first data line and the number of columns; None if no
        delimiter gives a block of numeric rows of 1 column or more up to the last line.
    """
    comment = None
    for c in COMMENTS:
        if any(ln.lstrip().startswith(c) for ln in lines):
            comment = c
            break
    best = None
    for delim in DELIMITERS:
        for decimal in (".", ","):
            if decimal == "," and delim == ",":
                continue
            layout = TextLayout(delimiter=delim, decimal=decimal, comment=comment)
            rows = [(i, layout.split(ln)) for i, ln in enumerate(lines)
                    if not layout.is_skipped(ln)]
            if not rows:
                continue
            ncol = len(rows[-1][1])
            start = None
            count = 0
            for i, fields in reversed(rows):
                if len(fields) == ncol and all(_numeric(f, decimal) for f in fields):
                    start, count = i, count + 1
                else:
                    break
            if start is None or count < 2:
                continue
            score = (count, ncol, decimal == ".")
            if best is None or score > best[0]:
                best = (score, delim, decimal, start, ncol)
    if best is None:
        return None
    _, delim, decimal, start, ncol = best
    probe = TextLayout(delimiter=delim, decimal=decimal, comment=comment)
    prev = [i for i in range(start) if not probe.is_skipped(lines[i])]
    header = bool(prev) and len(probe.split(lines[prev[-1]])) == ncol
    pre = prev[:-1] if header else prev
    skip = pre[-1] + 1 if pre else 0
    used_comment = comment if any(probe.is_skipped(ln) and ln.strip() for ln in lines) else None
    layout = TextLayout(delimiter=delim, decimal=decimal, comment=used_comment, skip_rows=skip,
                        header=header)
    return layout, start, ncol


def _survey_text(p: Path, data: bytes) -> dict[str, Any] | None:
    if b"\0" in data[:65536]:
        return None
    try:
        text = data.decode("utf-8")
        encoding = "utf-8"
    except UnicodeDecodeError:
        text = data.decode("latin-1")
        encoding = "latin-1"
    lines = text.lstrip("\ufeff").split("\n")
    found = detect_layout(lines[:SAMPLE_LINES])
    if found is None:
        return None
    layout, start, ncol = found
    names = layout.split(first_rows(lines, layout)[0][1]) if layout.header else [None] * ncol
    rows = [layout.split(ln) for ln in lines[start:] if not layout.is_skipped(ln)]
    rows = [r for r in rows if len(r) == ncol]
    values = np.array([[layout.number(f) if _numeric(f, layout.decimal) else np.nan
                        for f in r] for r in rows[:SAMPLE_LINES]])
    columns = [_column_summary(c + 1, names[c], values[:, c]) for c in range(ncol)]
    delim = {"\t": "\\t"}.get(layout.delimiter, layout.delimiter)
    return {"path": str(p), "format": "text", "needs_map": True, "encoding": encoding,
            "layout": {"delimiter": layout.delimiter, "decimal": layout.decimal,
                       "comment": layout.comment, "skip_rows": layout.skip_rows,
                       "header": layout.header, "first_data_line": start + 1,
                       "delimiter_shown": delim},
            "rows": len(rows), "columns": columns}


def _column_summary(number: int, name: str | None, col: np.ndarray) -> dict[str, Any]:
    finite = col[np.isfinite(col)]
    return {"column": number, "name": name, "first": col[:5].tolist(),
            "min": float(finite.min()) if finite.size else None,
            "max": float(finite.max()) if finite.size else None,
            "increasing": bool(col.size > 1 and np.all(np.diff(col) > 0))}


# ---- MATLAB files --------------------------------------------------------------------
def _survey_mat(p: Path) -> dict[str, Any]:
    tree = mf.load(p)
    variables = []
    for where, node in mf.walk(tree):
        entry: dict[str, Any] = {"path": where, "what": mf.describe(node)}
        if isinstance(node, np.ndarray) and node.dtype.kind in "fiub" and node.size:
            arr = np.asarray(node, dtype=np.float64)
            entry["shape"] = list(node.shape)
            entry["first"] = arr.reshape(-1)[:5].tolist() if min(arr.shape) == 1 else \
                (arr[0, :8] if arr.shape[0] >= arr.shape[1] else arr[:8, 0]).tolist()
            if arr.ndim == 2 and 1 < min(arr.shape) <= 64:
                cols = arr if arr.shape[0] >= arr.shape[1] else arr.T
                entry["columns"] = [_column_summary(k + 1, None, cols[:, k])
                                    for k in range(cols.shape[1])]
        variables.append(entry)
    return {"path": str(p), "format": "mat", "needs_map": True, "variables": variables}


def survey(path: str | os.PathLike) -> dict[str, Any]:
    """What a file that needs a map holds (JSON-ready).

    Parameters
    ----------
    path : str or path-like
        The file (CSV/TSV text, MATLAB ``.mat`` or a ControlDesk capture).

    Returns
    -------
    dict
        ``path``, ``format`` (``"dspace"``, ``"mat"`` or ``"text"``), ``needs_map`` and
        ``signals`` (dSPACE; :func:`capture_info`), ``variables`` (MATLAB:
        ``path``, ``what``, ``shape``, ``first``) or ``layout``, ``rows`` and ``columns``
        (text: ``column``, ``name``, ``first``, ``min``, ``max``, ``increasing``).

    Raises
    ------
    UnknownFormatError
        Neither a MATLAB file nor delimited numeric text.
    """
    p = Path(path)
    with open(p, "rb") as fh:
        head = fh.read(1024)
    if head.startswith(b"MATLAB") or mf.is_hdf5(head) or p.suffix.lower() == ".mat":
        if _is_dspace(p):
            return capture_info(p)
        return _survey_mat(p)
    found = _survey_text(p, p.read_bytes())
    if found is None:
        raise UnknownFormatError("neither a log format dbbkit knows, nor a MATLAB file, nor "
                                 "delimited numeric text", path=p)
    return found


def capture_info(path: str | os.PathLike) -> dict[str, Any]:
    """The signals of a dSPACE ControlDesk capture, JSON-ready.

    Keys: ``path``, ``format`` (``"dspace"``), ``variable`` (the top-level struct),
    ``samples``, ``sample_period_s`` (median step of ``X.Data``), ``duration_s``, ``needs_map``
    (True) and ``signals``: a list of ``{"name", "unit", "samples", "min", "max",
    "x_index"}`` in capture order (names are cleaned block paths).

    Parameters
    ----------
    path : str or path-like
        The capture (``.mat``).

    Returns
    -------
    dict
        The keys above; times in s, values in the signals' own units.

    Raises
    ------
    LogParseError
        Not a ControlDesk capture (:func:`dbbkit.log.formats.dspace.capture`).
    """
    from dbbkit.log.formats.dspace import capture
    cap = capture(path)
    t = cap.times[0]
    steps = np.diff(t)
    signals = []
    for s in cap.signals:
        finite = s.data[np.isfinite(s.data)]
        signals.append({"name": s.name, "unit": s.unit, "samples": int(s.data.size),
                        "min": float(finite.min()) if finite.size else None,
                        "max": float(finite.max()) if finite.size else None,
                        "x_index": s.x_index})
    return {"path": str(path), "format": "dspace", "variable": cap.variable,
            "samples": int(t.size),
            "sample_period_s": float(np.median(steps)) if steps.size else None,
            "duration_s": float(t[-1] - t[0]) if t.size else 0.0,
            "needs_map": True, "signals": signals}


def _is_dspace(p: Path) -> bool:
    from dbbkit.log.formats import dspace
    with open(p, "rb") as fh:
        head = fh.read(65536)
    return dspace.sniff(head, p)


# ---- the starter map -----------------------------------------------------------------
def _toml_str(s: str) -> str:
    """A TOML basic string (JSON escapes are valid TOML ones for these characters)."""
    import json
    return json.dumps(s, ensure_ascii=False)


def _time_scale(name: str | None, values: dict[str, Any]) -> tuple[float, str]:
    toks = _tokens(name or "")
    if "ms" in toks:
        return 1e-3, "the name says ms"
    if "us" in toks:
        return 1e-6, "the name says us"
    first = values.get("first") or []
    step = float(np.median(np.diff(first))) if len(first) > 1 else 0.0
    if step >= 0.5:
        return 1e-3, f"unsure: steps of {step:g}, taken as ms"
    return 1.0, "seconds"


def _pick(guesses: list[tuple[str, str | None, str, str]]) -> list[tuple[str, str | None, str]]:
    """(source text, canonical or None, reason): a canonical name given twice is unsure."""
    counts = Counter(g[1] for g in guesses if g[1])
    out = []
    for src, canon, reason, _ in guesses:
        if canon and counts[canon] > 1:
            out.append((src, None, f"unsure: {canon}? (several sources look like {canon})"))
        else:
            out.append((src, canon, reason))
    return out


def suggest_map(info: dict[str, Any]) -> str:
    """A starter TOML column map for what :func:`survey` found.

    Sure guesses are map lines; unsure ones (unclear axis or role, or a canonical name
    two sources would take) and unnamed columns are commented lines to edit. The time
    base is the capture's own (dSPACE), a time-named or increasing first column, or a
    commented ``period_s``.

    Parameters
    ----------
    info : dict
        What :func:`survey` returned for the file.

    Returns
    -------
    str
        The TOML text, with a comment header naming the file.
    """
    name = Path(info["path"]).name
    fmt = info["format"]
    out = [f"# dbbkit column map for {name} (a starter: check every line, then", 
           f"#   dbbkit info {name} --map THIS.toml   and   dbbkit analyze {name} --map THIS.toml)"]
    guesses: list[tuple[str, str | None, str, str]] = []
    time_lines: list[str] = []
    if fmt == "dspace":
        out.append('format = "dspace"')
        sigs = [s["name"] for s in info["signals"]]
        for s in info["signals"]:
            src = _short_dspace_name(s["name"], sigs)
            canon, reason = guess_signal(s["name"].split("/", 1)[-1])
            rng = f"{_g(s['min'])} .. {_g(s['max'])}"
            guesses.append((_toml_str(src), canon, f"{reason}; {rng} {s['unit']}".rstrip(), ""))
        time_lines.append("# time: the capture's X.Data (give [time] only to override)")
    elif fmt == "mat":
        out.append('format = "mat"')
        tvar = None
        vectors = [v for v in info["variables"] if "shape" in v]
        lengths = Counter(max(v["shape"]) for v in vectors if min(v["shape"]) == 1
                          and max(v["shape"]) > 1)
        n = lengths.most_common(1)[0][0] if lengths else None
        for v in vectors:
            shape = v["shape"]
            leaf = re.split(r"[.(){}]", v["path"])
            label = [x for x in leaf if x and not x.isdigit()][-1]
            if min(shape) == 1 and max(shape) == n:
                if tvar is None and label.lower() in TIME_NAMES:
                    tvar = v
                    continue
                inner = v["path"].split(".", 1)[-1]   # the top-level name says little
                canon, reason = guess_signal(inner)
                guesses.append((_toml_str(v["path"]), canon, f"{reason}; {v['what']}", ""))
            elif len(shape) == 2 and min(shape) > 1 and "columns" in v:
                note = "" if shape[0] >= shape[1] else "; stored one signal per row (transposed)"
                for c in v["columns"]:
                    src = f"{{ source = {_toml_str(v['path'])}, column = {c['column']} }}"
                    if c["column"] == 1 and tvar is None and c["increasing"]:
                        time_lines.append(f"column = {src}   # unsure: increasing, is it the "
                                          f"time [s]?{note}")
                        tvar = v
                        continue
                    guesses.append((src, None, f"column {c['column']} of {mf.dims(shape)}: "
                                    f"{_g(c['min'])} .. {_g(c['max'])}{note}", ""))
        if tvar is not None and not time_lines:
            time_lines.append(f"column = {_toml_str(tvar['path'])}")
    else:
        lay = info["layout"]
        suffix = Path(info["path"]).suffix.lower()
        tsv = lay["delimiter"] == "\t" and suffix in (".tsv", ".tab")
        out.append('format = "tsv"' if tsv else 'format = "csv"')
        out.append("[read]")
        out.append(f"delimiter = {_toml_str(lay['delimiter'])}")
        if lay["decimal"] != ".":
            out.append(f"decimal = {_toml_str(lay['decimal'])}")
        if lay["comment"]:
            out.append(f"comment = {_toml_str(lay['comment'])}")
        if lay["skip_rows"]:
            out.append(f"skip_rows = {lay['skip_rows']}")
        if not lay["header"]:
            out.append("header = false")
        named = [c for c in info["columns"] if c["increasing"] and c["name"] is not None
                 and _tokens(c["name"])[:1] and _tokens(c["name"])[0] in TIME_NAMES]
        first_col = info["columns"][0] if info["columns"] else None
        tcol = named[0] if named else (first_col if first_col and first_col["increasing"]
                                       else None)
        for c in info["columns"]:
            if c is tcol:
                continue
            label = c["name"]
            src = _toml_str(label) if label is not None else f"{{ column = {c['column']} }}"
            firsts = ", ".join(_g(x) for x in c["first"][:3])
            if label is None:
                guesses.append((src, None, f"column {c['column']}: {firsts}, ...", ""))
            else:
                canon, reason = guess_signal(label)
                guesses.append((src, canon, f"{reason}; {firsts}, ...", ""))
        if tcol is not None:
            scale, why = _time_scale(tcol["name"], tcol)
            src = _toml_str(tcol["name"]) if tcol["name"] is not None else \
                f"{{ column = {tcol['column']} }}"
            unsure = "" if named or tcol["name"] is None else \
                "   # unsure: an increasing first column; is it the time?"
            time_lines.append(f"column = {src}{unsure}")
            if scale != 1.0:
                time_lines.append(f"scale = {scale:g}   # {why}")
    out.append("")
    out.append("[time]")
    if time_lines:
        out.extend(time_lines)
    else:
        out.append("# period_s = 0.001   # unsure: no time found; set the sample period [s]")
    out.append("")
    out.append("[columns]   # canonical = source; add scale = ... to convert to mm, rpm, A")
    if any(canon is None for _, canon, _ in _pick(guesses)):
        out.append("# '# ?_? = ...' lines are unsure: put a canonical name (x_cmd, x_fb, x_vcmd,")
        out.append("# x_vel, x_cur, y_..., z_...) in place of ?_? and remove the '# '")
    for src, canon, reason in _pick(guesses):
        if canon:
            out.append(f"{canon} = {src}   # {reason}")
        else:
            out.append(f"# ?_? = {src}   # {reason}")
    out.append("")
    out.append("[metadata]")
    out.append('# test = "circle"          # circle, line, path, sweep, prbs, chirp, other')
    out.append('# direction = "ccw"        # ccw or cw')
    out.append("# feed_mm_min = 3000")
    out.append("# radius_mm = 50")
    return "\n".join(out) + "\n"


def _g(v: Any) -> str:
    return "-" if v is None else f"{v:.6g}"


def _short_dspace_name(full: str, names: list[str]) -> str:
    """The shortest name :func:`~dbbkit.log.formats.dspace.find_signal` resolves to
    ``full``: the block name, else a trailing part, else the full path."""
    low = [n.lower().split("/") for n in names]
    parts = full.split("/")
    if len(parts) >= 2:
        block = parts[-2].lower()
        if sum(1 for q in low if len(q) >= 2 and q[-2] == block) == 1 and \
                not any(q[-1] == block for q in low):
            return parts[-2]
    for k in range(1, len(parts) + 1):
        tail = [x.lower() for x in parts[-k:]]
        if sum(1 for q in low if q[-k:] == tail) == 1:
            return "/".join(parts[-k:])
    return full


def suggest_for(path: str | os.PathLike) -> tuple[str, str]:
    """The starter map for ``path`` and a one-line note on it (for standard error).

    Parameters
    ----------
    path : str or path-like
        The data file.

    Returns
    -------
    (str, str)
        The starter TOML map and the note.

    Raises
    ------
    UsageError
        The file is a log dbbkit reads without a map.
    UnknownFormatError
        Nothing a map could name was found.
    """
    from dbbkit.errors import UsageError
    from dbbkit.log.registry import sniff_format
    p = Path(path)
    try:
        fmt = sniff_format(p)
    except UnknownFormatError as exc:
        try:
            info = survey(p)
        except UnknownFormatError:
            raise exc from None
    else:
        if fmt.name != "dspace":
            raise UsageError(f"a {fmt.name} log: dbbkit reads it as it is, it needs no map",
                             path=p)
        info = survey(p)
    text = suggest_map(info)
    lines = text.splitlines()
    sure = sum(1 for ln in lines if re.match(r"^[xyz]_\w+ = ", ln))
    unsure = sum(1 for ln in lines if ln.startswith("# ?_? = "))
    note = (f"dbbkit: suggested a map for {p.name}: {sure} signal(s) named, {unsure} left "
            f"as comments; edit it, then check with 'dbbkit info {p.name} --map my.toml'")
    return text, note
