"""Files that are never half written: atomic writes and manifest-committed file sets.

Every cache or dataset the project writes goes through this module:

* :func:`atomic_write` writes one file under a temporary name in the same
  folder, flushes and fsyncs it, renames it over the target and fsyncs the
  folder: a reader sees the old file or the new one, never a mix, whatever
  kills the writer (SIGINT, SIGKILL, power loss).
* :func:`commit_files` replaces a *set* of files of one folder together. The
  new contents are written to ``<name>.tmp`` and fsynced first; then the
  manifest (``manifest.json``: the schema version, the SHA-256 and size of
  every file, and the caller's summary) is written atomically, which is the
  commit point; then each ``<name>.tmp`` is renamed over ``<name>``. A writer
  killed before the manifest leaves the previous commit (the stray ``.tmp``
  files are ignored); killed after it, the renames are rolled forward by the
  next :func:`open_commit`.
* :func:`open_commit` reads and verifies a committed folder: the manifest
  parses, its schema version is the expected one, and every file has the
  recorded checksum (after rolling a finished commit forward). Anything else
  raises :class:`~hybrid_deepc.errors.CacheError` naming the file, so a cache
  can be warned about once (:func:`warn_recompute`) and recomputed.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

from hybrid_deepc.errors import CacheError

MANIFEST_NAME = "manifest.json"
TEMPORARY_SUFFIX = ".tmp"

#: What :func:`atomic_write` accepts: the bytes, or a function writing them to a binary handle.
Content = bytes | Callable[[IO[bytes]], object]


class CacheWarning(UserWarning):
    """A cached file was unreadable or stale and is being recomputed."""


def sha256_bytes(data: bytes) -> str:
    """SHA-256 of ``data`` (hex)."""
    return hashlib.sha256(data).hexdigest()


def fingerprint(value: object, digits: int = 16) -> str:
    """Content address of a JSON-ready ``value``: the SHA-256 of its canonical JSON.

    Canonical: keys sorted, the default separators, so equal values (dicts in
    any key order, tuples and lists alike) have equal fingerprints. The key of
    a sweep cell and the folder of a cached dataset are fingerprints.

    Parameters
    ----------
    value : object
        Anything :func:`json.dumps` writes.
    digits : int
        Hex digits kept (the first ones; 16 by default).

    Returns
    -------
    str
    """
    return sha256_bytes(json.dumps(value, sort_keys=True).encode())[:digits]


def sha256_file(path: str | Path) -> str:
    """SHA-256 of the file at ``path`` (hex), read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a no-op where folders cannot be opened)."""
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def _write_synced(path: Path, content: Content) -> None:
    """Write ``content`` to ``path`` (truncating it), flush and fsync."""
    with path.open("wb") as handle:
        if isinstance(content, bytes):
            handle.write(content)
        else:
            content(handle)
        handle.flush()
        os.fsync(handle.fileno())


def atomic_write(path: str | Path, content: Content | str) -> Path:
    """Replace the file at ``path`` by ``content`` atomically (see the module docstring).

    Parameters
    ----------
    path : str or pathlib.Path
        The target; its folder is created.
    content : bytes, str or callable
        The bytes (a str is UTF-8 encoded), or a function that writes them to
        the binary handle it is given (e.g. ``lambda h: numpy.savez(h, **arrays)``).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f"{path.name}.{os.getpid()}{TEMPORARY_SUFFIX}")
    try:
        _write_synced(temporary, content.encode() if isinstance(content, str) else content)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    _fsync_folder(path.parent)
    return path


def commit_files(
    folder: str | Path,
    contents: Mapping[str, bytes],
    schema_version: int,
    summary: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Replace the files of ``folder`` named in ``contents`` together (see the module docstring).

    Parameters
    ----------
    folder : str or pathlib.Path
        The folder (created).
    contents : mapping of str to bytes
        File name (no folder part) to its whole new content: every file of the set.
    schema_version : int
        Version of the layout, checked by :func:`open_commit`.
    summary : mapping, optional
        JSON-ready description stored in the manifest (counts, ...).

    Returns
    -------
    dict
        The manifest written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in contents.items():
        _write_synced(folder / (name + TEMPORARY_SUFFIX), data)
    manifest = {
        "schema_version": schema_version,
        "files": {
            name: {"sha256": sha256_bytes(data), "bytes": len(data)}
            for name, data in contents.items()
        },
        **(summary or {}),
    }
    atomic_write(folder / MANIFEST_NAME, json.dumps(manifest, indent=2))
    _roll_forward(folder, manifest)
    return manifest


def _roll_forward(folder: Path, manifest: Mapping[str, Any]) -> None:
    """Rename each ``<name>.tmp`` that holds the committed content of ``<name>`` over it."""
    renamed = False
    for name, recorded in manifest["files"].items():
        temporary = folder / (name + TEMPORARY_SUFFIX)
        if temporary.is_file() and sha256_file(temporary) == recorded["sha256"]:
            os.replace(temporary, folder / name)
            renamed = True
    if renamed:
        _fsync_folder(folder)


def read_manifest(folder: str | Path, schema_version: int) -> dict[str, Any]:
    """The manifest of ``folder``, parsed and of ``schema_version``, files not checked.

    Raises
    ------
    CacheError
        If the manifest is missing, unreadable, not a manifest, or of another schema.
    """
    path = Path(folder) / MANIFEST_NAME
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError as error:
        raise CacheError(f"{path} is missing", path) from error
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CacheError(f"{path} is unreadable ({error})", path) from error
    if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
        raise CacheError(f"{path} is not a manifest (no 'files')", path)
    if manifest.get("schema_version") != schema_version:
        raise CacheError(
            f"{path} has schema version {manifest.get('schema_version')!r}, "
            f"this version reads {schema_version}",
            path,
        )
    return manifest


def open_commit(folder: str | Path, schema_version: int) -> dict[str, Any]:
    """Verify the last commit of ``folder`` and return its manifest.

    A commit whose manifest was written but whose renames were cut short is
    finished first.

    Raises
    ------
    CacheError
        Naming the manifest (missing, unreadable, other schema) or the first
        file that is missing or does not have its recorded SHA-256.
    """
    folder = Path(folder)
    manifest = read_manifest(folder, schema_version)
    _roll_forward(folder, manifest)
    for name, recorded in manifest["files"].items():
        path = folder / name
        if not path.is_file():
            raise CacheError(f"{path} is missing (listed in {MANIFEST_NAME})", path)
        if sha256_file(path) != recorded.get("sha256"):
            raise CacheError(
                f"{path} does not match its SHA-256 in {MANIFEST_NAME} (truncated or altered)",
                path,
            )
    return manifest


def warn_recompute(error: CacheError, what: str) -> None:
    """The one warning of a cache that is recomputed: the file, the reason and ``what`` follows."""
    warnings.warn(f"{error}; {what}", CacheWarning, stacklevel=3)
