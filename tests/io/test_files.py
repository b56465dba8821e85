"""ninet.io.files.check_output_file: an output path is refused before any work, and nothing is created."""

import os

import pytest

from ninet.errors import DataError
from ninet.io.files import atomic_write, check_output_file

PLY = (".ply", ".pcd")


def _refused(path, *words) -> str:
    with pytest.raises(DataError) as info:
        check_output_file(path, PLY, "point-cloud")
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    for word in words:
        assert word in message, message
    return message


def test_accepted_paths_are_returned_and_nothing_is_created(tmp_path):
    for path in (tmp_path / "c.ply", tmp_path / "C.PCD", tmp_path / "new" / "deeper" / "c.ply"):
        assert check_output_file(str(path), PLY, "point-cloud") == path
    (tmp_path / "old.ply").write_text("old")
    assert check_output_file(tmp_path / "old.ply", PLY, "point-cloud") == tmp_path / "old.ply"  # replaced later
    assert sorted(os.listdir(tmp_path)) == ["old.ply"]
    # what it accepts, atomic_write can write
    atomic_write(tmp_path / "new" / "deeper" / "c.ply", lambda tmp: tmp.write_text("cloud"))
    assert (tmp_path / "new" / "deeper" / "c.ply").read_text() == "cloud"


def test_refused_paths(tmp_path):
    _refused(tmp_path / "c.obj", "unsupported point-cloud extension '.obj'; supported: .ply, .pcd")
    _refused(tmp_path / "c", "extension (none)")
    (tmp_path / "folder.ply").mkdir()
    _refused(tmp_path / "folder.ply", "is a folder")
    (tmp_path / "file").write_text("x")
    _refused(tmp_path / "file" / "c.ply", f"{tmp_path / 'file'} is a file, not a folder")
    _refused(tmp_path / "file" / "a" / "b" / "c.ply", f"{tmp_path / 'file'} is a file, not a folder")
    assert sorted(os.listdir(tmp_path)) == ["file", "folder.ply"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only folder")
def test_unwritable_folder(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        _refused(locked / "c.ply", f"the folder {locked} is not writable")
        _refused(locked / "sub" / "c.ply", f"the folder {locked} is not writable")
    finally:
        locked.chmod(0o755)
