"""The public API: ``dbbkit.__all__`` resolves, and every public callable is documented.

The numpydoc check walks every ``dbbkit`` module whose name has no part starting with
``_`` (plus the private modules in ``DOCUMENTED_PRIVATE_MODULES``, whose names the other
modules import) and checks each public callable *defined there*:

* module-level functions and classes whose names do not start with ``_``;
* the public methods, static methods and class methods that a public class defines in
  its own body (inherited and dunder methods are not checked again);
* properties (``property`` and ``functools.cached_property``).

Each needs a summary line. A function or method with parameters (``self``/``cls``
excepted) has a ``Parameters`` (or ``Other Parameters``) section naming every one of them,
and nothing else (``*args``/``**kwargs`` are named as such, with or without the stars).
A function that returns something (a return annotation other than ``None``; without an
annotation, a ``return`` with a value in its body) has a ``Returns`` section, or
``Yields`` for a generator. A dataclass has an ``Attributes`` section naming every field;
another class that defines its own ``__init__`` documents its parameters under
``Parameters`` in the class docstring (numpydoc's convention). Properties need only a
summary. The docstring is parsed by numpydoc's own parser (``numpydoc.docscrape``), so a
misspelt section heading fails too.

Exception classes of ``dbbkit/errors.py`` that do not define ``__init__`` share their
constructor's documentation with :class:`dbbkit.errors.DbbkitError`: they need only their
own summary line saying when they are raised.

``EXEMPT`` lists what is still undocumented, as module -> names (``"Class.method"`` for a
method, ``"*"`` for a whole module). It only shrinks: a test fails when an exempted name no
longer exists or is now documented, so remove the name from the list when you document it.
Never add to it; document the new callable instead.
"""
from __future__ import annotations

import ast
import dataclasses
import functools
import importlib
import inspect
import pkgutil
import textwrap
import warnings

import pytest
from numpydoc.docscrape import NumpyDocString

import dbbkit

PUBLIC = [n for n in dbbkit.__all__ if n != "__version__"]

#: private modules whose public names other modules use; they are checked like public ones
DOCUMENTED_PRIVATE_MODULES = ("dbbkit._io", "dbbkit._record")

#: module -> names still undocumented ("Class.method" for methods, "*" for the whole module).
#: It only shrinks.
EXEMPT: dict[str, tuple[str, ...]] = {}


def _module_names() -> list[str]:
    names = []
    for info in pkgutil.walk_packages(dbbkit.__path__, "dbbkit."):
        parts = info.name.split(".")[1:]
        if not any(p.startswith("_") for p in parts) or info.name in DOCUMENTED_PRIVATE_MODULES:
            names.append(info.name)
    return sorted(names)


MODULES = _module_names()


# ---------------------------------------------------------------- what a docstring says

def _parse(doc: str | None) -> tuple[NumpyDocString | None, list[str]]:
    """The parsed docstring and the problems met while parsing it."""
    if not doc or not doc.strip():
        return None, ["no docstring"]
    problems = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            parsed = NumpyDocString(inspect.cleandoc(doc))
        except Exception as exc:  # numpydoc raises ValueError on a malformed section
            return None, [f"numpydoc cannot parse it: {exc}"]
    for w in caught:
        problems.append(f"numpydoc: {w.message}")
    if not "".join(parsed["Summary"]).strip():
        problems.append("no summary line")
    return parsed, problems


def _documented_names(parsed: NumpyDocString, *sections: str) -> set[str]:
    names = set()
    for section in sections:
        for entry in parsed[section]:
            for name in entry.name.split(","):
                name = name.strip()
                if name:
                    names.add(name.lstrip("*"))
    return names


def _returns_something(func) -> tuple[bool, bool]:
    """(returns a value, is a generator) from the annotation, else from the source."""
    is_generator = inspect.isgeneratorfunction(func)
    annotation = inspect.signature(func).return_annotation
    if annotation is not inspect.Signature.empty:
        return annotation not in (None, "None", type(None)), is_generator
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    except (OSError, TypeError, SyntaxError):
        return False, is_generator
    body = tree.body[0]

    def walk(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda,
                                  ast.ClassDef)):
                continue
            yield child
            yield from walk(child)

    returns = any(isinstance(n, ast.Return) and n.value is not None
                  and not (isinstance(n.value, ast.Constant) and n.value.value is None)
                  for n in walk(body))
    return returns, is_generator


