"""The [optics] section's GUI form, generated from the schema (titles, units, help): shown on the example."""

from __future__ import annotations

import shutil

import pytest

pytest.importorskip("PySide6")

from conftest import EXAMPLES  # noqa: E402
from gui_helpers import gui_state, open_forms, save_shot  # noqa: E402,F401

from pipeline.project.schema import SECTIONS  # noqa: E402


def test_the_optics_form_shows_the_example_values(qtbot, tmp_path, gui_state):  # noqa: F811
    path = tmp_path / "optics_flyby.sispo"
    shutil.copy(EXAMPLES / "optics_flyby.sispo", path)
    forms, _ = open_forms(qtbot, path, (560, 1000))
    assert {"optics.k1", "optics.vignetting", "optics.psf_edge_sigma", "optics.glare_exclusion_angle",
            "reconstruction.intrinsics"} <= set(forms.editors)
    assert forms.labels["optics.k1"].text() == "Radial k1"
    assert forms.labels["optics.psf_edge_sigma"].text() == "Field PSF sigma (corner)"
    assert float(forms.editors["optics.k1"].input.text()) == -0.4
    assert forms.editors["optics.glare_exclusion_angle"].unit.currentText() == "deg"
    forms.setCurrentIndex(SECTIONS.index("optics"))
    save_shot(forms, "forms_optics", readme=True)
