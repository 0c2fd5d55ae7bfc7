"""Timeline: frame slider, play/pause and frame step, and the frame's calendar time in UTC and TDB.

Emits ``frame_changed(k)``. The clock texts come from :func:`pipeline.timescales.calendar_texts`
(leap seconds from the bundled table; a leap second reads ``23:59:60``), computed once per scene.
"""

from __future__ import annotations

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import QHBoxLayout, QLabel, QPushButton, QSlider, QSpinBox, QWidget


class Timeline(QWidget):
    """Slider over the sampled frames with play/pause and step buttons."""

    frame_changed = Signal(int)

    def __init__(self, parent=None, interval_ms: int = 120):
        super().__init__(parent)
        self.slider = QSlider(Qt.Horizontal)
        self.back = QPushButton("◀")
        self.play = QPushButton("Play")
        self.play.setCheckable(True)
        self.forward = QPushButton("▶")
        self.spin = QSpinBox()
        self.label = QLabel("")
        self.clock = QLabel("")
        self.clock.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.clock.setToolTip("mid-exposure time of the frame: UTC (with leap seconds) and TDB (the "
                              "project's time scale)")
        self._clock: tuple[list[str], list[str]] | None = None
        for button, tip in ((self.back, "previous frame"), (self.forward, "next frame"),
                            (self.play, "play/pause the fly-by")):
            button.setToolTip(tip)
        row = QHBoxLayout(self)
        row.setContentsMargins(0, 0, 0, 0)
        row.addWidget(self.back)
        row.addWidget(self.play)
        row.addWidget(self.forward)
        row.addWidget(self.slider, 1)
        row.addWidget(self.spin)
        row.addWidget(self.label)
        row.addWidget(self.clock)
        self.timer = QTimer(self)
        self.timer.setInterval(interval_ms)
        self.timer.timeout.connect(self._tick)
        self.slider.valueChanged.connect(self._changed)
        self.spin.valueChanged.connect(self.slider.setValue)
        self.back.clicked.connect(lambda: self.step(-1))
        self.forward.clicked.connect(lambda: self.step(1))
        self.play.toggled.connect(self._toggle)
        self.set_count(0)

    def set_count(self, count: int, current: int = 0) -> None:
        """Use ``count`` frames and show frame ``current``."""
        enabled = count > 0
        for w in (self.slider, self.spin, self.back, self.forward, self.play):
            w.setEnabled(enabled)
        self.slider.blockSignals(True)
        self.slider.setRange(0, max(0, count - 1))
        self.spin.setRange(0, max(0, count - 1))
        self.slider.setValue(current)
        self.slider.blockSignals(False)
        self.label.setText(f"of {count}" if enabled else "no frames")
        if self._clock is not None and len(self._clock[0]) != count:
            self._clock = None  # times of another scene
        self._show_clock(current)
        if enabled:
            self._changed(current)

    def set_clock(self, tdb_jd1, tdb_jd2) -> None:
        """Use these frame times (two-part TDB Julian dates, one per frame) for the calendar readout."""
        from pipeline.timescales import calendar_texts, leap_seconds_expire

        utc, tdb = calendar_texts(tdb_jd1, tdb_jd2)
        self._clock = (utc, tdb)
        expires = leap_seconds_expire()
        late = any(u[:10] > expires for u in utc)
        self.clock.setToolTip(self.clock.toolTip().split("\n")[0] + (
            f"\nUTC after {expires} assumes no leap second beyond the bundled table" if late else ""))
        self._show_clock(self.slider.value())

    def clock_text(self, k: int) -> str:
        """The readout of frame ``k`` ('' without frame times)."""
        if self._clock is None or not 0 <= k < len(self._clock[0]):
            return ""
        return f"UTC {self._clock[0][k]}  ·  TDB {self._clock[1][k]}"

    def _show_clock(self, k: int) -> None:
        self.clock.setText(self.clock_text(k))

    @property
    def frame(self) -> int:
        """The current frame index."""
        return self.slider.value()

    def step(self, n: int) -> None:
        """Move ``n`` frames (clamped)."""
        self.slider.setValue(min(self.slider.maximum(), max(0, self.slider.value() + n)))

    def _changed(self, k: int) -> None:
        self.spin.blockSignals(True)
        self.spin.setValue(k)
        self.spin.blockSignals(False)
        self._show_clock(k)
        self.frame_changed.emit(k)

    def _toggle(self, on: bool) -> None:
        self.play.setText("Pause" if on else "Play")
        if on:
            if self.slider.value() >= self.slider.maximum():
                self.slider.setValue(0)
            self.timer.start()
        else:
            self.timer.stop()

    def _tick(self) -> None:
        if self.slider.value() >= self.slider.maximum():
            self.play.setChecked(False)
        else:
            self.step(1)
