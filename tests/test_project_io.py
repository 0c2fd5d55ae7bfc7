"""Project files: examples, round trips, atomic saves, and bad input that must exit 2 with one line."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pipeline import cli
from pipeline.project import SCHEMA_VERSION, ProjectError, load_project
from pipeline.project.study import expand_study

from conftest import EXAMPLES, replace_line

EXAMPLE_FILES = sorted(EXAMPLES.glob("*.sispo"))


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.name)
def test_examples_load_and_round_trip(path, tmp_path):
    project = load_project(path)
    assert project.model.schema_version == SCHEMA_VERSION
    target = tmp_path / path.name
    project.save(target)
    again = load_project(target)
    assert again.model == project.model
    assert again.raw == project.raw
    assert target.read_text() == path.read_text()  # layout and comments survive


def test_didymos_example_values_in_si():
    m = load_project(EXAMPLES / "didymos_flyby.sispo").model
    assert m.orbit.a == pytest.approx(1.644641475071416 * 149_597_870_700.0, rel=1e-15)
    assert m.orbit.i == pytest.approx(3.408231185574551 * 3.141592653589793 / 180, rel=1e-15)
    assert m.encounter.distance == 50e3 and m.encounter.speed == 10e3
    assert m.instrument.pixel_pitch == pytest.approx(3.45e-6) and m.instrument.aperture == pytest.approx(0.04)
    assert m.orbit.frame == "ecliptic_j2000"
    assert m.encounter.date.jd1 + m.encounter.date.jd2 == 2457981.0


def test_edit_and_save_is_atomic_with_backup(quick_copy):
    project = load_project(quick_copy)
    original = quick_copy.read_text()
    edited = project.with_changes({"encounter.distance": "25 km"})
    edited.save(quick_copy)
    assert load_project(quick_copy).model.encounter.distance == 25e3
    assert (quick_copy.parent / "quick.sispo.bak").read_text() == original
    assert not list(quick_copy.parent.glob(".*.tmp"))


def test_invalid_edit_never_written(quick_copy):
    project = load_project(quick_copy)
    before = quick_copy.read_text()
    with pytest.raises(ProjectError, match="encounter.distance"):
        project.with_changes({"encounter.distance": "-1 km"})
    assert quick_copy.read_text() == before


BAD_EDITS = [
    ('distance = "20 km"', "", "encounter.distance", "required"),
    ('distance = "20 km"', 'distance = "50"', "encounter.distance", "unit"),
    ('distance = "20 km"', 'distance = "50 kg"', "encounter.distance", "kg"),
    ('distance = "20 km"', 'distance = "-50 km"', "encounter.distance", "> 0"),
    ('speed = "1 km/s"', 'speed = "-1 km/s"', "encounter.speed", "> 0"),
    ("e = 0.3838774437558215", "e = -0.1", "orbit.e", ">= 0"),
    ("frames = 40", "frames = 0", "sampling.frames", ">= 1"),
    ('duration = "40 s"', 'duration = "0 s"', "sampling.duration", "> 0"),
    ('duration = "40 s"', 'duration = "-4 s"', "sampling.duration", "> 0"),
    ("width = 320", "width = 0", "instrument.width", ">= 1"),
    ("width = 320", "width = 16385", "instrument.width", "<= 16384"),
    ("bit_depth = 8", "bit_depth = 0", "instrument.bit_depth", ">= 1"),
    ("bit_depth = 8", "bit_depth = 17", "instrument.bit_depth", "<= 16"),
    ('distance = "20 km"', 'distance = "20 km"\ndistanse = "3 km"', "encounter.distanse", "did you mean 'encounter.distance'"),
    ('date = "2017-08-15T12:00:00 TDB"', 'date = "2017-08-15T12:00:00"', "encounter.date", "time scale"),
    ('date = "2017-08-15T12:00:00 TDB"', "date = 2017-08-15T12:00:00", "encounter.date", "time scale"),
    ('dir = "results/quick"', 'dir = "../../x"', "output.dir", "inside the project folder"),
    ('dir = "results/quick"', 'dir = "/tmp/elsewhere"', "output.dir", "inside the project folder"),
    ("[encounter]", "[encounter\n", "", "malformed TOML"),
    ("[sampling]", "[sampling]\n[sampling]", "", "malformed TOML"),
    ("schema_version = 2", "", "schema_version", "required"),
    ("schema_version = 2", "schema_version = 99", "schema_version", "newer"),
    ("[render]", "[rendr]", "rendr", "did you mean 'render'"),
]


@pytest.mark.parametrize("old,new,field,why", BAD_EDITS, ids=[f"{b[2] or 'file'}:{b[3]}" for b in BAD_EDITS])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(quick_copy, tmp_path, capsys, old, new, field, why):
    replace_line(quick_copy, old, new)
    out = tmp_path / "out"
    code = cli.main(["--batch", str(quick_copy), "--cache", str(tmp_path / "c"), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    assert field in err[0] and why in err[0], err[0]
    assert "Traceback" not in err[0]
    assert not (tmp_path / "c").exists() and not out.exists()
    assert not (quick_copy.parent / "results").exists()


def test_outside_output_allowed_explicitly(quick_copy, tmp_path):
    replace_line(quick_copy, 'dir = "results/quick"', f'dir = "{tmp_path / "elsewhere"}"\nallow_outside = true')
    assert load_project(quick_copy).output_dir == (tmp_path / "elsewhere").resolve()


@pytest.mark.parametrize("content", [b"", b"\x00\x01\x02binary\xff", b"   \n", "not = [toml".encode(),
                                     b"\xff\xfe\xfd", b"name = 'x'\n"])
def test_not_a_project_exits_2(tmp_path, capsys, content):
    path = tmp_path / "bad.sispo"
    path.write_bytes(content)
    assert cli.main(["--batch", str(path), "-q", "--cache", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid project" in err[0]


def test_missing_file_and_folder_exit_2(tmp_path, capsys):
    assert cli.main(["--batch", str(tmp_path / "nope.sispo"), "-q"]) == 2
    assert cli.main(["--batch", str(tmp_path), "-q"]) == 2


def test_validate_command_prints_si_summary(capsys):
    assert cli.main(["validate", str(EXAMPLES / "didymos_flyby.sispo")]) == 0
    out = capsys.readouterr().out
    assert "50000 m at 10000 m/s" in out and "120 frames" in out


def test_study_expansion_matches_thesis_grid():
    runs = expand_study(load_project(EXAMPLES / "thesis_study.sispo"))
    assert len(runs) == 2 * 4 * 5
    assert len({r.run_id for r in runs}) == 40
    diameters = {r.project.model.body.diameter for r in runs}
    assert diameters == {1e3, 1e4}
    j2k = [r for r in runs if r.project.model.compression.codec == "jpeg2000"]
    assert sorted({r.project.model.compression.level for r in j2k}) == [1, 10, 100, 1000]
    assert all(r.project.model.study.axes == {} for r in runs)


def test_study_axis_typo_gets_did_you_mean(tmp_path):
    path = tmp_path / "s.sispo"
    shutil.copy(EXAMPLES / "thesis_study.sispo", path)
    replace_line(path, '"encounter.distance" =', '"encounter.distanc" =')
    with pytest.raises(ProjectError, match="did you mean 'encounter.distance'"):
        load_project(path)


def test_study_run_with_bad_value_names_the_run(tmp_path):
    path = tmp_path / "s.sispo"
    shutil.copy(EXAMPLES / "thesis_study.sispo", path)
    replace_line(path, '"400 km"]', '"400 kg"]')
    with pytest.raises(ProjectError, match=r"study run \d+ .*encounter.distance"):
        expand_study(load_project(path))


def test_project_file_reference_is_current():
    from pipeline.project.reference import render

    from conftest import ROOT

    assert (ROOT / "docs" / "project-file.md").read_text() == render(), \
        "regenerate: python -m pipeline.project.reference > docs/project-file.md"


def test_dotted_paths_index_arrays_of_tables_and_keep_comments():
    from pipeline.project.io import edit_text, parse_text

    text = (EXAMPLES / "hera_didymos_dimorphos.sispo").read_text()
    gone = object()
    edited = edit_text(text, {"bodies.1.orbit.a": "1.3 km"}, gone)
    assert parse_text(edited)["bodies"][1]["orbit"]["a"] == "1.3 km" and "Naidu et al. 2020" in edited
    moon = {"role": "secondary", "name": "Moon", "diameter": "50 m", "orbit": {"a": "3 km", "period": "30 h"}}
    added = edit_text(text, {"bodies.2": moon}, gone)  # index == length appends a [[bodies]] table
    assert parse_text(added)["bodies"][2] == moon and added.count("[[bodies]]") == 3
    assert parse_text(edit_text(added, {"bodies.2": gone}, gone)) == parse_text(text)
    with pytest.raises(ProjectError, match="no entry 5"):
        edit_text(text, {"bodies.5.name": "X"}, gone)
