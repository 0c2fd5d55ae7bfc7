"""An image label that reports the pixel value under the cursor."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QImage, QPixmap
from PySide6.QtWidgets import QLabel, QSizePolicy


def to_qimage(display: np.ndarray) -> QImage:
    """A 0..1 float image (H, W) or (H, W, 3) as an 8-bit QImage (copied)."""
    data = np.ascontiguousarray((255 * np.clip(display, 0, 1)).astype(np.uint8))
    h, w = data.shape[:2]
    if data.ndim == 2:
        return QImage(data.data, w, h, w, QImage.Format_Grayscale8).copy()
    return QImage(data.data, w, h, 3 * w, QImage.Format_RGB888).copy()


class ImageView(QLabel):
    """Shows an image scaled to fit; ``hovered(x, y, value)`` as the mouse moves over it."""

    hovered = Signal(int, int, object)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setAlignment(Qt.AlignCenter)
        self.setMouseTracking(True)
        self.setMinimumSize(200, 160)
        self.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Ignored)
        self.setStyleSheet("background: black; color: #aaa;")
        self.data: np.ndarray | None = None
        self._display: QImage | None = None

    def set_image(self, data: np.ndarray | None, display: np.ndarray | None = None, text: str = "") -> None:
        """Show ``display`` (0..1) for the values ``data``; None clears the view and shows ``text``."""
        self.data = data
        if data is None:
            self._display = None
            self.clear()
            self.setText(text)
            return
        self._display = to_qimage(display)
        self._refresh()

    def _refresh(self) -> None:
        if self._display is not None:
            self.setPixmap(QPixmap.fromImage(self._display).scaled(self.size(), Qt.KeepAspectRatio, Qt.FastTransformation))

    def resizeEvent(self, event) -> None:  # noqa: N802 (Qt naming)
        self._refresh()
        super().resizeEvent(event)

    def pixel_at(self, x: float, y: float) -> tuple[int, int] | None:
        """Image pixel under widget position (x, y), or None outside the image."""
        if self.data is None:
            return None
        h, w = self.data.shape[:2]
        scale = min(self.width() / w, self.height() / h)
        ox, oy = (self.width() - w * scale) / 2, (self.height() - h * scale) / 2
        u, v = int((x - ox) / scale), int((y - oy) / scale)
        return (u, v) if 0 <= u < w and 0 <= v < h else None

    def mouseMoveEvent(self, event) -> None:  # noqa: N802 (Qt naming)
        pos = event.position()
        hit = self.pixel_at(pos.x(), pos.y())
        if hit is not None:
            self.hovered.emit(hit[0], hit[1], self.data[hit[1], hit[0]])
        super().mouseMoveEvent(event)
