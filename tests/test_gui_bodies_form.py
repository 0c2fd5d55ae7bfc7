"""The Body page of a multiple system: the list of bodies, Add secondary / Remove, and the selected body's
fields generated from the schema, edits written to ``bodies[i]`` (Hera example: Didymos + Dimorphos)."""

from __future__ import annotations

import shutil

import pytest

pytest.importorskip("PySide6")

from conftest import EXAMPLES  # noqa: E402
from gui_helpers import close_window, gui_state, open_window, save_shot  # noqa: E402,F401 (gui_state: fixture)

from pipeline.project import load_project  # noqa: E402
from pipeline.project.schema import SECTIONS  # noqa: E402


def _commit(editor, text: str) -> None:
    """Type ``text`` into a field editor and commit it as the user does (focus leaving the line)."""
    editor.input.setText(text)
    editor.input.editingFinished.emit()


def _rows(table) -> list[str]:
    return [table.list.item(i).text() for i in range(table.list.count())]


def test_bodies_form_edits_adds_and_removes_bodies_of_the_hera_system(qtbot, tmp_path, monkeypatch):
    path = tmp_path / "hera.sispo"
    shutil.copy(EXAMPLES / "hera_didymos_dimorphos.sispo", path)
    win = open_window(qtbot, path, cache_dir=tmp_path / "cache", wait_preview=False)
    try:
        forms = win.forms
        forms.setCurrentIndex(SECTIONS.index("body"))
        table = forms.lists["bodies"]
        rows = _rows(table)
        assert len(rows) == 2 and rows[0].startswith("Didymos  (primary") and rows[1].startswith("Dimorphos  (secondary")
        # the primary selected: the Body page's own body.* editors, written to [[bodies]] 1 (no "give the primary once")
        assert table.primary_page.isVisibleTo(forms) and not table.fields.isVisibleTo(forms)
        assert forms.editors["body.diameter"].input.text() == "780"
        _commit(forms.editors["body.diameter"], "790")
        assert not forms.editors["body.diameter"].error.isVisibleTo(forms), forms.editors["body.diameter"].error.text()
        assert win.document.value("bodies.0.diameter") == "790 m" and "body" not in win.document.project.raw
        assert win.document.project.model.body.diameter == 790.0
        # Dimorphos: its generated fields, the orbit as a nested group, angles in degrees
        table.select("Dimorphos")
        assert table.fields.isVisibleTo(forms) and not table.primary_page.isVisibleTo(forms)
        assert table.groups["orbit"].title().startswith("Orbit about the primary")
        a = table.editors["orbit.a"]
        assert (a.input.text(), a.unit.currentText()) == ("1.19", "km")
        assert table.editors["orbit.M"].unit.currentText() == "deg" and table.editors["orbit.M"].input.text() == "40"
        assert "Semi-major axis" in a.toolTip() and a.link.property("anchor") == "bodies.orbit.a"
        _commit(a, "1.25")
        assert win.document.value("bodies.1.orbit.a") == "1.25 km"
        assert win.document.project.model.secondaries[0].orbit.a == pytest.approx(1250.0)
        win.undo()  # undo/redo step through the table's edits and the form follows
        assert table.editors["orbit.a"].input.text() == "1.19" and table.rows[table.current][1]["name"] == "Dimorphos"
        win.redo()
        assert table.editors["orbit.a"].input.text() == "1.25"
        # an invalid value: the batch mode's one-line message under the field, the document unchanged
        a = table.editors["orbit.a"]
        _commit(a, "-3")
        assert a.error.isVisibleTo(forms) and "bodies.1.orbit.a" in a.error.text() and "\n" not in a.error.text()
        assert win.document.project.model.secondaries[0].orbit.a == pytest.approx(1250.0)
        forms.widget(SECTIONS.index("body")).ensureWidgetVisible(table.editors["orbit.period"], 0, 0)
        forms.widget(SECTIONS.index("body")).ensureWidgetVisible(table.list, 0, 0)  # the list and the orbit
        save_shot(win.params_dock, "forms_bodies", readme=True)
        # the saved file round-trips (comments kept: the text was edited in place)
        win.document.save()
        saved = load_project(path)
        assert saved.model.secondaries[0].orbit.a == pytest.approx(1250.0) and saved.model.body.diameter == 790.0
        assert "Naidu et al. 2020" in path.read_text()
        # Add secondary, then Remove it
        table.add_button.click()
        assert [b.name for b in win.document.project.model.all_bodies] == ["Didymos", "Dimorphos", "moon1"]
        moon = win.document.project.model.secondaries[1]
        assert moon.orbit.a == pytest.approx(3 * 790.0) and moon.diameter == pytest.approx(0.2 * 790.0)
        table.select("moon1")
        assert table.remove_button.isEnabled()
        table.remove_button.click()
        assert [b.name for b in win.document.project.model.all_bodies] == ["Didymos", "Dimorphos"]
        assert len(_rows(table)) == 2
        table.select("Didymos")
        assert not table.remove_button.isEnabled()  # a system keeps its primary
    finally:
        close_window(win, monkeypatch)


def test_a_one_body_project_lists_its_body_and_can_gain_a_secondary(qtbot, quick_copy):
    from app.document import ProjectDocument
    from app.forms import ProjectForms

    doc = ProjectDocument.open(quick_copy)
    forms = ProjectForms()
    qtbot.addWidget(forms)

    def apply(path, value):  # what the main window does with an edit
        doc.edit({path: value})
        forms.load(doc)

    forms.edited.connect(apply)
    forms.load(doc)
    table = forms.lists["bodies"]
    assert len(_rows(table)) == 1 and "(primary, [body])" in _rows(table)[0]
    assert not table.remove_button.isEnabled()
    _commit(forms.editors["body.diameter"], "1.5")  # the [body] table, as before
    assert doc.project.model.body.diameter == pytest.approx(1.5 * {"m": 1.0, "km": 1e3}[
        forms.editors["body.diameter"].unit.currentText()])
    table.add_button.click()
    assert "body" in doc.project.raw and [b.name for b in doc.project.model.secondaries] == ["moon1"]
    assert len(_rows(table)) == 2 and "(secondary, [[bodies]] 1)" in _rows(table)[1]
