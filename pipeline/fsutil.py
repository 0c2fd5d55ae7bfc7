"""Atomic file writes, durable folders and content hashing.

A file is written to a temporary name in the same folder, flushed and
fsync'ed, then renamed over the target, so a reader never sees half a file
and a crash leaves either the old or the new version. The new file gets the
mode the old one had (or the umask's default for a new file), and a symlink
at the target is written through to the file it points at.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path


def current_umask() -> int:
    """The process umask (read by setting it and setting it back; there is no read-only call)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def fsync_dir(folder: str | os.PathLike) -> None:
    """fsync a folder so that a rename or a new name inside it survives a power cut (no-op where unsupported)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems (and Windows) cannot fsync a folder; the rename is still atomic
    finally:
        os.close(fd)


def fsync_file(path: str | os.PathLike) -> None:
    """fsync one file's data (opened read-only: a read-only file can be synced too)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def check_writable_dir(path: str | os.PathLike, what: str) -> Path:
    """``path`` resolved, after checking it is (or can be made) a writable folder; nothing is created.

    Raises
    ------
    NotADirectoryError
        ``path`` or a folder above it is a file, or the deepest existing folder cannot be written.
    """
    target = Path(path).expanduser()
    if "\x00" in str(target):
        raise NotADirectoryError(f"{what} {str(target)!r} contains a NUL byte")
    target = target.resolve()
    probe = target
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise NotADirectoryError(f"{what} {target}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise NotADirectoryError(f"{what} {target}: {probe} is not writable")
    return target


def atomic_write_bytes(path: str | os.PathLike, data: bytes, backup: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically.

    Parameters
    ----------
    path : path-like
        Target file. A symlink is followed: the file it points at is replaced, the link stays.
    data : bytes
        Content.
    backup : bool
        When true and ``path`` exists, the previous file is kept as ``<name>.bak``. The old file is
        hard-linked to ``.bak`` first and then replaced, so there is no moment without a file at ``path``.

    Returns
    -------
    Path
        The path written (the symlink's target when ``path`` is a symlink).
    """
    target = Path(os.path.realpath(path)) if os.path.islink(path) else Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = target.stat().st_mode & 0o7777  # keep the mode of the file we replace
    except FileNotFoundError:
        mode = 0o666 & ~current_umask()  # what open() would give a new file (mkstemp gives 0600)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fchmod(handle.fileno(), mode)
            os.fsync(handle.fileno())
        if backup and target.exists():
            _link_backup(target)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fsync_dir(target.parent)
    return target


def _link_backup(target: Path) -> None:
    """Make ``<target>.bak`` the current ``target`` without ever removing ``target`` (hard link, else a copy)."""
    bak = target.with_name(target.name + ".bak")
    staged = target.with_name(f".{target.name}.bak.{os.getpid()}.tmp")
    if os.path.lexists(staged):
        os.unlink(staged)
    try:
        os.link(target, staged)
    except OSError:  # no hard links here (some network or FAT filesystems): a copy does the same job
        import shutil

        shutil.copy2(target, staged)
    os.replace(staged, bak)


def atomic_write_text(path: str | os.PathLike, text: str, backup: bool = False) -> Path:
    """UTF-8 text version of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"), backup=backup)


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's content."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(chunk), b""):
            digest.update(block)
    return digest.hexdigest()
