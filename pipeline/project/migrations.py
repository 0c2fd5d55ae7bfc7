"""Schema migrations of project files, one step ``n -> n+1`` at a time.

Each step is a pure function on the plain mapping read from TOML, registered
in :data:`MIGRATIONS` under the version it upgrades *from*. A file is brought
to :data:`~pipeline.project.schema.SCHEMA_VERSION` by applying the steps in
order; a fixture file per released version lives in ``tests/fixtures/schema``
and must keep loading. Version 1 is the first released schema; version 2 added
``[[bodies]]`` (a binary or multiple system, :class:`~pipeline.project.schema.BodyEntry`).
"""

from __future__ import annotations

import copy
from typing import Callable

from .schema import SCHEMA_VERSION
from .validate import ProjectError

Migration = Callable[[dict], dict]


def _v1_to_v2(data: dict) -> dict:
    """[body] stays the one-body case ([[bodies]] and pointing.target are new)

    Version 2 reads a version-1 file's ``[body]`` as the primary of a one-body system, unchanged, so its
    products and cache keys stay what they were. The keys version 2 added cannot be in a version-1 file:
    one there was written for a newer program with a stale version number, and is refused rather than
    read as something version 1 never meant.
    """
    if "bodies" in data:
        raise ProjectError("bodies: [[bodies]] is a schema_version 2 table; this file says schema_version = 1 "
                           "(set schema_version = 2)", "bodies")
    if isinstance(data.get("pointing"), dict) and "target" in data["pointing"]:
        raise ProjectError("pointing.target: a schema_version 2 field; this file says schema_version = 1 "
                           "(set schema_version = 2)", "pointing.target")
    return data


MIGRATIONS: dict[int, Migration] = {1: _v1_to_v2}


def migrate(raw: dict, target: int = SCHEMA_VERSION, steps: dict[int, Migration] | None = None) -> tuple[dict, list[str]]:
    """Upgrade ``raw`` to schema ``target``.

    Parameters
    ----------
    raw : dict
        Mapping as read from the file; not modified.
    target : int
        Version to reach.
    steps : dict, optional
        Migration table (default :data:`MIGRATIONS`).

    Returns
    -------
    (dict, list of str)
        The upgraded mapping and a description of each step applied.

    Raises
    ------
    ProjectError
        When ``schema_version`` is missing, not an integer, newer than this
        program, or a step is missing from the chain.
    """
    steps = MIGRATIONS if steps is None else steps
    version = raw.get("schema_version")
    if "schema_version" not in raw:
        raise ProjectError("schema_version: required at the top of a SISPO Studio project file", "schema_version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ProjectError(f"schema_version = {version!r}: expected a positive integer", "schema_version")
    if version > target:
        raise ProjectError(
            f"schema_version = {version}: this file was written by a newer SISPO Studio "
            f"(this one reads up to {target}); upgrade the application",
            "schema_version",
        )
    data = copy.deepcopy(raw)
    applied = []
    while version < target:
        step = steps.get(version)
        if step is None:
            raise ProjectError(f"schema_version = {version}: no migration to {version + 1}", "schema_version")
        data = step(data)
        version += 1
        data["schema_version"] = version
        applied.append(f"{version - 1} -> {version}: {(step.__doc__ or step.__name__).strip().splitlines()[0]}")
    return data, applied
