"""Reading and writing ``*.sispo`` project files (TOML).

The file text is the source of truth for saving: it is kept as a ``tomlkit``
document, so comments and layout survive load -> save; the validated
:class:`ProjectModel` is the SI view used by the pipeline. Saves are atomic
and keep the previous file as ``<name>.bak``.
"""

from __future__ import annotations

import copy
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..fsutil import atomic_write_text
from .migrations import migrate
from .schema import ProjectModel
from .validate import ProjectError, validate_raw

MAX_PROJECT_BYTES = 16 * 1024 * 1024


MAX_NESTING = 32  # a project is a few levels deep (section.table.array); far deeper is hostile or broken


def check_nesting(value: Any, limit: int = MAX_NESTING) -> None:
    """Raise :class:`ProjectError` when tables/arrays nest deeper than ``limit`` (checked without recursion)."""
    stack = [(value, 0, "")]
    while stack:
        node, depth, where = stack.pop()
        if depth > limit:
            raise ProjectError(f"nesting too deep: more than {limit} levels of tables or arrays at "
                               f"{where[:80] or 'the top'}{'...' if len(where) > 80 else ''}")
        if isinstance(node, dict):
            stack.extend((v, depth + 1, f"{where}.{k}" if where else str(k)) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, depth + 1, f"{where}[{i}]") for i, v in enumerate(node))


