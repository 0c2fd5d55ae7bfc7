"""Parameter forms generated from the project schema, with units and inline validation.

One page per schema section; each field gets an editor chosen from its type
(:mod:`app.schema_fields`): a check box, a choice list, a number with a unit list
(choosing another unit converts the number), or a TOML value line. Every edit is
sent as ``edited(path, value)``; the window applies it through the document and
calls :meth:`ProjectForms.show_error` with the batch mode's one-line message when
it does not validate.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, QUrl, Signal
from PySide6.QtGui import QDesktopServices
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFormLayout, QGroupBox, QHBoxLayout, QLabel, QLineEdit,
                               QListView, QListWidget, QListWidgetItem, QScrollArea, QStackedWidget, QVBoxLayout,
                               QWidget)

from pipeline.project.schema import SECTIONS, ProjectModel

from .document import DELETE
from .schema_fields import (FieldSpec, _unwrap_optional, convert_quantity, describe_section, doc_anchor, format_value,
                            list_item_model, parse_value, shown_quantity)

ERROR_STYLE = "color: #c62828;"

#: The project-file reference the forms link each field to (generated from the schema, anchors = dotted paths).
REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "project-file.md"


def docs_url(anchor: str) -> QUrl:
    """URL of a field's entry in docs/project-file.md (``file://.../project-file.md#body.diameter``)."""
    url = QUrl.fromLocalFile(str(REFERENCE))
    url.setFragment(anchor)
    return url


def docs_link(anchor: str) -> QLabel:
    """A small '?' link that opens the field's entry in the project-file reference."""
    link = QLabel(f'<a href="{docs_url(anchor).toString()}">?</a>')
    link.setObjectName("docs_link")
    link.setToolTip(f"open docs/project-file.md#{anchor}")
    link.setTextInteractionFlags(Qt.LinksAccessibleByMouse)
    link.linkActivated.connect(lambda href: QDesktopServices.openUrl(QUrl(href)))
    link.setProperty("anchor", anchor)
    return link


class FieldEditor(QWidget):
    """Editor of one field; emits ``edited(path, value)`` when the user commits a change."""

    edited = Signal(str, object)

    def __init__(self, spec: FieldSpec, parent=None):
        super().__init__(parent)
        self.spec = spec
        self._loading = False
        row = QHBoxLayout()
        row.setContentsMargins(0, 0, 0, 0)
        self.error = QLabel("")
        self.error.setStyleSheet(ERROR_STYLE)
        self.error.setWordWrap(True)
        self.error.hide()
        box = QVBoxLayout(self)
        box.setContentsMargins(0, 0, 0, 0)
        box.setSpacing(1)
        box.addLayout(row)
        box.addWidget(self.error)
        self.setToolTip(spec.tooltip())
        self.unit = None
        if spec.kind == "bool":
            self.input = QCheckBox()
            self.input.toggled.connect(lambda on: self._emit(bool(on)))
        elif spec.kind == "choice":
            self.input = QComboBox()
            self.input.addItems([str(c) for c in spec.choices])
            self.input.activated.connect(lambda i: self._emit(spec.choices[i]))
        else:
            self.input = QLineEdit()
            self.input.editingFinished.connect(self._commit_text)
            if spec.kind == "quantity":
                self.unit = QComboBox()
                self.unit.addItems(spec.units)
                self.unit.currentTextChanged.connect(self._unit_changed)
        row.addWidget(self.input, 1)
        if self.unit is not None:
            row.addWidget(self.unit)
        self.link = docs_link(spec.anchor)
        row.addWidget(self.link)
        self._unit_shown = ""

    def _emit(self, value) -> None:
        if not self._loading:
            self.edited.emit(self.spec.path, value)

    def _commit_text(self) -> None:
        text = self.input.text().strip()
        if self._loading or text == self._shown_text:
            return
        if not text:
            self._emit(DELETE)
        elif self.spec.kind == "quantity":
            self._emit(f"{text} {self.unit.currentText()}")
        else:
            self._emit(parse_value(text))

    def _unit_changed(self, unit: str) -> None:
        if self._loading or not self.input.text().strip() or not self._unit_shown:
            self._unit_shown = unit
            return
        try:
            number = convert_quantity(self.input.text().strip(), self._unit_shown, unit, self.spec.dimension)
        except (ValueError, KeyError):
            return
        self._unit_shown = unit
        self._emit(f"{number} {unit}")

    def set_value(self, value) -> None:
        """Show a value as written in the file (``None``: left out, the default is shown greyed)."""
        self._loading = True
        try:
            shown = self.spec.default if value is None else value
            if self.spec.kind == "bool":
                self.input.setChecked(bool(shown))
            elif self.spec.kind == "choice":
                self.input.setCurrentIndex(max(0, [str(c) for c in self.spec.choices].index(str(shown)))
                                           if str(shown) in [str(c) for c in self.spec.choices] else 0)
            elif self.spec.kind == "quantity":
                number, unit = shown_quantity(shown, self.spec)  # radians shown in degrees
                if unit and self.unit.findText(unit) < 0:
                    self.unit.addItem(unit)
                if unit:
                    self.unit.setCurrentText(unit)
                self._unit_shown = self.unit.currentText()
                self._set_text(number if value is not None else "", number)
            else:
                self._set_text(format_value(value) if value is not None else "", format_value(shown))
        finally:
            self._loading = False

    def _set_text(self, text: str, placeholder: str) -> None:
        self.input.setText(text)
        self.input.setPlaceholderText(placeholder)
        self._shown_text = text

    def set_error(self, message: str) -> None:
        """Show (or clear, with '') the validation message under the field."""
        self.error.setText(message)
        self.error.setVisible(bool(message))
        self.input.setStyleSheet("border: 1px solid #c62828;" if message else "")


