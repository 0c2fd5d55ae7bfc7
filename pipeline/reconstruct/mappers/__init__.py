"""SfM mappers: the registry (:data:`MAPPERS`) and the interface every mapper implements.

Each mapper has a *kind*:

* ``sfm`` — Structure-from-Motion from the images alone;
* ``navigation`` — SfM helped by what the mission knows of its cameras (attitude, orbit determination);
* ``reference`` — triangulation with the simulated poses: an upper bound that separates "SfM failed" from
  "the images carry no information", chosen only when no other candidate is usable.

Adding a mapper is one new module in this package that registers it (see :mod:`pipeline.registry`);
``reconstruction.mappers`` in a project accepts every registered name.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from ...registry import Backend, Registry

KINDS = ("sfm", "navigation", "reference")


class Mapper(Backend):
    """Base of the mappers (``name``: a value in ``reconstruction.mappers``).

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    frame : str
        ``"arbitrary"`` (a similarity-free model) or ``"body"`` (metric, body-fixed).
    needs_priors : bool
        Whether it uses camera-position priors in the database (written before matching).
    needs_navigation : bool
        Whether it uses the ``[navigation]`` knowledge (the project must have that section).
    """

    kind: ClassVar[str] = "sfm"
    frame: ClassVar[str] = "arbitrary"
    needs_priors: ClassVar[bool] = False
    needs_navigation: ClassVar[bool] = False
    libraries: ClassVar[tuple[str, ...]] = ("pycolmap",)

    def exact_poses(self, cfg) -> bool:
        """True when the model's cameras are exactly the simulated ones (a ``reference`` mapper without
        pose errors): the evaluation's track alignment may then use it as its reference."""
        return False

    def models(self, db_path: Path, images: Path, out: Path, cfg, scene: dict, token) -> dict:
        """The mapper's models (pycolmap reconstructions by index) from the matched database ``db_path``.

        ``cfg`` is the project's reconstruction section, ``scene`` the scene's per-frame arrays, ``out`` a
        work folder of its own. Raise to record a failed candidate (the message becomes its note).
        """
        raise NotImplementedError

    def diagnostics(self, model, cfg, scene: dict) -> dict:
        """Extra facts about the chosen model of this mapper (JSON-native), recorded in the candidate's
        ``extra``; none by default."""
        return {}


MAPPERS: Registry[Mapper] = Registry("SfM mapper", __name__)
