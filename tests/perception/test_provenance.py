"""Tests of the code-version record of generated data and trained models."""

from perception import provenance
from perception.provenance import code_version, describe


def test_the_checkout_reports_its_commit_and_the_installed_version():
    version = code_version()
    assert version["version"]  # rtff is installed in the environment the tests run in
    if version["commit"] is not None:  # a git checkout (not an unpacked source tree)
        assert len(version["commit"]) == 40 and isinstance(version["dirty"], bool)


def test_describe_names_the_commit_and_uncommitted_changes():
    assert describe({"commit": "0123456789abcdef0123", "dirty": False}) == "commit 0123456789ab"
    assert describe({"commit": "0123456789abcdef", "dirty": True}).endswith(
        "(with uncommitted changes)"
    )
    assert describe(None) == describe({"commit": None}) == "not recorded"


def test_without_git_the_commit_is_not_recorded(monkeypatch):
    def no_git(*args):
        raise OSError("git not found")

    monkeypatch.setattr(provenance, "_git", no_git)
    code_version.cache_clear()
    try:
        assert code_version()["commit"] is None
    finally:
        code_version.cache_clear()