class SectionList(QListWidget):
    """Section names flowing in rows across the dock's width, every one visible whatever the window size.

    The forms had one vertical tab per section on the left: some twenty tabs need about 1 200 px, so at
    the default window size the last visible one was cut ("sensor") and the rest needed the scroll arrows.
    """

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setViewMode(QListView.ListMode)
        self.setFlow(QListView.LeftToRight)
        self.setWrapping(True)
        self.setResizeMode(QListView.Adjust)
        self.setSpacing(1)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
        self.setVerticalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
        self.setStyleSheet("QListWidget::item { padding: 1px 5px; border: 1px solid #ccc; border-radius: 3px; }"
                           "QListWidget::item:selected { background: #1f77b4; color: white; }")

    def fit_height(self) -> None:
        """Grow to show every row of names (called on resize and when names are added)."""
        if not self.count():
            return
        bottom = max(self.visualItemRect(self.item(i)).bottom() for i in range(self.count()))
        self.setFixedHeight(bottom + 2 * self.frameWidth() + 4)

    def resizeEvent(self, event) -> None:  # noqa: N802 (Qt naming)
        super().resizeEvent(event)
        self.doItemsLayout()
        self.fit_height()


class ProjectForms(QWidget):
    """All sections' forms, one page per section chosen from :class:`SectionList`; ``edited(path, value)``
    for every committed edit. Pages are addressed like a tab widget's (:meth:`setCurrentIndex`,
    :meth:`tabText`, :meth:`count`)."""

    edited = Signal(str, object)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.sections = SectionList()
        self.pages = QStackedWidget()
        box = QVBoxLayout(self)
        box.setContentsMargins(0, 0, 0, 0)
        box.setSpacing(2)
        box.addWidget(self.sections)
        box.addWidget(self.pages, 1)
        self.sections.currentRowChanged.connect(self.pages.setCurrentIndex)
        self.editors: dict[str, FieldEditor] = {}
        self.labels: dict[str, QLabel] = {}
        for section in SECTIONS:
            # Optional sections ([orbit], [encounter]: fly-by scenes only) have their model inside the Optional;
            # a list of tables ([[bodies]]) has one TOML value editor for the whole array and its item fields' help
            info = ProjectModel.model_fields[section]
            model = _unwrap_optional(info.annotation)[0]
            item = list_item_model(model)
            page = QWidget()
            form = QFormLayout(page)
            form.setFieldGrowthPolicy(QFormLayout.AllNonFixedFieldsGrow)
            shown = item or model
            doc = QLabel(shown.__doc__.strip().splitlines()[0] if getattr(shown, "__doc__", None) else "")
            doc.setWordWrap(True)
            doc.setStyleSheet("color: #555;")
            head = QHBoxLayout()
            head.addWidget(doc, 1)
            head.addWidget(docs_link(doc_anchor(section)))
            form.addRow(head)
            if item is not None:
                self._add_list_section(form, section, info, item)
            else:
                self._add_fields(form, describe_section(model, section))
            scroll = QScrollArea()
            scroll.setWidgetResizable(True)
            scroll.setWidget(page)
            self.addTab(scroll, section)
            self.setTabToolTip(self.count() - 1, f"[{section}]: {doc.text()}")
        self.sections.setCurrentRow(0)
        self.sections.fit_height()

    # --- pages, addressed as a tab widget's ---------------------------------------------------------
    def addTab(self, page: QWidget, name: str) -> int:  # noqa: N802 (the QTabWidget spelling)
        """Add a section page; returns its index."""
        self.sections.addItem(QListWidgetItem(name))
        return self.pages.addWidget(page)

    def count(self) -> int:
        """Number of section pages."""
        return self.pages.count()

    def tabText(self, index: int) -> str:  # noqa: N802
        """Section name of page ``index``."""
        return self.sections.item(index).text()

    def setTabToolTip(self, index: int, tip: str) -> None:  # noqa: N802
        """Tooltip of a section name."""
        self.sections.item(index).setToolTip(tip)

    def currentIndex(self) -> int:  # noqa: N802
        """Index of the page shown."""
        return self.pages.currentIndex()

    def setCurrentIndex(self, index: int) -> None:  # noqa: N802
        """Show page ``index``."""
        self.sections.setCurrentRow(index)

    def widget(self, index: int) -> QWidget:
        """Page ``index``."""
        return self.pages.widget(index)

    def _add_list_section(self, form: QFormLayout, section: str, info, item) -> None:
        """A section that is an array of tables: one editor for the array, then what each table may hold."""
        spec = FieldSpec(section, "value", description=info.description or "", title=info.title or "",
                         default=None, required=info.is_required())
        editor = FieldEditor(spec)
        editor.edited.connect(self.edited)
        self.editors[section] = editor
        label = QLabel(spec.label + (" *" if spec.required else ""))
        label.setToolTip(spec.tooltip())
        form.addRow(label, editor)
        lines = [f"<b>each [[{section}]] table:</b>"]
        for child in describe_section(item, section):
            unit = f" [{child.display_unit}]" if child.dimension else ""
            lines.append(f"{child.label}{unit} (<code>{child.name}</code>): {child.help}")
        rows = QLabel("<br>".join(lines))
        rows.setWordWrap(True)
        rows.setStyleSheet("color: #555;")
        form.addRow(rows)

    def _add_fields(self, form: QFormLayout, specs: list[FieldSpec]) -> None:
        for spec in specs:
            if spec.kind == "section":
                group = QGroupBox(f"{spec.label} ({spec.path})")
                group.setToolTip(spec.tooltip())
                inner = QFormLayout(group)
                self._add_fields(inner, list(spec.children))
                form.addRow(group)
                continue
            editor = FieldEditor(spec)
            editor.edited.connect(self.edited)
            self.editors[spec.path] = editor
            label = QLabel(spec.label + (" *" if spec.required else ""))
            label.setToolTip(spec.tooltip())
            label.setBuddy(editor.input)
            form.addRow(label, editor)
            self.labels[spec.path] = label

    def load(self, document) -> None:
        """Show every field of a document's project and clear the messages."""
        for path, editor in self.editors.items():
            editor.set_value(document.value(path))
            editor.set_error("")

    def show_error(self, path: str, message: str, field: str = "") -> None:
        """Show a validation message on the edited field (and on the field it names, when another)."""
        for target in dict.fromkeys(p for p in (path, field) if p in self.editors):
            self.editors[target].set_error(message)

    def clear_errors(self) -> None:
        """Remove every validation message."""
        for editor in self.editors.values():
            editor.set_error("")
