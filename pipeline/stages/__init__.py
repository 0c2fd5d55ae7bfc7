"""Stage registry.

The pipeline's stages, in order, are scene -> render -> compose -> compress
-> reconstruct -> evaluate. :data:`PLANNED` lists them all; only those in
:func:`available_stages` are implemented in this version, and the batch mode
says so plainly when a project asks for one that is not.
"""

from __future__ import annotations

from ..graph import Graph, Stage

PLANNED = ("scene", "render", "compose", "compress", "reconstruct", "evaluate")


def available_stages() -> list[Stage]:
    """Instances of the implemented stages, in pipeline order."""
    from .compose import ComposeStage
    from .compress import CompressStage
    from .render import RenderStage
    from .scene import SceneStage

    return [SceneStage(), RenderStage(), ComposeStage(), CompressStage()]


def default_graph() -> Graph:
    """The graph of all implemented stages."""
    return Graph(available_stages())
