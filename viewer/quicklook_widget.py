"""Live quick-look preview of the spacecraft camera (Qt widget over :class:`QuickLookService`).

The OpenGL context lives on the renderer's own thread (EGL would otherwise stay current on the GUI
thread and block Qt's and VTK's GLX contexts, and could not be made current where VTK's is). Each :meth:`QuickLookWidget.show_frame` submits a
render; only the latest request is served, and finished images come back to the GUI thread through
a queued signal, so scrubbing never freezes the window.
"""

from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QImage, QPixmap
from PySide6.QtWidgets import QLabel, QSizePolicy, QVBoxLayout, QWidget


def frame_facts(arrays: dict, k: int) -> str:
    """One line of facts of frame ``k``: time from CA, distance, phase, apparent size, GSD."""
    a = arrays
    return (f"frame {k}: t = {a['t_s'][k]:+.2f} s from CA, distance {a['distance_m'][k] / 1e3:.3f} km, "
            f"phase {math.degrees(a['phase_rad'][k]):.1f} deg, apparent size {a['apparent_diameter_px'][k]:.1f} px, "
            f"GSD {a['gsd_m'][k]:.2f} m/px")


def preview_optics(instrument, max_side: int) -> tuple[int, int, float]:
    """Preview width, height [px] and focal length [px]: the instrument's field of view, its long side at
    most ``max_side`` (a preview shown in a widget needs no more than the screen shows)."""
    scale = min(1.0, max_side / max(instrument.width, instrument.height))
    w, h = max(1, round(instrument.width * scale)), max(1, round(instrument.height * scale))
    return w, h, instrument.focal_length / instrument.pixel_pitch * w / instrument.width


#: Sub-pixels per preview pixel side. One shading sample per pixel left isolated black pixels on the limb
#: (the interpolated normal of a grazing facet turned from the Sun: aliasing of sub-pixel relief, which a
#: pixel average removes, as Cycles' does); 2 x 2 costs 4x the fragments of a preview of at most
#: ``max_side`` pixels (tests/test_quicklook_specks.py).
PREVIEW_SUPERSAMPLE = 2


def _preview_options() -> dict:
    from pipeline.render.lod import FACET_PX

    # level of detail from the apparent size (pipeline/render/lod.py), facets of about FACET_PX *output* pixels:
    # the level is chosen in sub-pixels, and sub-pixels need no finer mesh (on llvmpipe triangles are the cost)
    return {"lod": True, "facet_px": FACET_PX * PREVIEW_SUPERSAMPLE}


def preview_request(arrays: dict, model, k: int, max_side: int) -> tuple[tuple, dict]:
    """Arguments of :meth:`pipeline.render.quicklook.QuickLookRenderer.render` for the preview of frame ``k``."""
    from pipeline.render.job import model_albedo
    from pipeline.render.quicklook import QuickLookFrame

    from .scene3d_bodies import secondaries

    inst, body = model.instrument, model.body
    poses = tuple((arrays["sec_pos_body_m"][k, j], arrays["R_body_from_sec"][k, j])
                  for j in range(len(secondaries(arrays))))
    frame = QuickLookFrame(arrays["cam_pos_body_m"][k], arrays["R_cam_from_body"][k].T, arrays["sun_dir_body"][k],
                           poses)
    w, h, focal = preview_optics(inst, max_side)
    return ((frame, w, h, focal, w / 2, h / 2, body.reflectance, model_albedo(body), body.roughness),
            {"supersample": PREVIEW_SUPERSAMPLE})


class QuickLookWidget(QWidget):
    """Preview image and frame facts (time, distance, phase angle, apparent size, GSD)."""

    rendered = Signal(int, object)  # frame index, (radiance, alpha)
    frame_shown = Signal(int)

    def __init__(self, parent=None, max_side: int = 1024):
        super().__init__(parent)
        self.max_side = int(max_side)  # preview pixels on the long side (the instrument's field of view kept)
        self.image = QLabel("no scene yet")
        self.image.setAlignment(Qt.AlignCenter)
        self.image.setMinimumSize(240, 192)
        self.image.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Ignored)
        self.image.setStyleSheet("background: black; color: #aaa;")
        self.facts = QLabel("")
        self.facts.setWordWrap(True)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.image, 1)
        layout.addWidget(self.facts)
        self._service = None
        self._scene = None
        self.last_image: np.ndarray | None = None
        self.shown_frame = -1
        self.requested_frame = -1
        self.rendered.connect(self._on_rendered, Qt.QueuedConnection)

    def set_scene(self, arrays: dict, vertices: np.ndarray, faces: np.ndarray, model) -> None:
        """Use a computed scene (arrays of the scene stage, truth mesh, validated project model)."""
        from pipeline.render.quicklook import QuickLookService

        self.close_service()
        self._scene = (arrays, model)
        from pipeline.render.job import model_albedo
        from pipeline.render.quicklook import QuickLookBody

        from .scene3d_bodies import secondaries

        # a multiple system: the other bodies with their own surfaces (their meshes ride with the arrays)
        others = [QuickLookBody(v, f, b.reflectance, model_albedo(b), b.roughness)
                  for (v, f), b in zip(secondaries(arrays), model.secondaries)]
        self._service = QuickLookService(vertices, faces, secondaries=others, **_preview_options())

    def show_frame(self, k: int) -> None:
        """Request the preview of frame ``k`` (latest request wins)."""
        if self._service is None:
            return
        arrays, model = self._scene
        self.requested_frame = k
        args, kwargs = preview_request(arrays, model, k, self.max_side)
        future = self._service.submit(*args, **kwargs)
        future.add_done_callback(lambda f, k=k: None if f.cancelled() or f.exception() else self._deliver(k, f.result()))
        self.facts.setText(frame_facts(arrays, k))

    def _deliver(self, k: int, result) -> None:
        try:
            self.rendered.emit(k, result)
        except RuntimeError:  # the widget was deleted while the frame rendered
            pass

    def _on_rendered(self, k: int, result) -> None:
        radiance, _alpha = result
        peak = float(radiance.max()) or 1.0
        grey = (255 * np.clip(radiance / peak, 0, 1) ** (1 / 2.2)).astype(np.uint8)
        self.last_image = grey
        self.shown_frame = k
        h, w = grey.shape
        qimage = QImage(grey.data, w, h, w, QImage.Format_Grayscale8).copy()
        self.image.setPixmap(QPixmap.fromImage(qimage).scaled(self.image.size(), Qt.KeepAspectRatio,
                                                               Qt.SmoothTransformation))
        self.frame_shown.emit(k)

    def close_service(self) -> None:
        """Stop the render thread."""
        if self._service is not None:
            self._service.close()
            self._service = None

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt naming)
        self.close_service()
        super().closeEvent(event)