def _function_problems(func, *, drop_first: bool) -> list[str]:
    func = inspect.unwrap(func)
    parsed, problems = _parse(func.__doc__)
    if parsed is None:
        return problems
    params = list(inspect.signature(func).parameters.values())
    if drop_first and params:
        params = params[1:]
    wanted = {p.name for p in params}
    documented = _documented_names(parsed, "Parameters", "Other Parameters")
    if wanted and not parsed["Parameters"] and not parsed["Other Parameters"]:
        problems.append("no Parameters section")
    else:
        missing = [p.name for p in params if p.name not in documented]
        if missing:
            problems.append(f"Parameters lacks {', '.join(missing)}")
    extra = sorted(documented - wanted)
    if extra:
        problems.append(f"Parameters names {', '.join(extra)}, not parameters")
    returns, is_generator = _returns_something(func)
    if is_generator and not parsed["Yields"]:
        problems.append("no Yields section")
    elif returns and not is_generator and not parsed["Returns"]:
        problems.append("no Returns section")
    return problems


def _class_problems(module, cls) -> list[str]:
    own_doc = cls.__dict__.get("__doc__")
    if dataclasses.is_dataclass(cls):
        parsed, problems = _parse(own_doc)
        if parsed is None:
            return problems
        documented = _documented_names(parsed, "Attributes")
        fields = [f.name for f in dataclasses.fields(cls) if not f.name.startswith("_")]
        if fields and not parsed["Attributes"]:
            problems.append("dataclass without an Attributes section")
        else:
            missing = [f for f in fields if f not in documented]
            if missing:
                problems.append(f"Attributes lacks {', '.join(missing)}")
        extra = sorted(n for n in documented if n not in fields and not hasattr(cls, n))
        if extra:
            problems.append(f"Attributes names {', '.join(extra)}, not attributes")
        return problems
    if (module.__name__ == "dbbkit.errors" and issubclass(cls, BaseException)
            and "__init__" not in cls.__dict__):
        # shares DbbkitError's constructor documentation; needs its own summary
        return _parse(own_doc)[1]
    parsed, problems = _parse(own_doc)
    if parsed is None:
        return problems
    init = cls.__dict__.get("__init__")
    if inspect.isfunction(init):
        params = list(inspect.signature(init).parameters.values())[1:]
        documented = _documented_names(parsed, "Parameters", "Other Parameters")
        if params and not parsed["Parameters"] and not parsed["Other Parameters"]:
            problems.append("defines __init__ but has no Parameters section")
        else:
            missing = [p.name for p in params if p.name not in documented]
            if missing:
                problems.append(f"Parameters lacks {', '.join(missing)}")
        extra = sorted(documented - {p.name for p in params})
        if extra:
            problems.append(f"Parameters names {', '.join(extra)}, not parameters")
    return problems


def _members(module) -> dict[str, list[str]]:
    """Public name (``Class.method`` for methods) -> its documentation problems."""
    found: dict[str, list[str]] = {}
    for name, obj in vars(module).items():
        if name.startswith("_"):
            continue
        if hasattr(obj, "py_func"):  # a numba dispatcher: check the Python function
            obj = obj.py_func
        if getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isfunction(obj):
            found[name] = _function_problems(obj, drop_first=False)
        elif inspect.isclass(obj):
            found[name] = _class_problems(module, obj)
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                qual = f"{name}.{attr}"
                if isinstance(member, property):
                    found[qual] = _parse(member.fget.__doc__ if member.fget else None)[1]
                elif isinstance(member, functools.cached_property):
                    found[qual] = _parse(member.func.__doc__)[1]
                elif isinstance(member, staticmethod):
                    found[qual] = _function_problems(member.__func__, drop_first=False)
                elif isinstance(member, classmethod):
                    found[qual] = _function_problems(member.__func__, drop_first=True)
                elif inspect.isfunction(member):
                    found[qual] = _function_problems(member, drop_first=True)
    return found


# ---------------------------------------------------------------- the tests

@pytest.mark.parametrize("name", PUBLIC)
def test_public_name_resolves(name):
    assert getattr(dbbkit, name) is not None


