"""The public API: everything in ``dbbkit.__all__`` resolves and is documented."""
import inspect

import pytest

import dbbkit

PUBLIC = [n for n in dbbkit.__all__ if n != "__version__"]


@pytest.mark.parametrize("name", PUBLIC)
def test_public_name_resolves_and_has_numpydoc_sections(name):
    obj = getattr(dbbkit, name)
    doc = inspect.getdoc(obj) or ""
    if inspect.isclass(obj):
        assert "Attributes" in doc or "Parameters" in doc, name
    else:
        assert "Parameters" in doc and "Returns" in doc, name


def test_what_the_cli_does_is_exported():
    for name in ("read_log", "write_log", "file_info", "analyze", "analyze_details",
                 "pair_directions", "identify", "design", "simulate", "replay",
                 "replay_to_folder", "render_report", "run_batch", "run_pipeline"):
        assert name in dbbkit.__all__, name