def parse_text(text: str) -> dict:
    """Parse TOML text into a plain mapping; malformed or absurdly nested TOML becomes a one-line ProjectError."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProjectError(f"malformed TOML: {str(exc).splitlines()[0]}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ProjectError(f"nesting too deep: arrays or inline tables nest far beyond {MAX_NESTING} levels") from None
    check_nesting(data)
    return data


def read_text(path: str | os.PathLike) -> str:
    """Read a project file as text, rejecting what is clearly not a project."""
    p = Path(path)
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise ProjectError(f"{p}: no such file") from None
    if p.is_dir():
        raise ProjectError(f"{p}: is a folder, not a project file")
    if size == 0:
        raise ProjectError(f"{p}: empty file, not a SISPO project")
    if size > MAX_PROJECT_BYTES:
        raise ProjectError(f"{p}: {size} bytes is too large for a project file")
    data = p.read_bytes()
    if b"\x00" in data:
        raise ProjectError(f"{p}: binary data, not a SISPO project (TOML text expected)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ProjectError(f"{p}: not UTF-8 text, not a SISPO project") from None
    if not text.strip():
        raise ProjectError(f"{p}: empty file, not a SISPO project")
    return text


def check_output_dir(model: ProjectModel, project_dir: Path) -> Path:
    """Resolve ``output.dir`` and refuse paths that escape the project folder.

    Absolute paths and ``..`` escapes are allowed only with
    ``output.allow_outside = true``.
    """
    raw = model.output.dir
    if not raw or "\x00" in raw:
        raise ProjectError(f"output.dir = {raw!r}: expected a folder name", "output.dir")
    p = Path(raw)
    resolved = (project_dir / p).resolve() if not p.is_absolute() else p.resolve()
    inside = resolved == project_dir.resolve() or project_dir.resolve() in resolved.parents
    if (p.is_absolute() or not inside) and not model.output.allow_outside:
        raise ProjectError(
            f"output.dir = {raw!r}: expected a folder inside the project folder "
            "(set output.allow_outside = true to write elsewhere)",
            "output.dir",
        )
    return resolved


def resolve_input(raw: str, field_path: str, model: ProjectModel, project_dir: Path, kind: str = "file") -> Path:
    """Resolve an input file path of the project and check it may be read.

    Inputs are confined like outputs: a path outside the project folder (absolute, ``..``, or a
    symlink pointing out) is refused unless ``output.allow_outside = true``, so no file outside is
    read or hashed without that permission.

    Raises
    ------
    ProjectError
        NUL byte, outside the project folder, or a folder instead of a file (one line naming the field).
    """
    if not isinstance(raw, str) or not raw.strip() or "\x00" in raw:
        raise ProjectError(f"{field_path} = {raw!r}: expected a file name", field_path)
    p = Path(raw)
    base = project_dir.resolve()
    resolved = (base / p).resolve() if not p.is_absolute() else p.resolve()
    inside = resolved == base or base in resolved.parents
    if not inside and not model.output.allow_outside:
        raise ProjectError(f"{field_path} = {raw!r}: expected a file inside the project folder "
                           "(set output.allow_outside = true to read files elsewhere)", field_path)
    if resolved.is_dir():
        raise ProjectError(f"{field_path} = {raw!r}: is a folder, not a {kind}", field_path)
    return resolved


def check_inputs(model: ProjectModel, project_dir: Path) -> None:
    """Check every input path of the project (see :func:`resolve_input`); nothing is read."""
    if model.body.shape == "file" and model.body.shape_file:
        resolve_input(model.body.shape_file, "body.shape_file", model, project_dir, "mesh")
    for k, body in enumerate(model.secondaries):
        if body.shape == "file" and body.shape_file:
            resolve_input(body.shape_file, f"bodies[{k}].shape_file", model, project_dir, "mesh")
    if model.sensor.psf == "kernel" and model.sensor.psf_kernel_file:
        resolve_input(model.sensor.psf_kernel_file, "sensor.psf_kernel_file", model, project_dir, "PSF kernel file")


@dataclass
class Project:
    """A loaded project: raw mapping (for saving/editing) plus the validated SI model.

    Attributes
    ----------
    raw : dict
        Plain mapping of the (migrated) file content, values as written.
    model : ProjectModel
        Validated SI view.
    path : Path or None
        File the project came from.
    migrations : list of str
        Migration steps applied on load (empty when the file was current).
    """

    raw: dict
    model: ProjectModel
    path: Path | None = None
    migrations: list[str] = field(default_factory=list)
    text: str | None = None

    @property
    def body(self):
        """The primary body (``[body]``, or the primary of ``[[bodies]]``): a plain :class:`Body`."""
        return self.model.body

    @property
    def bodies(self) -> list:
        """Every body: the primary (:attr:`body`) first, then the secondaries of ``[[bodies]]``."""
        return self.model.all_bodies

    @property
    def directory(self) -> Path:
        """Folder relative to which paths in the project resolve."""
        return (self.path.parent if self.path else Path.cwd()).resolve()

    @property
    def output_dir(self) -> Path:
        """Resolved results folder (checked against escapes)."""
        return check_output_dir(self.model, self.directory)

    def with_changes(self, changes: dict[str, Any]) -> "Project":
        """A new validated project with dotted-path values replaced (e.g. ``{"encounter.distance": "60 km"}``).

        A change whose value is a table and whose target is a section is merged
        into that section.
        """
        return self.edited(changes)

    def edited(self, changes: dict[str, Any], delete: object = None, path: Path | None = None) -> "Project":
        """A new validated project with dotted-path changes; values that are ``delete`` remove a field.

        When this project came from text (and needed no migration) the text is edited in place with
        ``tomlkit``, so comments and layout survive; fields not changed keep their inline comments.
        """
        raw = copy.deepcopy(self.raw)
        apply_changes(raw, changes, delete)
        project = project_from_raw(raw, path or self.path)
        project.text = None
        if self.text is not None and not self.migrations:
            text = edit_text(self.text, changes, delete)
            if parse_text(text) == project.raw:  # the text edit must mean exactly the mapping edit
                project.text = text
        return project

    def to_toml(self) -> str:
        """TOML text of this project; the original text when unchanged (layout and comments kept)."""
        if self.text is not None and not self.migrations:
            return self.text
        import tomlkit

        return tomlkit.dumps(self.raw)

    def save(self, path: str | os.PathLike | None = None) -> Path:
        """Write atomically to ``path`` (default: where it came from), keeping a ``.bak`` of the old file."""
        target = Path(path) if path is not None else self.path
        if target is None:
            raise ValueError("no path to save to")
        text = self.to_toml()
        validate_raw(parse_text(text))  # never write a file that would not load
        atomic_write_text(target, text, backup=True)
        self.path, self.text, self.migrations = Path(target), text, []
        return Path(target)


def _child(node, part: str, dotted: str, create: bool):
    """``node[part]``: a table's field, or entry ``int(part)`` of an array of tables (``bodies.1.orbit``)."""
    if isinstance(node, list):
        if not part.isdigit() or int(part) >= len(node):
            raise ProjectError(f"{dotted}: no entry {part} in a list of {len(node)}")
        return node[int(part)]
    if create:
        return node.setdefault(part, {})
    return node.get(part)


def set_path(raw: dict, dotted: str, value: Any) -> None:
    """Set ``raw[a][b][c] = value`` for ``dotted = "a.b.c"``; tables merge into existing tables.

    A number indexes an array of tables (``bodies.1.orbit.a``); ``bodies.<len>`` appends a table.
    """
    parts = dotted.split(".")
    node = raw
    for part in parts[:-1]:
        node = _child(node, part, dotted, create=True)
        if not isinstance(node, (dict, list)):
            raise ProjectError(f"{dotted}: '{part}' is not a table")
    leaf = parts[-1]
    if isinstance(node, list):
        if not leaf.isdigit() or int(leaf) > len(node):
            raise ProjectError(f"{dotted}: no entry {leaf} in a list of {len(node)}")
        if int(leaf) == len(node):
            node.append(copy.deepcopy(value))
        else:
            node[int(leaf)] = copy.deepcopy(value)
        return
    if isinstance(value, dict) and isinstance(node.get(leaf), dict):
        node[leaf] = {**node[leaf], **copy.deepcopy(value)}
    else:
        node[leaf] = copy.deepcopy(value)


