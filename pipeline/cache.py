"""Content-addressed cache of stage results.

Layout under the cache root::

    objects/<k[:2]>/<k>/      one immutable entry: result files (read-only, 0444) + entry.json
    tmp/                      entries being written (renamed into objects/)
    quarantine/               damaged entries moved aside (with a ``.reason`` file), removed by gc
    refs/<name>.json          keys a project file's latest run uses (for gc), by its resolved path's hash
    gc.lock                   held shared by every run, exclusively by gc (gc never runs beside a run)

A key is the SHA-256 of canonical JSON of everything that affects an output
(see :func:`stage_key`), never of paths or object reprs, so the same project
in another folder, on another machine or in another sweep run hits the same
entries. An entry is written in ``tmp/`` and renamed into place in one step;
an entry that exists is never modified, so a crash or a concurrent writer can
only leave a stray temp folder (removed by :meth:`Cache.gc`).

Entries are verified before use (:meth:`Cache.get`): ``entry.json`` carries the SHA-256 of its own
canonical content (``meta_sha256``) and the size and SHA-256 of every file, and an entry whose
metadata or files do not match (flipped bytes, a truncated or deleted file, edited result numbers, a
cut ``entry.json``) is reported in one log line naming its stage and item, moved to ``quarantine/``
and treated as absent, so the caller recomputes it. An entry verified once is remembered by this
:class:`Cache` object until :meth:`Cache.begin_run`, so a run hashes each file once.
"""

from __future__ import annotations

import fcntl
import fnmatch
import hashlib
import json
import logging
import os
import shutil
import socket
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from .canonical import canonical_json, content_key
from .fsutil import atomic_write_text, fsync_dir, fsync_file, sha256_file

ENTRY_FILE = "entry.json"
ENTRY_FORMAT = 2  # 2: entry.json holds meta_sha256 and {size, sha256} per file; 1 (no field): sha256 only
READ_ONLY = 0o444
LOCK_FILE = "gc.lock"  # runs hold it shared, gc exclusively (see Cache.in_use)
TMP_MIN_AGE_S = 6 * 3600.0  # a temp folder of another host's writer is kept at least this long
_HOST = "".join(c if c.isalnum() or c in "-." else "_" for c in socket.gethostname()) or "host"
log = logging.getLogger("sispo.cache")


class CacheError(RuntimeError):
    """The cache cannot hold or hand back an entry it should (a failed commit, a vanished entry)."""


def meta_digest(meta: dict) -> str:
    """SHA-256 of the canonical JSON of an entry's metadata without its own ``meta_sha256`` field."""
    return hashlib.sha256(canonical_json({k: v for k, v in meta.items() if k != "meta_sha256"}).encode()).hexdigest()


def entry_label(meta: dict | None, key: str, label: str = "") -> str:
    """How a message names an entry: ``render item f0003 (3fa2c4d1e0b9)``."""
    meta = meta if isinstance(meta, dict) else {}
    stage = meta.get("stage") if isinstance(meta.get("stage"), str) else ""
    item = meta.get("item") if isinstance(meta.get("item"), str) else ""
    name = f"{stage} item {item}" if stage and item else (stage or label or "unknown stage")
    return f"{name} ({key[:12]})"


def check_entry(path: Path, key: str, hash_files: bool = True) -> tuple[dict | None, str]:
    """Read and check the entry folder ``path``; returns ``(meta, "")`` or ``(meta or None, reason)``.

    Checks that ``entry.json`` parses, names ``key``, matches its own ``meta_sha256``, and that every
    file it lists exists with the listed size and (when ``hash_files``) SHA-256.
    """
    try:
        text = (path / ENTRY_FILE).read_bytes()
    except FileNotFoundError:
        return None, "entry.json is missing"
    except OSError as exc:
        return None, f"entry.json cannot be read ({exc.strerror or exc})"
    try:
        meta = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return None, f"entry.json is not valid JSON ({len(text)} bytes: cut or overwritten)"
    if not isinstance(meta, dict):
        return None, "entry.json is not a JSON object"
    if meta.get("format") != ENTRY_FORMAT or "meta_sha256" not in meta:
        return meta, (f"entry format {meta.get('format', 1)} has no checksum of its own metadata "
                      f"(this version writes format {ENTRY_FORMAT})")
    try:
        digest = meta_digest(meta)
    except (TypeError, ValueError):
        digest = ""
    if digest != meta.get("meta_sha256"):
        return meta, "entry.json does not match its own checksum (result numbers or file list edited)"
    if meta.get("key") != key:
        return meta, f"entry.json names key {str(meta.get('key'))[:12]}, not its folder's {key[:12]}"
    files = meta.get("files")
    if not isinstance(files, dict):
        return meta, "entry.json lists no files"
    for name, info in sorted(files.items()):
        file = path / name
        try:
            size = file.stat().st_size
        except FileNotFoundError:
            return meta, f"file {name} is missing"
        except OSError as exc:
            return meta, f"file {name} cannot be read ({exc.strerror or exc})"
        if size != info.get("size"):
            return meta, f"file {name} has {size} bytes, expected {info.get('size')} (truncated or rewritten)"
        if hash_files:
            try:
                digest = sha256_file(file)
            except OSError as exc:
                return meta, f"file {name} cannot be read ({exc.strerror or exc})"
            if digest != info.get("sha256"):
                return meta, f"file {name} does not match its SHA-256 (bytes changed)"
    return meta, ""


