"""Schema migrations: every shipped fixture version loads; the chain applies steps in order."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pipeline.project import SCHEMA_VERSION, load_project
from pipeline.project.migrations import MIGRATIONS, migrate
from pipeline.project.validate import ProjectError

from conftest import FIXTURES

FIXTURE_FILES = sorted((FIXTURES / "schema").glob("v*.sispo"))


def test_a_fixture_exists_for_every_version():
    versions = sorted(int(re.match(r"v(\d+)", p.stem).group(1)) for p in FIXTURE_FILES)
    assert versions == list(range(1, SCHEMA_VERSION + 1))
    assert set(MIGRATIONS) == set(range(1, SCHEMA_VERSION))  # one step per version boundary


@pytest.mark.parametrize("path", FIXTURE_FILES, ids=lambda p: p.name)
def test_fixture_loads_to_known_si_values(path):
    m = load_project(path).model
    assert m.schema_version == SCHEMA_VERSION
    # values fixed by the fixture content (thesis scenario)
    assert m.encounter.distance == 50e3
    assert m.orbit.e == 0.3838774437558215
    assert m.instrument.width == 2464


def _rename_speed(data: dict) -> dict:
    """rename encounter.velocity to encounter.speed"""
    data["encounter"]["speed"] = data["encounter"].pop("velocity")
    return data


def _add_bits(data: dict) -> dict:
    """bit depth moved from sensor to instrument"""
    data["instrument"]["bit_depth"] = data.pop("sensor_bits", 8)
    return data


def test_chain_applies_steps_in_order():
    raw = {"schema_version": 1, "encounter": {"velocity": "1 km/s"}, "instrument": {}, "sensor_bits": 12}
    out, applied = migrate(raw, target=3, steps={1: _rename_speed, 2: _add_bits})
    assert out["schema_version"] == 3
    assert out["encounter"] == {"speed": "1 km/s"} and out["instrument"]["bit_depth"] == 12
    assert applied == ["1 -> 2: rename encounter.velocity to encounter.speed",
                       "2 -> 3: bit depth moved from sensor to instrument"]
    assert raw["encounter"] == {"velocity": "1 km/s"}  # input untouched


def test_chain_gap_is_an_error():
    with pytest.raises(ProjectError, match="no migration to 3"):
        migrate({"schema_version": 2}, target=3, steps={1: _rename_speed})


@pytest.mark.parametrize("version,why", [(None, "positive integer"), ("1", "positive integer"), (0, "positive integer"),
                                         (True, "positive integer"), (SCHEMA_VERSION + 1, "newer")])
def test_bad_versions(version, why):
    with pytest.raises(ProjectError, match=why):
        migrate({"schema_version": version})
