"""Parameter forms generated from the project schema, with units and inline validation.

One page per schema section; each field gets an editor chosen from its type
(:mod:`app.schema_fields`): a check box, a choice list, a number with a unit list
(choosing another unit converts the number), or a TOML value line. Every edit is
sent as ``edited(path, value)``; the window applies it through the document and
calls :meth:`ProjectForms.show_error` with the batch mode's one-line message when
it does not validate.
"""

from __future__ import annotations

import math
from pathlib import Path

from PySide6.QtCore import Qt, QUrl, Signal
from PySide6.QtGui import QDesktopServices
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFormLayout, QGroupBox, QHBoxLayout, QLabel, QLineEdit,
                               QListView, QListWidget, QListWidgetItem, QPushButton, QScrollArea, QStackedWidget,
                               QVBoxLayout, QWidget)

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
        self.lists: dict[str, TableListForm] = {}
        for section in SECTIONS:
            # Optional sections ([orbit], [encounter]: fly-by scenes only) have their model inside the Optional;
            # a list of tables ([[bodies]]) gets a list of its tables and the selected one's generated fields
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
            elif section == "body" and "bodies" in ProjectModel.model_fields:
                self._add_body_page(form, model)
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
        """A section that is an array of tables: the list of its tables and the selected table's fields."""
        table = TableListForm(section, item, info)
        table.edited.connect(self.edited)
        self.lists[section] = table
        form.addRow(table)

    def _add_body_page(self, form: QFormLayout, model) -> None:
        """The Body page: the system's bodies ([body] or [[bodies]]), then the selected body's fields.

        The primary's fields are the generated ``body.*`` editors (the document writes them to the
        primary wherever the file gives it); a secondary's are the generated ``[[bodies]]`` table's.
        """
        info = ProjectModel.model_fields["bodies"]
        table = TableListForm("bodies", list_item_model(info.annotation), info)
        table.edited.connect(self.edited)
        self.lists["bodies"] = table
        form.addRow(table)
        primary = QWidget()
        inner = QFormLayout(primary)
        inner.setContentsMargins(0, 0, 0, 0)
        inner.setFieldGrowthPolicy(QFormLayout.AllNonFixedFieldsGrow)
        self._add_fields(inner, describe_section(model, "body"))
        table.set_primary_page(primary)
        form.addRow(primary)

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
        for table in self.lists.values():
            table.load(document)

    def show_error(self, path: str, message: str, field: str = "") -> None:
        """Show a validation message on the edited field (and on the field it names, when another)."""
        for target in dict.fromkeys(p for p in (path, field) if p in self.editors):
            self.editors[target].set_error(message)
        for table in self.lists.values():
            table.show_error(path, message, field)

    def clear_errors(self) -> None:
        """Remove every validation message."""
        for editor in self.editors.values():
            editor.set_error("")
        for table in self.lists.values():
            table.clear_errors()


def _add_table_fields(form: QFormLayout, specs, editors: dict, groups: dict, prefix: str) -> None:
    """Generated rows of one table's fields (nested tables as groups), editors keyed by path in the table."""
    for spec in specs:
        rel = spec.path[len(prefix) + 1:]
        if spec.kind == "section":
            group = QGroupBox(f"{spec.label} ({spec.path})")
            group.setToolTip(spec.tooltip())
            inner = QFormLayout(group)
            _add_table_fields(inner, list(spec.children), editors, groups, prefix)
            form.addRow(group)
            groups[rel] = group
            continue
        editor = FieldEditor(spec)
        editors[rel] = editor
        label = QLabel(spec.label + (" *" if spec.required else ""))
        label.setToolTip(spec.tooltip())
        label.setBuddy(editor.input)
        form.addRow(label, editor)


