"""How much of COLMAP's (glog's) log output reaches the terminal.

pycolmap logs through glog straight to the process's stderr (file descriptor 2), outside Python's
:mod:`logging`: a quick run printed ~660 ``I20261222 05:28:47.61 ... feature_extraction.cc:270]`` lines.
glog reads ``GLOG_minloglevel`` once, when the library is loaded, so the level is put into the
environment before pycolmap is imported (in this process, and in the worker processes it starts, which
inherit the environment) and set on ``pycolmap.logging`` when pycolmap is already loaded.

Only glog's own variables are touched (glog users: COLMAP, Ceres through pyceres, Blender's Cycles), no
Python logging configuration of other libraries, and a ``GLOG_minloglevel`` the user exported wins.

========================  ===========================  =====================
command line              glog ``minloglevel``         Python logging
========================  ===========================  =====================
``-q``                    3 (FATAL only)               ERROR
default                   2 (ERROR)                    WARNING
``-v``                    1 (WARNING)                  INFO
``-vv``                   0 (INFO: every COLMAP line)  DEBUG
========================  ===========================  =====================
"""

from __future__ import annotations

import logging
import os
import sys

ENV = "GLOG_minloglevel"
DEFAULT_LEVEL = 2  # glog ERROR: COLMAP's errors still show, its per-image INFO chatter does not
_USER_SET = ENV in os.environ  # exported before SISPO Studio was imported: the user's choice, never overridden
_OURS = "_SISPO_GLOG_SET"  # marks a level this package put into the environment (so workers may change it)

# COLMAP warnings a SISPO run triggers by design; shown at -v with this explanation, once
KNOWN_HARMLESS = {
    "Failed to fix Gauge": "bundle adjustment could not hold two cameras fixed to remove the 7-DoF similarity "
                           "ambiguity and falls back to three points, or needs none: the navigation and "
                           "known-pose cameras are tied to their priors, which already fix scale, rotation and "
                           "position",
    "maximum number of threads": "a memory caution of SIFT extraction for large images on every CPU; at these "
                                 "frame sizes each thread needs a few MB",
}


def glog_level(verbose: int = 0, quiet: bool = False) -> int:
    """glog ``minloglevel`` for a command line's ``-q`` / ``-v`` count (see the module table)."""
    if quiet:
        return 3
    return max(0, DEFAULT_LEVEL - int(verbose))


def python_level(verbose: int = 0, quiet: bool = False) -> int:
    """Python logging level for the same options."""
    if quiet:
        return logging.ERROR
    return logging.WARNING - 10 * min(int(verbose), 2)


def user_level() -> str | None:
    """The ``GLOG_minloglevel`` the user exported, if any (it wins over ``-q`` / ``-v``)."""
    if _USER_SET and os.environ.get(_OURS) is None:
        return os.environ.get(ENV)
    return None


def configure(verbose: int = 0, quiet: bool = False) -> int:
    """Set glog's level for this process and the processes it starts; returns the level in effect.

    Call before pycolmap is imported (the command line does it first thing); when pycolmap is already
    loaded (the GUI, tests) its ``pycolmap.logging.minloglevel`` is set as well.
    """
    user = user_level()
    if user is not None:
        level = int(user) if user.strip().lstrip("-").isdigit() else DEFAULT_LEVEL
    else:
        level = glog_level(verbose, quiet)
        os.environ[ENV] = str(level)
        os.environ[_OURS] = "1"
    _apply_loaded(level)
    return level


def apply_default() -> None:
    """The default level unless one is set already: called where pycolmap is about to be imported.

    Worker processes (Dask workers started elsewhere, ``python -m`` workers) import
    :mod:`pipeline.reconstruct` before pycolmap, which calls this, so they are quiet by default too.
    """
    if ENV not in os.environ:
        os.environ[ENV] = str(DEFAULT_LEVEL)
        os.environ[_OURS] = "1"
    try:
        level = int(os.environ[ENV])
    except ValueError:
        return
    _apply_loaded(level)


def _apply_loaded(level: int) -> None:
    module = sys.modules.get("pycolmap")
    if module is not None:
        try:
            module.logging.minloglevel = int(level)
        except AttributeError:  # a pycolmap without the logging bindings: the environment still applies
            pass


def explain_known_warnings() -> str:
    """One line naming the harmless COLMAP warnings and why they appear (printed once at ``-v``)."""
    parts = [f"'{message}' ({why})" for message, why in KNOWN_HARMLESS.items()]
    return "COLMAP warnings follow (-v); two are expected and harmless here: " + "; ".join(parts) + "."
