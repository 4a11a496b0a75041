"""The README and docs/ name only import paths that exist.

Every dotted ``dbbkit.x.y`` name and every ``from dbbkit... import a, b`` line of
``README.md`` and ``docs/*.md`` must resolve (module, then attributes). Names that are
not Python (the MCAP schema and metadata keys of docs/formats.md) are listed here.
"""
from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: dotted names in the docs that are not Python objects (MCAP schema and metadata names)
NOT_PYTHON = {"dbbkit.SampleBlock", "dbbkit.Sample", "dbbkit.format", "dbbkit.samples",
              "dbbkit.columns", "dbbkit.unit"}

_DOTTED = re.compile(r"\bdbbkit(?:\.[A-Za-z_]\w*)+")
_IMPORT = re.compile(r"^\s*from (dbbkit[\w.]*) import \(?([\w, ]+)\)?", re.M)


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


def _references(text: str) -> set[str]:
    found = {m.group(0).rstrip(".") for m in _DOTTED.finditer(text)}
    for m in _IMPORT.finditer(text):
        found |= {f"{m.group(1)}.{n.strip()}" for n in m.group(2).split(",") if n.strip()}
    return found - NOT_PYTHON


def test_the_docs_exist():
    assert (ROOT / "README.md").is_file()
    assert len(FILES) > 5


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_every_dbbkit_name_in_the_docs_resolves(path):
    missing = sorted(d for d in _references(path.read_text(encoding="utf-8"))
                     if not _resolves(d))
    assert not missing, f"{path.name} names what dbbkit does not have: {missing}"


def test_the_reference_check_can_fail():
    assert _resolves("dbbkit.dbb.iso230_4.minimum_zone")
    assert not _resolves("dbbkit.dbb.iso230_4.no_such_function")
    assert _references("see `dbbkit.sim.replay.replay_to_folder`\nfrom dbbkit.batch import "
                       "run_batch, BatchResult\n") == {
        "dbbkit.sim.replay.replay_to_folder", "dbbkit.batch", "dbbkit.batch.run_batch",
        "dbbkit.batch.BatchResult"}
