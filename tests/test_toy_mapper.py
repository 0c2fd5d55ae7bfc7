"""An SfM mapper added from one file (this one): registered here, accepted by the schema, run by the stage.

The toy mapper is a ``navigation``-kind mapper: it triangulates the database's matches with the simulated
camera rotations and the simulated centres displaced by a constant 100 m along x (a toy orbit-determination
error). Its model must put the cameras exactly there, and the candidate choice must prefer it, a mission
candidate, over the ``reference`` known poses.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.batch import run_batch
from pipeline.project import ProjectError, load_project
from pipeline.reconstruct.mappers import MAPPERS, Mapper

from conftest import registered

OFFSET_M = np.array([100.0, 0.0, 0.0])


class OffsetNavigationMapper(Mapper):
    """Simulated attitude, simulated positions plus a constant offset: a fixed navigation error."""

    name = "toy_offset_nav"
    kind = "navigation"
    frame = "body"

    def models(self, db_path, images, out, cfg, scene, token) -> dict:
        from pipeline.reconstruct.sfm import known_pose_model

        centres = scene["cam_pos_body_m"] + OFFSET_M
        return {0: known_pose_model(db_path, images, out, scene["R_cam_from_body"], centres, cfg.seed, token)}


@pytest.fixture
def toy_mapper():
    with registered(MAPPERS, OffsetNavigationMapper) as backend:
        yield backend


def test_toy_mapper_from_one_file_is_run_and_chosen_by_its_kind(toy_mapper, quick_copy, tmp_path):
    load_project(quick_copy).with_changes({
        "sampling.frames": 12, "sampling.duration": "24 s", "compression.rd": [], "stars.enabled": False,
        "reconstruction.mappers": ["known_poses", "toy_offset_nav"], "reconstruction.dense": "none",
        "reconstruction.mesh": "none"}).save(quick_copy)
    outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", stages=["reconstruct"])
    assert outcome.status == "ok", outcome.runs[0].error
    result = {r.name: r for r in outcome.runs[0].records}["reconstruct"].entry.result
    cands = {c["name"]: c for c in result["candidates"]}
    assert cands["toy_offset_nav"]["kind"] == "navigation" and cands["known_poses"]["kind"] == "reference"
    assert cands["toy_offset_nav"]["status"] == "ok" and cands["toy_offset_nav"]["frame"] == "body"
    assert result["chosen"] == "toy_offset_nav"  # a mission candidate before the reference bound
    model = np.load(tmp_path / "o" / "stages" / "reconstruct" / "candidates" / "toy_offset_nav" / "model.npz")
    scene = np.load(tmp_path / "o" / "stages" / "scene" / "frames.npz")
    assert model["centres"] == pytest.approx(scene["cam_pos_body_m"][model["frames"]] + OFFSET_M, abs=1e-6)
    assert len(model["frames"]) == 12


def test_an_unregistered_mapper_is_refused_with_the_known_names(quick_copy):
    with pytest.raises(ProjectError, match=r"unknown SfM mapper 'toy_offset_nav'.*incremental, known_poses, navigation, prior"):
        load_project(quick_copy).with_changes({"reconstruction.mappers": ["incremental", "toy_offset_nav"]})
