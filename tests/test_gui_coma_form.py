"""The [coma] section's GUI form, generated from the schema (titles, units, help): shown on the example."""

from __future__ import annotations

import shutil

import pytest

pytest.importorskip("PySide6")

from conftest import EXAMPLES  # noqa: E402
from gui_helpers import gui_state, open_forms, save_shot  # noqa: E402,F401

from pipeline.project.schema import SECTIONS  # noqa: E402


def test_the_coma_form_shows_the_example_values(qtbot, tmp_path, gui_state):  # noqa: F811
    path = tmp_path / "comet_coma.sispo"
    shutil.copy(EXAMPLES / "comet_coma.sispo", path)
    forms, _ = open_forms(qtbot, path, (900, 560))
    assert {"coma.enabled", "coma.afrho", "coma.phase_function", "coma.jets", "coma.jet_method"} <= set(forms.editors)
    assert forms.labels["coma.afrho"].text() == "Afρ"
    assert float(forms.editors["coma.afrho"].input.text()) == 10.0
    assert forms.editors["coma.afrho"].unit.currentText() == "m"
    assert "90 deg" in forms.editors["coma.jets"].input.text()
    forms.setCurrentIndex(SECTIONS.index("coma"))
    save_shot(forms, "forms_coma", readme=True)
