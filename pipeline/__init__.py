"""SISPO Studio core: Qt-free, GL-free pipeline shared by the GUI and batch mode.

Importing this package is cheap: heavy dependencies (pydantic, astropy,
numpy, bpy, pycolmap, ...) load only when the submodule that needs them is
used. ``python -m pipeline --batch PROJECT.sispo`` runs a project headless.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