def delete_path(raw, dotted: str) -> None:
    """Remove ``raw[a][b][c]`` for ``dotted = "a.b.c"`` (nothing when absent; ``bodies.1`` drops entry 1)."""
    *parents, leaf = dotted.split(".")
    node = raw
    for part in parents:
        if isinstance(node, list) and not (part.isdigit() and int(part) < len(node)):
            return
        node = node[int(part)] if isinstance(node, list) else node.get(part)
        if not isinstance(node, (dict, list)):
            return
    if isinstance(node, list):
        if leaf.isdigit() and int(leaf) < len(node):
            del node[int(leaf)]
        return
    node.pop(leaf, None)


def apply_changes(node, changes: dict[str, Any], delete: object = None) -> None:
    """Apply dotted-path changes to a mapping (a dict or a ``tomlkit`` document) in place; values
    that are ``delete`` remove their field."""
    for dotted, value in changes.items():
        if delete is not None and value is delete:
            delete_path(node, dotted)
        else:
            set_path(node, dotted, value)


def edit_text(text: str, changes: dict[str, Any], delete: object = None) -> str:
    """Project text with dotted-path changes applied by ``tomlkit`` (comments and layout kept)."""
    import tomlkit

    doc = tomlkit.parse(text)
    apply_changes(doc, changes, delete)
    return tomlkit.dumps(doc)


def project_from_raw(raw: dict, path: Path | None = None) -> Project:
    """Migrate and validate a mapping into a :class:`Project`."""
    migrated, applied = migrate(raw)
    model = validate_raw(migrated)
    project = Project(raw=migrated, model=model, path=Path(path) if path else None, migrations=applied)
    check_output_dir(model, project.directory)
    check_inputs(model, project.directory)
    return project


def load_project(path: str | os.PathLike) -> Project:
    """Load, migrate and validate a project file.

    Raises
    ------
    ProjectError
        One line naming the problem; nothing is written.
    """
    text = read_text(path)
    project = project_from_raw(parse_text(text), Path(path))
    project.text = text
    check_mesh_file(project)
    return project


def check_mesh_file(project: Project) -> None:
    """Refuse a user mesh (``body.shape = 'file'``) that cannot be a body: no volume, NaN vertices.

    Read once per project file (not per study run); a missing or unreadable file is left to the scene
    stage, which names it. A ``.blend`` file is read by Blender in a worker process
    (:func:`pipeline.scene.blend.read_blend_mesh`): a missing object (the file's mesh objects are
    listed), an object that is not a mesh, or a file that is no .blend is refused here.
    """
    body = project.model.body
    if body.shape != "file" or not body.shape_file:
        return
    path = resolve_input(body.shape_file, "body.shape_file", project.model, project.directory, "mesh")
    if not path.is_file():
        return
    import numpy as np
    import trimesh

    from ..scene.blend import BlendError, check_blend_header, is_blend_path, read_blend_mesh
    from ..scene.shapes import mesh_problem

    if is_blend_path(path):  # read by Blender in a worker process (never bpy in this one)
        try:
            check_blend_header(path)
        except BlendError as exc:
            raise ProjectError(f"body.shape_file = {body.shape_file!r}: {exc}", "body.shape_file") from None
        try:
            vertices, faces = read_blend_mesh(path, body.shape_object)
        except BlendError as exc:
            raise ProjectError(f"body.shape_file = {body.shape_file!r}, body.shape_object = "
                               f"{body.shape_object!r}: {exc}", "body.shape_object") from None
        problem = mesh_problem(vertices, faces)
        if problem:
            raise ProjectError(f"body.shape_file = {body.shape_file!r}, body.shape_object = "
                               f"{body.shape_object!r}: {problem}", "body.shape_object")
        return
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # a mesh library's parse error, whatever its type: one line
        raise ProjectError(f"body.shape_file = {body.shape_file!r}: not a mesh trimesh can read "
                           f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})",
                           "body.shape_file") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ProjectError(f"body.shape_file = {body.shape_file!r}: no triangle mesh found", "body.shape_file")
    problem = mesh_problem(np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces))
    if problem:
        raise ProjectError(f"body.shape_file = {body.shape_file!r}: {problem}", "body.shape_file")
