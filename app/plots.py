"""Matplotlib figures embedded in Qt (imported on first use, keeping start-up short)."""

from __future__ import annotations

from PySide6.QtWidgets import QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget

from pipeline import figure_ticks


class PlotPane(QWidget):
    """A matplotlib figure; the canvas is made when first drawn."""

    def __init__(self, parent=None, size=(7.0, 4.0)):
        super().__init__(parent)
        self._size = size
        self.figure = None
        self.canvas = None
        self._layout = QVBoxLayout(self)
        self._layout.setContentsMargins(0, 0, 0, 0)

    def fresh_figure(self):
        """Clear (or make) the figure and return it."""
        if self.figure is None:
            from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
            from matplotlib.figure import Figure

            self.figure = Figure(figsize=self._size, dpi=90, layout="constrained")
            self.canvas = FigureCanvasQTAgg(self.figure)
            self._layout.addWidget(self.canvas)
            self.canvas.mpl_connect("draw_event", self._declutter)
            self.canvas.mpl_connect("resize_event", lambda event: figure_ticks.reset(self.figure))
        self.figure.clear()
        figure_ticks.reset(self.figure)
        return self.figure

    def _declutter(self, event) -> None:
        """After each draw: hide tick labels that overlap (the report's rule, at the pane's size); one
        more draw when any were hidden (the next finds none and stops)."""
        if figure_ticks.declutter(self.figure, event.renderer):
            self.canvas.draw_idle()

    def draw(self) -> None:
        """Redraw the canvas."""
        if self.canvas is not None:
            self.canvas.draw_idle()


class NumericItem(QTableWidgetItem):
    """A table cell that sorts by its number (text shown formatted)."""

    def __init__(self, value):
        text = "" if value is None else (f"{value:.6g}" if isinstance(value, float) else str(value))
        super().__init__(text)
        self._value = value

    def __lt__(self, other) -> bool:
        a, b = self._value, getattr(other, "_value", other.text())
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            return a < b
        return str(a) < str(b)


def fill_table(table: QTableWidget, headers: list[str], rows: list[list]) -> None:
    """Replace a table's content (sortable numeric cells)."""
    sorting = table.isSortingEnabled()
    table.setSortingEnabled(False)
    table.clear()
    table.setColumnCount(len(headers))
    table.setHorizontalHeaderLabels(headers)
    table.setRowCount(len(rows))
    for i, row in enumerate(rows):
        for j, value in enumerate(row):
            table.setItem(i, j, NumericItem(value))
    table.resizeColumnsToContents()
    table.setSortingEnabled(sorting)