class TableListForm(QWidget):
    """The bodies of a system: their list (primary + ``[[bodies]]`` secondaries), Add/Remove, and the
    selected one's fields.

    A secondary's fields are generated from the ``[[bodies]]`` table's schema model like every other
    section's (titles, units, degrees for angles, tooltips, docs links; its ``orbit`` sub-table as a
    group); an edit of table ``i`` is sent as ``edited("bodies.<i>.<field>", value)``, Add as
    ``edited("bodies.<len>", table)`` (``edited("bodies", [table])`` for the first secondary of a
    [body] project) and Remove as ``edited("bodies.<i>", DELETE)``, so that the document validates them
    like any edit. The primary's fields are the Body page's ``body.*`` editors (:meth:`set_primary_page`).
    """

    edited = Signal(str, object)

    def __init__(self, section: str, item, info, parent=None):
        super().__init__(parent)
        self.section = section
        self.model = item
        self.document = None
        self.primary_page: QWidget | None = None
        self.rows: list[tuple[int | None, dict]] = []  # (index in [[bodies]] or None for [body], table)
        box = QVBoxLayout(self)
        box.setContentsMargins(0, 0, 0, 0)
        help_line = QLabel(f"<b>Bodies of the system</b> (<code>[body]</code> or <code>[[{section}]]</code>): "
                           f"{info.description or ''}")
        help_line.setWordWrap(True)
        help_line.setStyleSheet("color: #555;")
        box.addWidget(help_line)
        self.list = QListWidget()
        self.list.setObjectName(f"{section}_list")
        box.addWidget(self.list)
        buttons = QHBoxLayout()
        self.add_button = QPushButton("Add secondary")
        self.add_button.setToolTip("append a secondary on a circular orbit at 3 primary diameters "
                                   "(a starting point: edit its fields below)")
        self.remove_button = QPushButton("Remove")
        self.remove_button.setToolTip("remove the selected secondary (the primary stays: a system needs one)")
        buttons.addWidget(self.add_button)
        buttons.addWidget(self.remove_button)
        buttons.addStretch(1)
        box.addLayout(buttons)
        self.fields = QGroupBox("Secondary")
        form = QFormLayout(self.fields)
        form.setFieldGrowthPolicy(QFormLayout.AllNonFixedFieldsGrow)
        self.editors: dict[str, FieldEditor] = {}
        self.groups: dict[str, QGroupBox] = {}
        _add_table_fields(form, describe_section(item, section), self.editors, self.groups, section)
        for rel, editor in self.editors.items():
            editor.edited.connect(lambda _path, value, rel=rel: self._field_edited(rel, value))
        box.addWidget(self.fields)
        self.list.currentRowChanged.connect(self._show)
        self.add_button.clicked.connect(self.add_secondary)
        self.remove_button.clicked.connect(self.remove_selected)

    def set_primary_page(self, page: QWidget) -> None:
        """The widget with the primary's (``body.*``) editors, shown when the primary is selected."""
        self.primary_page = page

    # --- state --------------------------------------------------------------------------------------
    @property
    def current(self) -> int:
        """Row of the selected body (-1: none)."""
        return self.list.currentRow()

    def _index(self) -> int | None:
        row = self.current
        return self.rows[row][0] if 0 <= row < len(self.rows) else None

    def _is_primary(self, row: int) -> bool:
        if not 0 <= row < len(self.rows):
            return True
        index, table = self.rows[row]
        return index is None or table.get("role", self.model.model_fields["role"].default) == "primary"

    def load(self, document) -> None:
        """Show a document's bodies, keeping the selection where it can."""
        self.document = document
        raw = document.project.raw
        tables = raw.get(self.section) if isinstance(raw.get(self.section), list) else []
        self.rows = ([(None, raw.get("body") or {})] if "body" in raw or not tables else [])
        self.rows += [(k, t) for k, t in enumerate(tables) if isinstance(t, dict)]
        keep = self.current
        self.list.blockSignals(True)
        self.list.clear()
        for row, (index, table) in enumerate(self.rows):
            name = table.get("name", "body")
            role = "primary" if self._is_primary(row) else "secondary"
            where = "[body]" if index is None else f"[[{self.section}]] {index + 1}"
            self.list.addItem(QListWidgetItem(f"{name}  ({role}, {where})"))
        self.list.setCurrentRow(min(max(keep, 0), len(self.rows) - 1))
        self.list.blockSignals(False)
        shown = min(max(len(self.rows), 2), 5)  # rows shown before the list scrolls
        self.list.setFixedHeight(shown * max(self.list.sizeHintForRow(0), 12) + 2 * self.list.frameWidth() + 4)
        self._show(self.current)

    def select(self, name: str) -> None:
        """Select the body named ``name``."""
        for row, (_, table) in enumerate(self.rows):
            if table.get("name", "body") == name:
                self.list.setCurrentRow(row)
                return
        raise KeyError(name)

    def _show(self, row: int) -> None:
        primary = self._is_primary(row)
        self.fields.setVisible(not primary)
        if self.primary_page is not None:
            self.primary_page.setVisible(primary)
        self.remove_button.setEnabled(not primary)
        if primary:
            return
        table = self.rows[row][1]
        self.fields.setTitle(f"Secondary: {table.get('name', 'body')}")
        for rel, group in self.groups.items():
            group.setVisible(True)
        for rel, editor in self.editors.items():
            editor.set_value(self._value(table, rel))
            editor.set_error("")

    @staticmethod
    def _value(table: dict, rel: str):
        node = table
        for part in rel.split("."):
            if not isinstance(node, dict) or part not in node:
                return None
            node = node[part]
        return node

    # --- edits --------------------------------------------------------------------------------------
    def _field_edited(self, rel: str, value) -> None:
        index = self._index()
        if index is not None:
            self.edited.emit(f"{self.section}.{index}.{rel}", value)

    def add_secondary(self) -> None:
        """Append a secondary on a circular orbit at three primary diameters.

        A starting point the user edits: the schema needs a period or gm, so the orbit's gm is that of
        the primary at 2000 kg/m^3 (G = 6.674e-11 m^3 kg^-1 s^-2); the secondary is a fifth of its size.
        """
        if self.document is None:
            return
        model = self.document.project.model
        diameter = float(model.body.diameter)
        names = {b.name for b in model.all_bodies}
        name = next(f"moon{k}" for k in range(1, 1000) if f"moon{k}" not in names)
        gm = 6.674e-11 * 2000.0 * math.pi / 6.0 * diameter ** 3
        table = {"role": "secondary", "name": name, "diameter": f"{0.2 * diameter:.6g} m",
                 "orbit": {"a": f"{3.0 * diameter:.6g} m", "gm": f"{gm:.6g} m^3/s^2"}}
        tables = self.document.value(self.section)
        if isinstance(tables, list):
            self.edited.emit(f"{self.section}.{len(tables)}", table)
        else:  # a one-body project ([body]): the secondaries' list starts
            self.edited.emit(self.section, [table])

    def remove_selected(self) -> None:
        """Remove the selected secondary (never the primary)."""
        index = self._index()
        if index is not None and not self._is_primary(self.current):
            self.edited.emit(f"{self.section}.{index}", DELETE)

    def show_error(self, path: str, message: str, field: str = "") -> None:
        """Show a message on the selected secondary's field that ``path`` (or ``field``) names."""
        index = self._index()
        if index is None:
            return
        prefix = f"{self.section}.{index}."
        for target in dict.fromkeys((path, field)):
            if target and target.startswith(prefix) and target[len(prefix):] in self.editors:
                self.editors[target[len(prefix):]].set_error(message)

    def clear_errors(self) -> None:
        """Remove every validation message."""
        for editor in self.editors.values():
            editor.set_error("")
