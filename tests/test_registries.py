"""Backend registries (pipeline/registry.py): discovery of one-file backends, names in the schema, keys."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from pipeline.project.schema import Reconstruction, Render
from pipeline.reconstruct.dense_methods import DENSE_METHODS
from pipeline.reconstruct.mappers import KINDS, MAPPERS
from pipeline.reconstruct.meshers import MESHERS
from pipeline.reconstruct.refine import REFINERS
from pipeline.registry import Registry, UnknownBackend, backend_key, library_version
from pipeline.render.engines import ENGINES


def test_the_shipped_backends_are_found_in_their_packages():
    assert ENGINES.names() == ("cycles", "quicklook")
    assert MAPPERS.names() == ("global", "incremental", "known_poses", "navigation", "prior")
    assert DENSE_METHODS.names() == ("auto", "colmap", "patchmatch", "sgbm") and MESHERS.names() == ("poisson",)
    assert REFINERS.names() == ("photoclinometry",)
    kinds = {m.name: m.kind for m in MAPPERS}
    assert set(kinds.values()) <= set(KINDS) and kinds["known_poses"] == "reference" and kinds["prior"] == "sfm"
    assert kinds["navigation"] == "navigation" and [m.name for m in MAPPERS if m.needs_navigation] == ["navigation"]
    assert [m.name for m in MAPPERS if m.needs_priors] == ["prior"]


def test_a_new_file_in_the_package_is_a_new_backend(tmp_path, monkeypatch):
    package = tmp_path / "toy_backends"
    package.mkdir()
    (package / "__init__.py").write_text(
        "from pipeline.registry import Registry\nTOYS = Registry('toy', __name__)\n")
    (package / "alpha.py").write_text(
        "from . import TOYS\nclass Alpha:\n    name, version, libraries = 'alpha', 3, ('numpy',)\nTOYS.register(Alpha)\n")
    (package / "_helpers.py").write_text("raise RuntimeError('underscore modules are not backends')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from toy_backends import TOYS

    assert TOYS.names() == ("alpha",)
    assert backend_key(TOYS.get("alpha")) == {"name": "alpha", "version": 3,
                                              "libraries": {"numpy": library_version("numpy")}}


def test_unknown_names_and_duplicates_fail_loudly():
    with pytest.raises(UnknownBackend, match=r"unknown render engine 'cycle'; did you mean 'cycles'\?"):
        ENGINES.get("cycle")

    class Other:
        name = "cycles"

    with pytest.raises(ValueError, match="registered twice"):
        ENGINES.register(Other)
    assert type(ENGINES.get("cycles")).__name__ == "CyclesEngine"


def test_schema_names_come_from_the_registries():
    assert Render(engine="quicklook").engine == "quicklook"
    assert Reconstruction(dense="none", mesh="none", mappers=["global"]).dense == "none"
    with pytest.raises(ValidationError, match="unknown dense method 'sgmb'; did you mean 'sgbm'"):
        Reconstruction(dense="sgmb")
    with pytest.raises(ValidationError, match=r"unknown mesher 'marching' \(known: none, poisson\)"):
        Reconstruction(mesh="marching")
    with pytest.raises(ValidationError, match="unknown SfM mapper"):
        Reconstruction(mappers=["incremental", "glomap"])