#: each CLI subcommand -> the library calls it makes (all exported from ``dbbkit``)
CLI_FUNCTIONS = {
    "info": ("file_info", "format_info"),
    "convert": ("read_log", "write_log"),
    "analyze": ("analyze", "analyze_details", "pair_directions", "format_summary",
                "feed_sweep", "format_feed_sweep", "analyze_ballbar", "load_ballbar_test",
                "read_capture", "format_fusion", "render_report", "render_ballbar_report"),
    "identify": ("identify", "format_identification"),
    "design": ("design", "load_profile", "format_design"),
    "simulate": ("simulate", "load_profile", "write_log"),
    "replay": ("replay", "replay_to_folder", "format_comparison"),
    "tune": ("tune", "load_design", "TuningSpace", "TuningConstraints", "format_tuning"),
    "report": ("render_report", "render_ballbar_report"),
    "batch": ("run_batch", "format_batch"),
    "pipeline": ("run_pipeline",),
}


def test_what_the_cli_does_is_exported():
    import argparse

    from dbbkit.cli import build_parser
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == set(CLI_FUNCTIONS), "a subcommand is missing from CLI_FUNCTIONS"
    for command, names in CLI_FUNCTIONS.items():
        for name in names:
            assert name in dbbkit.__all__, (command, name)
            assert callable(getattr(dbbkit, name)), (command, name)


def test_the_walk_finds_every_module_and_the_exemptions_name_real_ones():
    assert len(MODULES) > 80
    for required in ("dbbkit.cli", "dbbkit.dbb.iso230_4", "dbbkit.log.formats.mcapfmt",
                     "dbbkit._io"):
        assert required in MODULES
    stale = sorted(set(EXEMPT) - set(MODULES))
    assert not stale, f"EXEMPT names modules that do not exist (remove them): {stale}"


@pytest.mark.parametrize("module_name", MODULES)
def test_every_public_callable_has_a_numpydoc_docstring(module_name):
    module = importlib.import_module(module_name)
    members = _members(module)
    exempt = EXEMPT.get(module_name, ())
    errors = []
    if "*" in exempt:
        if not any(members.values()):
            errors.append(f"{module_name} is exempt as a whole but fully documented: "
                          f"remove it from EXEMPT")
    else:
        for name in exempt:
            if name not in members:
                errors.append(f"{name}: exempt but no longer exists: remove it from EXEMPT")
            elif not members[name]:
                errors.append(f"{name}: exempt but now documented: remove it from EXEMPT")
        for name, problems in sorted(members.items()):
            if problems and name not in exempt:
                errors.append(f"{name}: {'; '.join(problems)}")
    assert not errors, f"{module_name}:\n  " + "\n  ".join(errors)


# ---------------------------------------------------------------- the checker itself

def _good(radius_mm: float, *values, scale=1.0, **options) -> float:
    """Scale a radius.

    Parameters
    ----------
    radius_mm : float
        Radius [mm].
    *values : float
        Ignored.
    scale : float
        Factor.
    **options
        Ignored.

    Returns
    -------
    float
        The scaled radius [mm].
    """
    return radius_mm * scale


def _no_returns(radius_mm):
    """Scale a radius.

    Parameters
    ----------
    radius_mm : float
        Radius [mm].
    """
    return radius_mm


def _stale_and_missing(a, b) -> None:
    """Do nothing.

    Parameters
    ----------
    a, c : float
        Two numbers.
    """


def _generator(n: int):
    """Count.

    Parameters
    ----------
    n : int
        How far.

    Returns
    -------
    int
        Wrong section for a generator.
    """
    yield from range(n)


def _bad_heading(n: int) -> None:
    """Count.

    Paramters
    ---------
    n : int
        How far.
    """


@dataclasses.dataclass(frozen=True)
class _Record:
    """A record.

    Attributes
    ----------
    x_mm : float
        Position [mm].
    """

    x_mm: float
    y_mm: float


def test_the_checker_flags_what_it_should():
    assert _function_problems(_good, drop_first=False) == []
    assert _function_problems(_no_returns, drop_first=False) == ["no Returns section"]
    assert _function_problems(_stale_and_missing, drop_first=False) == [
        "Parameters lacks b", "Parameters names c, not parameters"]
    assert _function_problems(_generator, drop_first=False) == ["no Yields section"]
    assert any("Paramters" in p for p in _function_problems(_bad_heading, drop_first=False))
    assert _class_problems(dbbkit, _Record) == ["Attributes lacks y_mm"]
    assert _function_problems(lambda x: x, drop_first=False) == ["no docstring"]
