"""The 3D fly-by view: truth shape, trajectory, camera frusta, Sun direction and body axes (pyvistaqt).

MSAA is off (4x multisampling costs 2.5-3x per frame on llvmpipe). :meth:`SceneView.show_frame`
only moves what changes with the frame (body orientation, current frustum, axes, marker), so
scrubbing the timeline stays interactive.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtWidgets import QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

from . import scene3d, scene3d_bodies


class SceneView(QWidget):
    """pyvista ``QtInteractor`` with the fly-by scene of one project."""

    def __init__(self, parent=None, max_faces: int = 40_000):
        super().__init__(parent)
        from pyvistaqt import QtInteractor

        self.max_faces = max_faces
        self.plotter = QtInteractor(self, multi_samples=0, line_smoothing=False, point_smoothing=False)
        self.plotter.disable_anti_aliasing()
        self.plotter.set_background("#10141c")
        self.caption = QLabel("no scene yet")
        self.caption.setWordWrap(True)
        self.fit_all = QPushButton("Whole fly-by")
        self.fit_body = QPushButton("Body")
        self.fit_all.clicked.connect(self.view_all)
        self.fit_body.clicked.connect(self.view_body)
        row = QHBoxLayout()
        row.addWidget(self.fit_all)
        row.addWidget(self.fit_body)
        row.addWidget(self.caption, 1)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.plotter.interactor, 1)
        layout.addLayout(row)
        self._arrays = None
        self._instrument = None
        self._actors: dict[str, object] = {}
        self.shown_frame = -1

    def set_scene(self, arrays: dict, vertices: np.ndarray, faces: np.ndarray, instrument) -> None:
        """Draw a computed scene (scene-stage arrays, truth mesh in body axes, instrument model)."""
        p = self.plotter
        p.clear()
        self._actors.clear()
        self._arrays, self._instrument = arrays, instrument
        from pipeline.render.quicklook import decimate

        vertices, faces = decimate(vertices, faces, self.max_faces)  # facets below a pixel are invisible anyway
        radius = float(np.linalg.norm(vertices, axis=1).max())
        self._radius = radius
        self._actors["body"] = p.add_mesh(scene3d.truth_mesh(vertices, faces), color="#b9aa94", smooth_shading=False,
                                          ambient=0.12, name="body", render=False)
        for j, (v, f) in enumerate(scene3d_bodies.secondaries(arrays)):  # a multiple system's other bodies
            self._actors[f"secondary{j}"] = p.add_mesh(scene3d.truth_mesh(*decimate(v, f, self.max_faces)),
                                                       color=scene3d_bodies.COLOUR, smooth_shading=False,
                                                       ambient=0.12, name=f"secondary{j}", render=False)
        import pyvista as pv

        p.remove_all_lights()  # lit by the Sun only: the terminator shows the illumination of the frame
        self._sun_light = pv.Light(focal_point=(0.0, 0.0, 0.0), light_type="scene light")
        p.add_light(self._sun_light)
        p.add_mesh(scene3d.trajectory(arrays), color="#4fc3f7", line_width=2, name="trajectory", lighting=False,
                   render=False)
        count = int(arrays["t_s"].size)
        sampled = scene3d.sampled_frames(count)
        short = 0.3 * float(np.linalg.norm(arrays["rel_r_m"], axis=1).min())
        p.add_mesh(scene3d.frusta(arrays, sampled, instrument, length=short), color="#78909c", line_width=1,
                   name="frusta", lighting=False, render=False)
        reach = float(np.linalg.norm(arrays["rel_r_m"], axis=1).min())
        self._sun_length = max(3 * radius, 0.3 * reach)
        p.add_axes()
        self.show_frame(int(np.argmin(arrays["distance_m"])))
        self.view_all()

    def view_all(self) -> None:
        """Fit the whole trajectory in the view."""
        if self._arrays is not None:
            self.plotter.view_vector((0.3, -1.0, 0.6))
            self.plotter.reset_camera()
            self.plotter.render()

    def view_body(self) -> None:
        """Look at the body from the current camera's side, the body filling about a third of the view."""
        if self._arrays is None:
            return
        k = max(self.shown_frame, 0)
        r = self._radius
        self.plotter.reset_camera(bounds=(-3 * r, 3 * r, -3 * r, 3 * r, -3 * r, 3 * r))
        direction = np.asarray(self._arrays["rel_r_m"][k], dtype=np.float64)
        self.plotter.camera.focal_point = (0.0, 0.0, 0.0)
        self.plotter.camera.position = tuple(direction / np.linalg.norm(direction) * 12 * r)
        self.plotter.render()

    def show_frame(self, k: int) -> None:
        """Rotate the body to frame ``k`` and draw its frustum, camera, Sun direction and axes."""
        if self._arrays is None:
            return
        a, p = self._arrays, self.plotter
        self._actors["body"].user_matrix = scene3d.body_matrix(a, k)
        for j in range(len(scene3d_bodies.secondaries(a))):
            self._actors[f"secondary{j}"].user_matrix = scene3d_bodies.secondary_matrix(a, k, j)
        p.add_mesh(scene3d.frusta(a, [k], self._instrument), color="#ffca28", line_width=3, name="current",
                   lighting=False, reset_camera=False, render=False)
        p.add_mesh(scene3d.sun_arrow(a, k, self._sun_length, start=1.3 * self._radius), color="#fff176", name="sun",
                   lighting=False, reset_camera=False, render=False)
        self._sun_light.position = tuple(np.asarray(a["sun_dir"][k], dtype=np.float64) * 1e3 * self._sun_length)
        for i, (line, colour) in enumerate(scene3d.body_axes(a, k, 1.8 * self._radius)):
            p.add_mesh(line, color=colour, line_width=3, name=f"axis{i}", lighting=False,
                       reset_camera=False, render=False)
        p.add_points(np.asarray(a["rel_r_m"][k:k + 1], dtype=np.float64), color="#ffca28", point_size=10,
                     render_points_as_spheres=False, name="camera", reset_camera=False, render=False)
        self.shown_frame = k
        self.caption.setText(f"frame {k}: ICRF axes centred on the body; yellow: camera and frustum, "
                             "light yellow arrow: Sun, red/green/blue: body x/y/z (pole), cyan: trajectory")
        p.render()

    def screenshot(self) -> np.ndarray:
        """The rendered view as an RGB array."""
        return self.plotter.screenshot(return_img=True)

    def close_view(self) -> None:
        """Release the VTK render window."""
        self.plotter.close()