def default_cache_dir() -> Path:
    """``$SISPO_CACHE``, else ``$XDG_CACHE_HOME/sispo-studio``, else ``~/.cache/sispo-studio``."""
    if os.environ.get("SISPO_CACHE"):
        return Path(os.environ["SISPO_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "sispo-studio"


def stage_key(stage: str, version: int, params: dict, upstream: dict[str, str], inputs: dict[str, str]) -> str:
    """Cache key of a stage result.

    Parameters
    ----------
    stage : str
        Stage name.
    version : int
        The stage's ``STAGE_VERSION``; bump it when the code's output changes.
    params : dict
        Output-affecting parameters in SI (JSON-native values only).
    upstream : dict
        Upstream stage name -> its key.
    inputs : dict
        Input file role -> SHA-256 of its content (not its path).
    """
    return content_key(
        {"stage": stage, "version": version, "params": params, "upstream": upstream, "inputs": inputs}
    )


def item_key(parent_key: str, item: str) -> str:
    """Key of one item (e.g. a frame) of a stage whose own key is ``parent_key``."""
    return content_key({"parent": parent_key, "item": item})


def declared(name: str, patterns) -> bool:
    """True when the file ``name`` (relative to an entry, ``/``-separated) matches a declared output.

    A pattern is a file name or an ``fnmatch`` pattern (``frame.*``); one ending in ``/`` is a folder
    and covers the folder and every file below it.
    """
    top = name.strip("/").split("/", 1)[0]
    for pattern in patterns:
        if pattern.endswith("/"):
            if fnmatch.fnmatchcase(top, pattern[:-1]):
                return True
        elif fnmatch.fnmatchcase(name, pattern):
            return True
    return False


@dataclass(frozen=True)
class Entry:
    """A committed, immutable cache entry (``cache``: the store it came from, for its items)."""

    key: str
    path: Path
    meta: dict
    cache: "Cache | None" = field(default=None, compare=False, repr=False)

    def file(self, name: str) -> Path:
        """Path of a product inside the entry.

        Raises
        ------
        KeyError
            ``name`` is not among the outputs the entry's stage declares (see
            :attr:`pipeline.stage.Stage.outputs`); entries written before stages declared outputs are
            not checked.
        """
        outputs = self.meta.get("outputs")
        if outputs is not None:
            if not declared(name, outputs):
                raise KeyError(f"{self.meta.get('stage', '?')} entry {self.key[:12]} has no declared output "
                               f"{name!r} (declared: {', '.join(outputs) or 'none'})")
        return self.path / name

    @property
    def result(self) -> Any:
        """The JSON result the stage stored with the entry."""
        return self.meta.get("result")

    def item_names(self) -> list[str]:
        """The names of this stage entry's items (e.g. frames ``f0000``...), sorted."""
        return sorted(self.meta.get("items", {}))

    def item(self, name: str) -> "Entry":
        """The entry of one item of this stage entry.

        Raises
        ------
        KeyError
            The stage has no item ``name``.
        FileNotFoundError
            The item is listed but its entry is gone from the cache (removed by hand or by another gc).
        """
        key = self.meta.get("items", {}).get(name)
        if key is None:
            raise KeyError(f"{self.meta.get('stage', '?')} entry {self.key[:12]} has no item {name!r}")
        entry = self.cache.get(key, f"{self.meta.get('stage', '?')} item {name}") if self.cache is not None else None
        if entry is None:
            raise FileNotFoundError(f"item {name} ({key[:12]}) of {self.meta.get('stage', '?')} entry "
                                    f"{self.key[:12]} is not in the cache")
        return entry

    def items(self) -> dict[str, "Entry"]:
        """Every item entry by name, sorted by name (see :meth:`item` for the errors)."""
        return {name: self.item(name) for name in self.item_names()}


class Cache:
    """A content-addressed store rooted at ``root``.

    Attributes
    ----------
    damaged : list of str
        One line per damaged entry this object found and quarantined (for the manifest).
    """

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = Path(root) if root is not None else default_cache_dir()
        self.objects = self.root / "objects"
        self.tmp = self.root / "tmp"
        self.refs = self.root / "refs"
        self.quarantine = self.root / "quarantine"
        for folder in (self.objects, self.tmp, self.refs):
            folder.mkdir(parents=True, exist_ok=True)
        self._verified: dict[str, Entry] = {}
        self._lock = threading.Lock()
        self.damaged: list[str] = []

    def _path(self, key: str) -> Path:
        return self.objects / key[:2] / key

    def begin_run(self) -> None:
        """Forget which entries were verified: the next use of each entry hashes its files again."""
        with self._lock:
            self._verified.clear()
            self.damaged = []

    def get(self, key: str, label: str = "") -> Entry | None:
        """The verified entry for ``key``, or None when absent, incomplete or damaged.

        The first call for a key in a run checks ``entry.json`` against its own checksum and every
        file's size and SHA-256; later calls return the remembered entry. A damaged entry is moved to
        ``quarantine/`` with one warning naming its stage and item (``label`` names it when its
        ``entry.json`` is unreadable), so the caller recomputes it.
        """
        with self._lock:
            known = self._verified.get(key)
        if known is not None:
            return known
        path = self._path(key)
        if not path.exists():
            return None
        meta, reason = check_entry(path, key)
        if reason:
            if meta is None and not (path / ENTRY_FILE).exists() and not any(path.iterdir()):
                return None  # an empty folder left by a writer on another host: nothing to report
            self._quarantine(key, path, meta, reason, label)
            return None
        entry = Entry(key, path, meta, self)
        with self._lock:
            self._verified[key] = entry
        return entry

    def peek(self, key: str) -> Entry | None:
        """The entry for ``key`` with its metadata checked but its files not hashed (status views, gc)."""
        path = self._path(key)
        meta, reason = check_entry(path, key, hash_files=False) if path.exists() else (None, "absent")
        return None if reason else Entry(key, path, meta, self)

    def _quarantine(self, key: str, path: Path, meta: dict | None, reason: str, label: str = "",
                    then: str = "recomputing") -> None:
        """Move a damaged entry to ``quarantine/`` (one rename) and say so in one line."""
        self.quarantine.mkdir(parents=True, exist_ok=True)
        name = f"{key}-{uuid.uuid4().hex[:8]}"
        try:
            os.rename(path, self.quarantine / name)
        except FileNotFoundError:
            return  # another reader moved it first and reported it
        (self.quarantine / f"{name}.reason").write_text(f"{time.time():.0f} {reason}\n", "utf-8")
        with self._lock:
            self._verified.pop(key, None)
            line = f"cache entry {entry_label(meta, key, label)} is damaged: {reason}; moved to quarantine/, {then}"
            self.damaged.append(line)
        log.warning(line)

    def verify(self, repair: bool = False) -> list[tuple[str, str, str]]:
        """Check every entry (files hashed, no memo): ``[(key, label, reason)]`` of the damaged ones.

        With ``repair`` the damaged entries are moved to ``quarantine/`` (the next run recomputes
        them); a stage entry whose listed item is gone is reported too.
        """
        bad = []
        paths = sorted(p for p in self.objects.glob("*/*") if p.is_dir())
        good: dict[str, dict] = {}
        metas: dict[str, dict | None] = {}
        for path in paths:
            meta, reason = check_entry(path, path.name)
            if reason:
                bad.append((path.name, entry_label(meta, path.name), reason))
                metas[path.name] = meta
            else:
                good[path.name] = meta
        broken = {key for key, _, _ in bad}
        for key, meta in good.items():
            for item, item_key_ in sorted(meta.get("items", {}).items()):
                if item_key_ not in good and item_key_ not in broken:
                    bad.append((key, entry_label(meta, key), f"item {item} ({item_key_[:12]}) is not in the cache "
                                                             "(the next run recomputes it)"))
                    break
        if repair:
            for key, label, reason in bad:
                if key in broken:
                    self._quarantine(key, self._path(key), metas.get(key), reason, then="the next run recomputes it")
        return bad

    def drop(self, key: str) -> None:
        """Remove an entry so that it can be recomputed (``--force``); results folders keep their hard links."""
        path = self._path(key)
        if path.exists():
            trash = self.tmp / f"dropped-{key[:16]}-{uuid.uuid4().hex[:8]}"
            os.rename(path, trash)  # one step: readers see the old entry or none
            shutil.rmtree(trash, ignore_errors=True)
        with self._lock:
            self._verified.pop(key, None)

    def new_folder(self, hint: str = "entry") -> Path:
        """A fresh temporary folder on the cache's filesystem (for results not yet committed).

        Its name carries the writing process and host (``<hint>~<pid>~<host>~<id>``) so that gc can tell
        a live writer's folder from a killed one's.
        """
        safe = "".join(c for c in hint[:16] if c != "~")
        folder = self.tmp / f"{safe}~{os.getpid()}~{_HOST[:40]}~{uuid.uuid4().hex[:8]}"
        folder.mkdir(parents=True)
        return folder

    @contextmanager
    def in_use(self) -> Iterator[None]:
        """Hold the cache's shared run lock: :meth:`gc` removes nothing while any run holds it.

        Runs (batch, GUI) hold it for their whole duration; any number may hold it at once.
        """
        fd = os.open(self.root / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH)
            except OSError as exc:  # a filesystem without locks (some NFS setups): gc then refuses to run
                log.warning("cache %s: cannot lock %s (%s); cache gc cannot see this run", self.root, LOCK_FILE,
                            exc.strerror or exc)
            yield
        finally:
            os.close(fd)  # closing releases the lock

    def commit_folder(self, key: str, folder: Path, describe: dict | None = None, result: Any = None,
                      items: dict[str, str] | None = None, refs: dict[str, str] | None = None) -> Entry:
        """Turn a finished temporary folder into the immutable entry ``key`` (one rename).

        If another writer committed ``key`` first, its entry is kept and ``folder`` is deleted.
        """
        writer = EntryWriter(key, folder, describe or {})
        writer.result, writer.items, writer.refs = result, items or {}, refs or {}
        try:
            writer.commit(self._path(key), self)
        finally:
            if folder.exists():
                shutil.rmtree(folder, ignore_errors=True)
        return self.committed(key)

    def committed(self, key: str) -> Entry:
        """The entry just committed under ``key``; raises :class:`CacheError` when it is not readable."""
        entry = self.get(key)
        if entry is None:
            raise CacheError(f"cache entry {key[:12]} was committed but cannot be read back from {self.root}")
        return entry

    @contextmanager
    def writer(self, key: str, describe: dict | None = None) -> Iterator["EntryWriter"]:
        """Write a new entry: yields a writer whose ``folder`` receives the files.

        On normal exit the folder gets ``entry.json`` and is renamed into
        place; on an exception it is deleted and nothing is committed.
        """
        folder = self.new_folder(key)
        writer = EntryWriter(key, folder, describe or {})
        try:
            yield writer
            writer.commit(self._path(key), self)
        finally:
            if folder.exists():
                shutil.rmtree(folder, ignore_errors=True)

    def put_ref(self, name: str, keys: list[str], info: dict | None = None, merge: bool = False) -> None:
        """Record that ``name`` (a project file's runs) uses ``keys``.

        Replaces its previous record, or adds to it with ``merge`` (a partial run). The file name is
        made of safe characters and capped (a 300-character project name must not fail the run).
        """
        safe = "".join(c if c.isascii() and (c.isalnum() or c in "-_.") else "_" for c in name)[:120]
        path = self.refs / f"{safe}.json"
        keys = set(keys)
        if merge:
            try:
                keys.update(json.loads(path.read_text("utf-8")).get("keys", []))
            except (OSError, ValueError, AttributeError):
                pass  # no previous ref (or a damaged one): this run's keys are the record
        atomic_write_text(path, json.dumps({"keys": sorted(keys), "info": info or {}, "time": time.time()}, indent=1))

    def referenced(self) -> set[str]:
        """All keys named by any ref file, plus the item entries those stage entries list."""
        keys: set[str] = set()
        for ref in self.refs.glob("*.json"):
            try:
                keys.update(json.loads(ref.read_text("utf-8")).get("keys", []))
            except (OSError, json.JSONDecodeError):
                continue
        for key in list(keys):
            entry = self.peek(key)
            if entry is not None:
                keys.update(entry.meta.get("items", {}).values())
                keys.update(entry.meta.get("refs", {}).values())
        return keys

    def keys(self) -> list[str]:
        """Every committed key."""
        return [p.name for p in self.objects.glob("*/*") if (p / ENTRY_FILE).is_file()]

    def gc(self, dry_run: bool = False, tmp_min_age_s: float = TMP_MIN_AGE_S) -> dict:
        """Delete entries no ref names, stray temp folders and ``quarantine/``; never while a run uses the cache.

        gc takes the run lock exclusively (without waiting): while a batch or GUI run holds it
        (:meth:`in_use`) nothing is removed and ``busy`` is True. A temp folder is removed only when the
        process that made it on this host is gone, or (made elsewhere, or by an older version) when it is
        older than ``tmp_min_age_s``, so a writer on another host sharing the cache keeps its folder.

        Returns
        -------
        dict
            ``{"removed": n, "kept": n, "bytes_freed": n}``, plus ``"busy": True`` when a run held the lock.
        """
        fd = os.open(self.root / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return {"removed": 0, "kept": len(self.keys()), "bytes_freed": 0, "busy": True}
            except OSError as exc:  # no locks on this filesystem: a running run cannot be seen, so remove nothing
                return {"removed": 0, "kept": len(self.keys()), "bytes_freed": 0, "busy": True,
                        "no_lock": exc.strerror or str(exc)}
            return self._gc(dry_run, tmp_min_age_s)
        finally:
            os.close(fd)

    def _gc(self, dry_run: bool, tmp_min_age_s: float) -> dict:
        live = self.referenced()
        removed = kept = freed = 0
        for path in list(self.objects.glob("*/*")):
            if path.name in live:
                kept += 1
                continue
            size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
            removed += 1
            freed += size
            if not dry_run:
                shutil.rmtree(path, ignore_errors=True)
        now = time.time()
        for path in list(self.tmp.iterdir()):
            if path.is_dir() and _abandoned(path, now, tmp_min_age_s) and not dry_run:
                shutil.rmtree(path, ignore_errors=True)
        if self.quarantine.is_dir():
            for path in list(self.quarantine.iterdir()):
                if not dry_run:
                    shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)
        return {"removed": removed, "kept": kept, "bytes_freed": freed}


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def _abandoned(path: Path, now: float, min_age_s: float) -> bool:
    """True when no live writer can still be using the temp folder ``path``."""
    parts = path.name.split("~")
    if len(parts) == 4 and parts[2] == _HOST[:40] and parts[1].isdigit():
        return not _pid_alive(int(parts[1]))  # made on this host: abandoned exactly when its process is gone
    try:
        age = now - path.stat().st_mtime
    except FileNotFoundError:
        return False
    return age > min_age_s


class EntryWriter:
    """Collects the files and JSON result of an entry being written."""

    def __init__(self, key: str, folder: Path, describe: dict):
        self.key = key
        self.folder = folder
        self.describe = describe
        self.result: Any = None
        self.items: dict[str, str] = {}
        self.refs: dict[str, str] = {}

    def commit(self, final: Path, cache: Cache | None = None) -> None:
        """Hash the files, write ``entry.json`` and rename the folder to ``final``.

        Every file is made read-only (0444) and fsync'ed, then ``entry.json``, the folder and, after
        the rename, the folder it was renamed into. When ``final`` exists already (another writer was
        first) its entry is kept if it verifies; a damaged one is quarantined and replaced; any other
        rename failure is raised, never reported as success.
        """
        files = {}
        for p in sorted(self.folder.rglob("*")):
            if p.is_file():
                os.chmod(p, READ_ONLY)
                fsync_file(p)
                files[p.relative_to(self.folder).as_posix()] = {"size": p.stat().st_size, "sha256": sha256_file(p)}
        meta = {**self.describe, "key": self.key, "created": time.time(), "files": files,
                "result": self.result, "items": self.items, "refs": self.refs, "format": ENTRY_FORMAT}
        meta["meta_sha256"] = meta_digest(meta)  # also checks that results are JSON-native
        meta_file = self.folder / ENTRY_FILE
        with open(meta_file, "w", encoding="utf-8") as handle:
            handle.write(json.dumps(meta, indent=1, sort_keys=True))
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(meta_file, READ_ONLY)
        fsync_dir(self.folder)
        final.parent.mkdir(parents=True, exist_ok=True)
        for attempt in range(2):
            try:
                os.rename(self.folder, final)
                break
            except OSError as exc:
                if not final.exists():
                    raise CacheError(f"cannot commit cache entry {self.key[:12]}: {exc}") from exc
                _, reason = check_entry(final, self.key)
                if not reason:
                    return  # another writer committed the same key first: entries are immutable, keep theirs
                if attempt or cache is None:
                    raise CacheError(f"cannot commit cache entry {self.key[:12]}: the existing entry is damaged "
                                     f"({reason}) and could not be replaced") from exc
                cache._quarantine(self.key, final, None, reason, str(self.describe.get("stage", "")))
        fsync_dir(final.parent)
