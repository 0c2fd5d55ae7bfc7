"""Import of SISPO 0.1.0 definition.json: each known pitfall converted with a warning, no-equivalents rejected."""

from __future__ import annotations

import json
import math

import pytest

from pipeline import cli
from pipeline.project import load_project
from pipeline.project.legacy import LegacyError, import_definition

from conftest import FIXTURES

DEFINITION = FIXTURES / "legacy" / "definition.json"


def test_import_converts_units_and_pitfalls(tmp_path):
    project, warnings = import_definition(DEFINITION, tmp_path / "p.sispo")
    m = project.model
    assert m.orbit.a == pytest.approx(1.644641475071416 * 149_597_870_700.0, rel=1e-15)
    assert m.orbit.i == pytest.approx(math.radians(3.408231185574551), rel=1e-15)
    assert m.orbit.frame == "ecliptic_j2000"
    assert m.body.rotation_period == 8133.48  # 'rotation_rate' was a period in s
    assert m.render.samples == 48 * 48  # Cycles squared the samples
    assert m.instrument.aperture == pytest.approx(0.04)  # aperture_d in cm
    assert m.instrument.pixel_pitch == pytest.approx(3.45e-6) and m.instrument.focal_length == pytest.approx(0.23)
    assert m.sensor.read_noise == 10.0 and m.sensor.exposure_mode == "auto"
    assert m.compression.codec == "lzma" and m.compression.level == 9
    assert m.reconstruction.mappers == ["incremental", "prior"] and m.reconstruction.overlap == 4
    assert m.encounter.date.text.endswith("UTC")
    text = "\n".join(warnings)
    for needle in ("rotation_rate", "squared", "aperture_d", "equatorial", "UTC", "UCAC4", "Sun mesh", "lzma"):
        assert needle in text, needle


@pytest.mark.parametrize("edit,why", [
    (lambda d: d.update(plugins=["/app/JetCreator/interface.py"]), "plugins"),
    (lambda d: d["simulation"].update(warp_drive=1), "simulation.warp_drive"),
    (lambda d: d["compression"].update(algo="gif"), "compression.algo"),
    (lambda d: d["simulation"].update(timesampler_mode=7), "timesampler_mode"),
    (lambda d: d["simulation"]["sssb"].pop("trj"), "trj"),
    (lambda d: d["simulation"]["instrument"].update(res=[5]), "res"),
])
def test_no_equivalent_is_an_error(tmp_path, edit, why):
    data = json.loads(DEFINITION.read_text())
    edit(data)
    path = tmp_path / "definition.json"
    path.write_text(json.dumps(data))
    with pytest.raises(LegacyError, match=why):
        import_definition(path)


def test_cli_import_writes_a_loadable_project_and_never_overwrites(tmp_path, capsys):
    out = tmp_path / "imported.sispo"
    assert cli.main(["import-sispo", str(DEFINITION), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: simulation.sssb.att.rotation_rate" in err
    assert load_project(out).model.sampling.frames == 120
    before = out.read_text()
    assert cli.main(["import-sispo", str(DEFINITION), "-o", str(out)]) == 2
    assert out.read_text() == before
    assert cli.main(["import-sispo", str(DEFINITION), "-o", str(out), "--overwrite"]) == 0
    assert (tmp_path / "imported.sispo.bak").read_text() == before


def test_cli_import_of_garbage_exits_2(tmp_path, capsys):
    bad = tmp_path / "definition.json"
    bad.write_text("{not json")
    assert cli.main(["import-sispo", str(bad), "-o", str(tmp_path / "x.sispo")]) == 2
    assert "not a JSON file" in capsys.readouterr().err
    assert not (tmp_path / "x.sispo").exists()
