"""Qt-free parts of the GUI: schema-generated field specs, value text, the document's edits and recovery."""

from __future__ import annotations

import pytest

from app.document import DELETE, ProjectDocument, pending_recovery, recovery_file, restore_recovery
from app.schema_fields import convert_quantity, describe_section, format_value, parse_value, split_quantity
from pipeline.project import ProjectError
from pipeline.project.schema import SECTIONS, ProjectModel
from pipeline.resources import resource_dir

ROOT_EXAMPLES = resource_dir("examples")


def test_every_schema_field_gets_an_editor_kind():
    specs = {s.path: s for section in SECTIONS
             for s in describe_section(ProjectModel.model_fields[section].annotation, section)}
    assert specs["encounter.distance"].kind == "quantity" and specs["encounter.distance"].dimension == "length"
    assert "km" in specs["encounter.distance"].units and "au" in specs["encounter.distance"].units
    assert specs["sampling.exposure"].dimension == "time"
    assert specs["compression.codec"].kind == "choice" and "jpeg2000" in specs["compression.codec"].choices
    assert specs["stars.enabled"].kind == "bool"
    assert specs["render.samples"].kind == "value" and specs["render.samples"].default == "auto"
    assert specs["body.axis_ratios"].default == [0.9, 0.75]
    downlink = specs["compression.downlink"]
    assert downlink.kind == "section" and any(c.path == "compression.downlink.budget" and c.dimension == "data"
                                              for c in downlink.children)
    assert specs["body.diameter"].required and not specs["body.seed"].required


def test_value_text_round_trips():
    assert split_quantity("20 km") == ("20", "km") and split_quantity("1.5e3 m/s") == ("1.5e3", "m/s")
    assert convert_quantity("20", "km", "m", "length") == "20000"
    assert convert_quantity("1", "deg", "arcsec", "angle") == "3600"
    for value in (4, 0.15, [0.9, 0.8], "auto", True, [{"codec": "jpeg", "levels": [95, 50]}]):
        assert parse_value(format_value(value)) == value
    assert parse_value("2017-08-15T12:00:00 TDB") == "2017-08-15T12:00:00 TDB"


def test_document_edits_undo_and_dirty(quick_copy):
    doc = ProjectDocument.open(quick_copy)
    assert not doc.dirty and not doc.can_undo
    assert doc.edit({"encounter.distance": "30 km"}) == ["encounter.distance"]
    assert doc.dirty and doc.project.model.encounter.distance == 30e3
    assert doc.edit({"encounter.distance": "30 km"}) == []  # no change, no undo step
    with pytest.raises(ProjectError, match="encounter.speed"):
        doc.edit({"encounter.speed": "fast"})
    assert doc.project.model.encounter.speed == 1e3  # refused edits change nothing
    doc.edit({"render.samples": DELETE})
    assert doc.value("render.samples") is None and doc.project.model.render.samples == "auto"
    assert doc.undo() == "render.samples" and doc.value("render.samples") == 4
    doc.undo()
    assert not doc.dirty and doc.redo() == "encounter.distance" and doc.dirty


def test_recovery_file_is_separate_and_restores(quick_copy, tmp_path, monkeypatch):
    monkeypatch.setenv("SISPO_RECOVERY_DIR", str(tmp_path / "rec"))
    original = quick_copy.read_text()
    doc = ProjectDocument.open(quick_copy)
    assert doc.write_recovery() is None  # nothing unsaved
    doc.edit({"sampling.frames": 12})
    rec = doc.write_recovery()
    assert rec == recovery_file(quick_copy) and rec.parent == tmp_path / "rec" and quick_copy.read_text() == original
    assert pending_recovery(quick_copy) == rec
    restored = restore_recovery(rec, quick_copy)
    assert restored.project.model.sampling.frames == 12 and restored.dirty and restored.path == quick_copy
    restored.save()
    assert not rec.exists() and ProjectDocument.open(quick_copy).project.model.sampling.frames == 12


def test_edits_keep_the_file_comments(tmp_path):
    path = tmp_path / "d.sispo"
    path.write_text((ROOT_EXAMPLES / "didymos_flyby.sispo").read_text())
    doc = ProjectDocument.open(path)
    doc.edit({"encounter.distance": "60 km"})
    doc.edit({"render.max_bounces": DELETE})
    doc.edit({"evaluation.sample_points": 1000})
    doc.save()
    text = path.read_text()
    assert text.startswith("# SISPO Studio project: the thesis scenario")
    assert "# 8-bit full scale = 510 e-" in text  # an untouched field keeps its inline comment
    assert 'distance = "60 km"' in text and "max_bounces" not in text and "sample_points = 1000" in text
    again = ProjectDocument.open(path)
    assert again.value("encounter.distance") == "60 km" and again.value("evaluation.sample_points") == 1000
    doc.undo()
    assert "sample_points" not in doc.project.to_toml() and "# 8-bit full scale" in doc.project.to_toml()
