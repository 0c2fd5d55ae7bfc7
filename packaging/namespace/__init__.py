"""SISPO Studio as installed from the wheel: ``sispo_studio.pipeline`` (the Qt-free core),
``sispo_studio.app`` (the GUI and the ``sispo`` command) and ``sispo_studio.viewer`` (3D and quick-look
widgets). A checkout has the same three at its root (``setup.py`` says why the wheel differs)."""

from .pipeline import __version__

__all__ = ["__version__"]
