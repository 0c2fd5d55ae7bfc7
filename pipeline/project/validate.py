"""Validation of a raw project mapping into a :class:`ProjectModel`.

Errors are reduced to one line naming the field path, the value and what was
expected. Unknown keys are found before pydantic runs so that the message can
offer a did-you-mean from the section's known field names.
"""

from __future__ import annotations

import difflib
from typing import Any, get_args, get_origin

from pydantic import BaseModel, ValidationError

from .schema import ProjectModel


class ProjectError(ValueError):
    """An invalid project. ``str()`` is a single line suitable for the terminal.

    Attributes
    ----------
    field : str
        Dotted path of the offending field ('' for whole-file problems).
    """

    def __init__(self, message: str, field: str = ""):
        super().__init__(message)
        self.field = field


def _short(value: Any, limit: int = 60) -> str:
    text = value.isoformat() if hasattr(value, "isoformat") else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _submodel(annotation: Any) -> type[BaseModel] | None:
    """The BaseModel class behind a field annotation, if any (Optional unwrapped)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if get_origin(annotation) is not None:
        for arg in get_args(annotation):
            sub = _submodel(arg)
            if sub is not None:
                return sub
    return None


def check_unknown_keys(raw: dict, model: type[BaseModel] = ProjectModel, prefix: str = "") -> None:
    """Raise :class:`ProjectError` for the first key that ``model`` does not know.

    The message offers the closest known name (``difflib``) when there is one.
    """
    fields = model.model_fields
    for key, value in raw.items():
        path = f"{prefix}{key}"
        if key not in fields:
            near = difflib.get_close_matches(str(key), list(fields), n=1, cutoff=0.6)
            hint = f"; did you mean '{prefix}{near[0]}'?" if near else (
                "; known keys: " + ", ".join(fields) if len(fields) <= 16 else ""
            )
            raise ProjectError(f"{path}: unknown key{hint}", field=path)
        sub = _submodel(fields[key].annotation)
        if sub is not None and isinstance(value, dict):
            check_unknown_keys(value, sub, prefix=f"{path}.")
        elif sub is not None and key == "bodies" and isinstance(value, list):  # [[bodies]]: each table checked
            for k, entry in enumerate(value):
                if isinstance(entry, dict):
                    check_unknown_keys(entry, sub, prefix=f"{path}[{k}].")


def known_field_path(path: str) -> bool:
    """True when a dotted path names a section or a field of the schema."""
    model: type[BaseModel] | None = ProjectModel
    for part in path.split("."):
        if model is None or part not in model.model_fields:
            return False
        model = _submodel(model.model_fields[part].annotation)
    return True


def all_field_paths(model: type[BaseModel] = ProjectModel, prefix: str = "") -> list[str]:
    """Every dotted field path of the schema (sections and leaves)."""
    out = []
    for name, info in model.model_fields.items():
        out.append(prefix + name)
        sub = _submodel(info.annotation)
        if sub is not None:
            out.extend(all_field_paths(sub, prefix=f"{prefix}{name}."))
    return out


def _lookup(raw: Any, loc: tuple) -> tuple[bool, Any]:
    node = raw
    for part in loc:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, (list, tuple)) and isinstance(part, int) and part < len(node):
            node = node[part]
        else:
            return False, None
    return True, node


def _clean_loc(error: dict) -> tuple:
    return tuple(p for p in error["loc"] if not (isinstance(p, str) and ("[" in p or p.startswith("function-"))))


def _clean_msg(error: dict) -> str:
    msg = str(error.get("msg", "invalid value"))
    for prefix in ("Value error, ", "Assertion failed, "):
        if msg.startswith(prefix):
            msg = msg[len(prefix):]
    return msg.splitlines()[0]


def _one_line(error: dict, raw: dict, siblings: list[dict] = ()) -> ProjectError:
    loc = _clean_loc(error)
    path = ".".join(str(p) for p in loc)
    msg = _clean_msg(error)
    # a union (e.g. 'auto' or an integer) reports one error per alternative: join them
    alternatives = [_clean_msg(e) for e in siblings if _clean_loc(e) == loc and e is not error]
    if alternatives:
        parts = [msg.replace("Input should be ", "expected ")] + [
            a.replace("Input should be ", "expected ").replace("expected ", "", 1) for a in alternatives]
        msg = " or ".join(dict.fromkeys(parts))
    if error.get("type") == "missing":
        return ProjectError(f"{path}: required field is missing", field=path)
    found, value = _lookup(raw, loc)
    if msg.startswith(f"{path.split('.')[0]}.") or not found or isinstance(value, dict):
        # model-level check: message already names its fields
        return ProjectError(msg if "." in msg.split(":")[0] else f"{path}: {msg}", field=path)
    return ProjectError(f"{path} = {_short(value)}: {msg}", field=path)


def validate_raw(raw: dict) -> ProjectModel:
    """Validate a plain mapping (already migrated) into a :class:`ProjectModel`.

    Raises
    ------
    ProjectError
        One line naming the first offending field.
    """
    if not isinstance(raw, dict):
        raise ProjectError("not a SISPO project: top level is not a table")
    check_unknown_keys(raw)
    try:
        model = ProjectModel.model_validate(raw)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        raise _one_line(errors[0], raw, errors) from None
    for axis in model.study.axes:
        if not known_field_path(axis):
            near = difflib.get_close_matches(axis, all_field_paths(), n=1, cutoff=0.6)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            raise ProjectError(f"study.axes.{axis}: not a field of the project{hint}", field=f"study.axes.{axis}")
    return model
