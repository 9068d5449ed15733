"""Atomic writes: the whole file or the old one, and the permissions a plain open() would give."""

from __future__ import annotations

import os
import stat

import pytest

from scanplan.errors import ScanplanError
from scanplan.files import write_atomic


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    yield
    os.umask(old)


@pytest.mark.skipif(os.name != "posix", reason="POSIX permission bits")
def test_new_file_gets_the_umask_mode_like_open(tmp_path, umask_027):
    ours, plain = tmp_path / "ours.json", tmp_path / "plain.json"
    write_atomic(ours, "{}")
    with open(plain, "w") as fh:
        fh.write("{}")
    assert stat.S_IMODE(os.stat(ours).st_mode) == stat.S_IMODE(os.stat(plain).st_mode) == 0o640
    assert ours.read_text() == "{}"


@pytest.mark.skipif(os.name != "posix", reason="POSIX permission bits")
def test_replaced_file_keeps_its_mode(tmp_path, umask_027):
    target = tmp_path / "plan.json"
    target.write_text("old")
    os.chmod(target, 0o604)
    write_atomic(target, [b"new ", b"content"])
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o604
    assert target.read_text() == "new content"
    assert os.listdir(tmp_path) == ["plan.json"]


def test_failed_write_leaves_the_target_and_no_temporary(tmp_path):
    target = tmp_path / "plan.json"
    target.write_text("old")

    def chunks():
        yield b"partial"
        raise OSError(28, "No space left on device")

    with pytest.raises(ScanplanError, match="plan.json: cannot write the file: No space left"):
        write_atomic(target, chunks())
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["plan.json"]
    with pytest.raises(ScanplanError, match="cannot write into"):
        write_atomic(tmp_path / "missing" / "plan.json", "{}")
