"""The open project as an editable document: edits, undo/redo, dirty state, save, recovery (no Qt).

Every GUI edit is a change of the project's raw mapping (values as written in a
``*.sispo`` file), validated with the same code and messages as the batch mode; an
invalid edit is refused with its :class:`~pipeline.project.ProjectError` and leaves
the document as it was. The recovery file is a separate file in the user's state
folder, never the project file itself.
"""

from __future__ import annotations

import copy
import hashlib
import os
import time
from pathlib import Path
from typing import Any

from pipeline.fsutil import atomic_write_text
from pipeline.project import ProjectError, load_project
from pipeline.project.io import parse_text, project_from_raw

DELETE = object()  # edit value meaning "leave the field out (use the default)"
RECOVERY_HEADER = "# sispo-recovery-of: "


def recovery_dir() -> Path:
    """``$SISPO_RECOVERY_DIR``, else ``$XDG_STATE_HOME/sispo-studio/recovery`` (``~/.local/state``)."""
    if os.environ.get("SISPO_RECOVERY_DIR"):
        return Path(os.environ["SISPO_RECOVERY_DIR"])
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(base) / "sispo-studio" / "recovery"


def recovery_file(path: Path | None) -> Path:
    """Recovery file of a project path (one per path; ``untitled`` for an unsaved project)."""
    tag = hashlib.sha256(str(Path(path).resolve()).encode()).hexdigest()[:16] if path else "untitled"
    stem = Path(path).stem if path else "untitled"
    return recovery_dir() / f"{stem}-{tag}.sispo"


def pending_recovery(path: Path | None) -> Path | None:
    """The recovery file of ``path`` when one is left over (a crash) and newer than the project file."""
    rec = recovery_file(path)
    if not rec.is_file():
        return None
    if path and Path(path).is_file() and Path(path).stat().st_mtime > rec.stat().st_mtime:
        return None
    return rec


class ProjectDocument:
    """An editable project with undo/redo.

    Parameters
    ----------
    project : Project
        The loaded project.
    path : Path, optional
        Where it is saved (None for a project made from an example and not yet saved).
    """

    def __init__(self, project, path: Path | None = None):
        self.project = project
        self.path = Path(path) if path else None
        self._saved_raw = copy.deepcopy(project.raw) if self.path else None
        self._undo: list[tuple[Any, str]] = []
        self._redo: list[tuple[Any, str]] = []
        self.last_edit_time = 0.0

    @classmethod
    def open(cls, path: str | os.PathLike) -> "ProjectDocument":
        """Load a project file (raises :class:`ProjectError`)."""
        return cls(load_project(path), Path(path))

    @classmethod
    def from_text(cls, text: str, path: Path | None, base_path: Path | None = None) -> "ProjectDocument":
        """A document from project text (an example, a recovery file); unsaved unless ``path`` is given.

        ``base_path`` is where relative paths in the project resolve until it is saved.
        """
        project = project_from_raw(parse_text(text), base_path or path)
        project.text = text
        doc = cls(project, path)
        doc._saved_raw = None  # not what is on disk
        return doc

    @property
    def dirty(self) -> bool:
        """True when the project differs from the file on disk (or was never saved)."""
        return self._saved_raw is None or self.project.raw != self._saved_raw

    @property
    def can_undo(self) -> bool:
        """True when an edit can be undone."""
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        """True when an undone edit can be redone."""
        return bool(self._redo)

    def primary_index(self) -> int | None:
        """Index of the primary in ``[[bodies]]`` when no ``[body]`` table is written, else None."""
        raw = self.project.raw
        bodies = raw.get("bodies")
        if "body" in raw or not isinstance(bodies, list):
            return None
        return next((k for k, e in enumerate(bodies) if isinstance(e, dict) and e.get("role") == "primary"), None)

    def resolve(self, dotted: str) -> str:
        """Where a field is written: ``body.x`` is ``bodies.<k>.x`` when [[bodies]] holds the primary.

        The Body page edits the primary whichever way the file gives it; writing a ``[body]`` table
        beside a primary in [[bodies]] would be refused ("give the primary once").
        """
        head, _, rest = dotted.partition(".")
        k = self.primary_index() if head == "body" else None
        return f"bodies.{k}.{rest}" if k is not None and rest else dotted

    def value(self, dotted: str, default: Any = None) -> Any:
        """The value of a field as written (``default`` when the file leaves it out).

        A number indexes an array of tables (``bodies.1.orbit.a``); ``body.*`` reads the primary.
        """
        node: Any = self.project.raw
        for part in self.resolve(dotted).split("."):
            if isinstance(node, list) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
                continue
            if not isinstance(node, dict) or part not in node:
                return default
            node = node[part]
        return node

    def edit(self, changes: dict[str, Any], label: str = "") -> list[str]:
        """Apply dotted-path changes (``DELETE`` removes a field); returns the changed paths.

        ``bodies.<i>.field`` edits one table of [[bodies]], ``bodies.<len>`` appends one, ``bodies.<i>``
        with ``DELETE`` removes one; ``body.*`` goes to the primary wherever it is written.

        Raises
        ------
        ProjectError
            When the result does not validate; the document is unchanged.
        """
        changes = {self.resolve(k): v for k, v in changes.items()}
        changed = [dotted for dotted, value in changes.items()
                   if (before := self.value(dotted, DELETE)) is DELETE or value is DELETE or before != value]
        if not changed:
            return []
        project = self.project.edited({k: changes[k] for k in changed}, delete=DELETE,  # keeps comments
                                      path=self.project.path or self.path)
        self._undo.append((self.project, label or ", ".join(changed)))
        self._redo.clear()
        self.project = project
        self.last_edit_time = time.time()
        return changed

    def undo(self) -> str:
        """Undo the last edit; returns its label ('' when nothing to undo)."""
        return self._step(self._undo, self._redo)

    def redo(self) -> str:
        """Redo the last undone edit; returns its label."""
        return self._step(self._redo, self._undo)

    def _step(self, source: list, target: list) -> str:
        if not source:
            return ""
        project, label = source.pop()
        target.append((self.project, label))
        self.project = project
        return label

    def save(self, path: str | os.PathLike | None = None) -> Path:
        """Save atomically (the old file kept as ``.bak``) and drop the recovery file."""
        target = Path(path) if path is not None else self.path
        if target is None:
            raise ProjectError("the project has no file yet: use Save As")
        old_recovery = recovery_file(self.path)
        self.project.save(target)
        self.path = target
        self._saved_raw = copy.deepcopy(self.project.raw)
        for rec in {old_recovery, recovery_file(target)}:
            rec.unlink(missing_ok=True)
        return target

    def write_recovery(self) -> Path | None:
        """Write the unsaved state to the recovery file (never the project file); None when clean."""
        if not self.dirty:
            return None
        target = recovery_file(self.path)
        header = f"{RECOVERY_HEADER}{self.path.resolve() if self.path else ''}\n"
        atomic_write_text(target, header + self.project.to_toml())
        return target

    def discard_recovery(self) -> None:
        """Remove the recovery file (after a clean close)."""
        recovery_file(self.path).unlink(missing_ok=True)


def restore_recovery(recovery: Path, path: Path | None) -> ProjectDocument:
    """A dirty document from a recovery file, to be saved over ``path`` only when the user saves."""
    text = recovery.read_text("utf-8")
    body = text.split("\n", 1)[1] if text.startswith(RECOVERY_HEADER) else text
    return ProjectDocument.from_text(body, path)
