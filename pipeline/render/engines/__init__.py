"""Render engines: the registry (:data:`ENGINES`) and the interface every engine implements.

An engine renders frame specs (:func:`pipeline.render.job.frame_specs`) of one stage run's
:class:`~pipeline.render.job.RenderSetup` into EXR files with the ``ViewLayer.Combined`` RGBA layer
(radiance per unit solar irradiance [sr^-1], alpha), so the compose stage treats every engine alike.
Adding an engine is one new module in this package that registers it (see :mod:`pipeline.registry`);
``render.engine`` in a project accepts every registered name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, ClassVar

from ...registry import Backend, Registry

FrameFn = Callable[[str, dict], None]
FailFn = Callable[[str, str], None]


class RenderEngine(Backend):
    """Base of the render engines (``name``: the value of ``render.engine``).

    Attributes
    ----------
    noise_check : bool
        Whether the stage measures this engine's render noise (a path tracer has some).
    """

    noise_check: ClassVar[bool] = False

    def note(self, model) -> str:
        """One line for the report on what this engine models (or leaves out) for ``model``."""
        return ""

    def summary(self, setup) -> dict:
        """Fields of the render stage's summary this engine states itself (``samples``, ``samples_why``,
        ``device``), where the Cycles ones (:class:`~pipeline.render.job.RenderSetup`) would not be true of it;
        empty for a path tracer that uses them."""
        return {}

    def prepare(self, setup) -> None:
        """Per-run resources of the engine (e.g. workers kept alive across chunks), kept on ``setup``;
        called once per stage run and process, after the setup is built."""

    def release(self, setup) -> None:
        """Free what :meth:`prepare` kept; called when the stage run is over."""

    def render(self, setup, frames: list[dict], out: dict[str, Path], token, on_frame: FrameFn,
               on_fail: FailFn) -> None:
        """Render ``frames`` (specs) into ``out[spec["id"]]``.

        Call ``on_frame(id, facts)`` as each frame's file is complete (``facts`` becomes the frame's item
        result: ``seconds``, ``crop``, ``samples``, ``zoom``, ``body_centre_px`` at least) and
        ``on_fail(id, message)`` for a frame that could not be rendered while the others go on.
        """
        raise NotImplementedError


ENGINES: Registry[RenderEngine] = Registry("render engine", __name__)
