"""Atomic writes and manifest-committed file sets: what a reader sees after any interruption."""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybrid_deepc.errors import CacheError
from hybrid_deepc.io import (
    MANIFEST_NAME,
    TEMPORARY_SUFFIX,
    atomic_write,
    commit_files,
    open_commit,
    sha256_file,
)

names = st.text(alphabet="abcdefgh", min_size=1, max_size=6).map(lambda s: s + ".bin")
file_sets = st.dictionaries(names, st.binary(max_size=300), min_size=1, max_size=4)


def test_atomic_write_replaces_the_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "table.npz"
    atomic_write(target, lambda handle: np.savez(handle, x=np.arange(3.0)))
    with np.load(target) as archive:
        np.testing.assert_array_equal(archive["x"], [0.0, 1.0, 2.0])
    atomic_write(target, "text")
    assert target.read_text() == "text"
    assert [p.name for p in target.parent.iterdir()] == ["table.npz"]


def test_atomic_write_interrupted_keeps_the_old_file(tmp_path: Path) -> None:
    target = atomic_write(tmp_path / "plan.json", b"old")

    def interrupted(handle: object) -> None:
        handle.write(b"half")  # type: ignore[attr-defined]
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, interrupted)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["plan.json"]


@given(file_sets, file_sets)
def test_a_commit_cut_before_its_manifest_leaves_the_previous_one(
    old: dict[str, bytes], new: dict[str, bytes]
) -> None:
    with tempfile.TemporaryDirectory() as folder:
        commit_files(folder, old, 3, {"cycles": 1})
        for name, data in new.items():  # the temporary files of the next commit, then the kill
            (Path(folder) / (name + TEMPORARY_SUFFIX)).write_bytes(data)
        manifest = open_commit(folder, 3)
        assert manifest["cycles"] == 1
        for name, data in old.items():
            assert (Path(folder) / name).read_bytes() == data


@given(file_sets, file_sets, st.data())
def test_a_commit_cut_after_its_manifest_is_rolled_forward(
    old: dict[str, bytes], new: dict[str, bytes], data: st.DataObject
) -> None:
    with tempfile.TemporaryDirectory() as folder:
        commit_files(folder, old, 3)
        for name, content in new.items():
            (Path(folder) / (name + TEMPORARY_SUFFIX)).write_bytes(content)
        files = {
            name: {"sha256": hashlib.sha256(c).hexdigest(), "bytes": len(c)}
            for name, c in new.items()
        }
        (Path(folder) / MANIFEST_NAME).write_text(json.dumps({"schema_version": 3, "files": files}))
        renamed = data.draw(st.sets(st.sampled_from(sorted(new))), label="renamed before the kill")
        for name in renamed:
            (Path(folder) / (name + TEMPORARY_SUFFIX)).replace(Path(folder) / name)
        open_commit(folder, 3)
        for name, content in new.items():
            assert (Path(folder) / name).read_bytes() == content
            assert not (Path(folder) / (name + TEMPORARY_SUFFIX)).exists()


@given(file_sets, st.data())
def test_a_cut_or_altered_file_is_named(files: dict[str, bytes], data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as folder:
        commit_files(folder, files, 1)
        name = data.draw(st.sampled_from(sorted(files)), label="damaged file")
        content = files[name]
        damaged = data.draw(
            st.one_of(
                st.integers(0, max(len(content) - 1, 0)).map(lambda n: content[:n]),
                st.binary(min_size=1, max_size=10).map(lambda extra: content + extra),
            ).filter(lambda d: d != content),
            label="damaged content",
        )
        (Path(folder) / name).write_bytes(damaged)
        with pytest.raises(CacheError, match=f"{name} does not match its SHA-256") as caught:
            open_commit(folder, 1)
        assert caught.value.path == Path(folder) / name


@pytest.mark.parametrize(
    ("manifest", "message"),
    [
        (None, "manifest.json is missing"),
        ("", "manifest.json is unreadable"),
        ('{"schema_version": 1, "fi', "manifest.json is unreadable"),
        ("[1, 2]", "is not a manifest"),
        ('{"schema_version": 0, "files": {}}', "schema version 0, this version reads 1"),
    ],
)
def test_a_missing_or_damaged_manifest_is_named(
    tmp_path: Path, manifest: str | None, message: str
) -> None:
    commit_files(tmp_path, {"a.csv": b"1,2\n"}, 1)
    path = tmp_path / MANIFEST_NAME
    path.unlink() if manifest is None else path.write_text(manifest)
    with pytest.raises(CacheError, match=message) as caught:
        open_commit(tmp_path, 1)
    assert caught.value.path == path


def test_sha256_file_matches_hashlib(tmp_path: Path) -> None:
    content = bytes(range(256)) * 5000  # more than one read block
    (tmp_path / "f").write_bytes(content)
    assert sha256_file(tmp_path / "f") == hashlib.sha256(content).hexdigest()
