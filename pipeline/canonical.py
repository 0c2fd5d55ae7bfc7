"""Canonical JSON and hashing for cache keys.

Keys are built only from JSON-native values (dict, list, str, int, float,
bool, None); anything else is a programming error, never ``str()``-ed, so an
object's repr (which may contain memory addresses or absolute paths) cannot
leak into a key. Floats are written with ``repr``, which round-trips exactly.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any


def _check(value: Any, where: str = "$") -> None:
    if value is None or isinstance(value, (bool, int, str)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"non-finite float at {where} cannot enter a cache key")
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check(item, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise TypeError(f"non-string key {key!r} at {where}")
            _check(item, f"{where}.{key}")
        return
    raise TypeError(f"{type(value).__name__} at {where} is not JSON-native; convert it explicitly")


def canonical_json(value: Any) -> str:
    """Deterministic JSON text: sorted keys, no whitespace, exact floats."""
    _check(value)
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def content_key(value: Any) -> str:
    """SHA-256 hex digest of :func:`canonical_json` of ``value``."""
    return hashlib.sha256(canonical_json(value).encode("utf-8")).hexdigest()
