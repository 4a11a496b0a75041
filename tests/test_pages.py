"""dbbkit._pages: no huge-page advice inside the block, the previous state after it, and a
user's NUMPY_MADVISE_HUGEPAGE left alone."""
import os

import pytest

from dbbkit import _pages

ma = _pages._multiarray()


@pytest.mark.parametrize("before", [True, False])
def test_no_advice_inside_and_the_previous_setting_after(monkeypatch, before):
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    old = ma._set_madvise_hugepage(before)
    try:
        with _pages.no_hugepage_advice():
            assert ma._get_madvise_hugepage() is False
            assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "0"  # for spawned workers
        assert ma._get_madvise_hugepage() is before
        assert "NUMPY_MADVISE_HUGEPAGE" not in os.environ
    finally:
        ma._set_madvise_hugepage(old)


def test_a_users_setting_is_kept(monkeypatch):
    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")
    old = ma._set_madvise_hugepage(True)
    try:
        with _pages.no_hugepage_advice():
            assert ma._get_madvise_hugepage() is True
            assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "1"
        assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "1"
    finally:
        ma._set_madvise_hugepage(old)


def test_the_command_line_runs_without_advice(monkeypatch):
    """A `dbbkit` command runs inside the block (seen from the command's own code)."""
    import argparse

    from dbbkit import cli
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    seen = []

    def command(args):
        seen.append(ma._get_madvise_hugepage())
        return 0

    class Parser:
        def parse_args(self, argv):
            return argparse.Namespace(func=command, debug=False)
    monkeypatch.setattr(cli, "build_parser", Parser)
    assert cli.main(["anything"]) == 0
    assert seen == [False]
