"""Forms generated from the schema: titles, units, one-line help, degrees for angles, a docs link per field.

Nothing here is written per section: the checks walk every field of every section, so the sections other
rooms add ([coma], [optics], [[bodies]]) are covered the day they land.
"""

from __future__ import annotations

import math
import re
from typing import Optional

import pytest
from pydantic import BaseModel, Field

pytest.importorskip("PySide6")

from conftest import ROOT, replace_line  # noqa: E402
from gui_helpers import gui_state, open_forms, save_shot  # noqa: E402,F401

from app.schema_fields import (describe_section, humanise, list_item_model, one_line,  # noqa: E402
                               shown_quantity)
from pipeline.project.fields import Angle, Length  # noqa: E402
from pipeline.project.schema import SECTIONS, ProjectModel  # noqa: E402

REFERENCE = ROOT / "docs" / "project-file.md"


def _all_specs():
    out = []

    def walk(specs):
        for s in specs:
            out.append(s)
            walk(s.children)

    for section in SECTIONS:
        annotation = ProjectModel.model_fields[section].annotation
        if list_item_model(annotation) is None:
            walk(describe_section(annotation, section))
    return out


def _anchors() -> set[str]:
    return set(re.findall(r'<a id="([^"]+)"></a>', REFERENCE.read_text()))


def test_humanised_names_and_one_line_help():
    assert humanise("rotation_period") == "Rotation period"
    assert humanise("crop") == "Crop" and humanise("pole_ra") == "Pole RA"
    assert humanise("Omega") == "Ω" and humanise("omega") == "ω" and humanise("Ab") == "Ab" and humanise("M") == "M" and humanise("a") == "a"  # case is meaning
    assert one_line("First line.\nSecond line.") == "First line."
    long = "This is the first sentence here. " + "more words " * 20
    assert one_line(long) == "This is the first sentence here."
    assert one_line("") == ""


class _Coma(BaseModel):
    """A section another room might add (as [coma]): only the schema is written, no form code."""

    enabled: bool = Field(False, title="Coma on", description="Add the coma's radiance.\nMore text.")
    afrho: Length = Field("1 m", title="Afρ", description="Dust production (A'Hearn's Afρ).")
    jet_angle: Angle = Field("0.5 rad", description="Opening of the jet.")
    shadow: Optional[Angle] = Field(None, description="Shadow cone half-angle.")


def test_a_new_section_gets_titles_units_and_degrees_without_code():
    specs = {s.name: s for s in describe_section(_Coma, "coma")}
    assert specs["enabled"].label == "Coma on" and specs["afrho"].label == "Afρ"
    assert specs["jet_angle"].label == "Jet angle"  # no title: the humanised name
    assert specs["enabled"].help == "Add the coma's radiance."  # one line
    assert specs["jet_angle"].units[0] == "deg" and specs["shadow"].display_unit == "deg"
    assert specs["afrho"].display_unit == "m" and specs["afrho"].si_unit == "m"
    number, unit = shown_quantity("0.5 rad", specs["jet_angle"])
    assert unit == "deg" and math.isclose(float(number), math.degrees(0.5), rel_tol=1e-11)
    assert shown_quantity("30 arcsec", specs["jet_angle"]) == ("30", "arcsec")  # kept as written
    tip = specs["jet_angle"].tooltip()
    assert "Jet angle" in tip and "unit: deg" in tip and "rad" in tip and "Opening of the jet." in tip
    assert "project-file.md#coma.jet_angle" in tip


def test_every_field_has_a_title_a_help_line_and_an_existing_docs_anchor():
    anchors = _anchors()
    specs = _all_specs()
    assert len(specs) > 150
    missing = [s.path for s in specs if s.anchor not in anchors]
    assert not missing, f"no anchor in docs/project-file.md for {missing[:5]}"
    assert all(s.label and "_" not in s.label for s in specs), [s.label for s in specs if "_" in s.label][:5]
    assert all(section in anchors for section in SECTIONS)
    for s in specs:
        tip = s.tooltip()
        assert s.label in tip and f"project-file.md#{s.anchor}" in tip
        if s.dimension:
            assert f"unit: {s.display_unit}" in tip
        if s.help:
            assert "\n" not in s.help and s.help in tip.replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">")


def test_angle_fields_are_shown_in_degrees():
    angles = [s for s in _all_specs() if s.dimension == "angle"]
    assert angles and all(s.units[0] == "deg" for s in angles)
    rates = [s for s in _all_specs() if s.dimension == "angular_rate"]
    assert all(s.units[0] == "deg/s" for s in rates)


def _every_section_name_visible(forms) -> None:
    """Every section name lies wholly inside the section list's viewport, text not cut (e.g. "sensor")."""
    names = forms.sections
    viewport = names.viewport().rect()
    assert forms.count() == len(SECTIONS) and [forms.tabText(i) for i in range(forms.count())] == list(SECTIONS)
    for i in range(names.count()):
        rect = names.visualItemRect(names.item(i))
        assert viewport.contains(rect), (names.item(i).text(), rect, viewport)
        assert rect.width() >= names.fontMetrics().horizontalAdvance(names.item(i).text()), names.item(i).text()


def test_all_section_names_visible_in_the_window_at_its_default_size(qtbot, quick_copy, monkeypatch, tmp_path):
    from gui_helpers import close_window, open_window

    win = open_window(qtbot, quick_copy, cache_dir=tmp_path / "cache", wait_preview=False)
    assert (win.width(), win.height()) == (1500, 950)
    _every_section_name_visible(win.forms)
    win.forms.setCurrentIndex(SECTIONS.index("sensor"))
    assert win.forms.pages.currentIndex() == SECTIONS.index("sensor")
    save_shot(win.params_dock, "forms_sections", readme=True)
    close_window(win, monkeypatch)


def test_form_rows_show_titles_degrees_and_links(qtbot, quick_copy):
    from app.forms import docs_url

    replace_line(quick_copy, 'i = "3.408231185574551 deg"', 'i = "0.0594841 rad"')
    forms, doc = open_forms(qtbot, quick_copy, (460, 900))
    anchors = _anchors()
    assert set(forms.editors) >= {s.path for s in _all_specs() if s.kind != "section"}
    for path, editor in forms.editors.items():
        assert editor.link.property("anchor") in anchors, path
        assert docs_url(path).fragment() == path and docs_url(path).isLocalFile()
    assert forms.labels["body.rotation_period"].text() == "Rotation period"
    assert forms.labels["body.diameter"].text() == "Diameter *"
    assert forms.labels["orbit.omega"].text() != forms.labels["orbit.Omega"].text()  # two elements, two labels
    inc = forms.editors["orbit.i"]  # written in radians, shown in degrees; the model keeps radians
    assert inc.unit.currentText() == "deg" and abs(float(inc.input.text()) - math.degrees(0.0594841)) < 1e-9
    assert doc.project.model.orbit.i == pytest.approx(0.0594841, rel=1e-12)
    ra = forms.editors["encounter.approach_ra"] if "encounter.approach_ra" in forms.editors else None
    if ra is not None and doc.value("encounter.approach_ra") is None:
        assert ra.unit.currentText() == "deg"  # an unset angle is typed in degrees
    _every_section_name_visible(forms)
    forms.setCurrentIndex(SECTIONS.index("body"))
    save_shot(forms, "forms_body", readme=True)
    forms.setCurrentIndex(SECTIONS.index("orbit"))
    save_shot(forms, "forms_orbit_degrees", readme=True)
