"""Where the shipped resources (example projects, shape models) are.

In a source checkout they are ``resources/`` at the repository root; an installed wheel carries the same
files as package data in ``pipeline/_resources/`` (see ``setup.py``).
"""

from __future__ import annotations

from pathlib import Path

_INSTALLED = Path(__file__).resolve().parent / "_resources"
_CHECKOUT = Path(__file__).resolve().parents[1] / "resources"


def resource_dir(*parts: str) -> Path:
    """``resources/<parts...>`` of this installation (the wheel's copy first, else the checkout's)."""
    base = _INSTALLED if _INSTALLED.is_dir() else _CHECKOUT
    return base.joinpath(*parts)
