"""Shared fixtures: example paths, a temporary cache, project text helpers."""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "resources" / "examples"
FIXTURES = Path(__file__).resolve().parent / "fixtures"
ARTIFACTS = Path(__file__).resolve().parent / "artifacts"


@pytest.fixture
def examples() -> Path:
    return EXAMPLES


@pytest.fixture
def cache_dir(tmp_path) -> Path:
    return tmp_path / "cache"


@pytest.fixture
def quick_copy(tmp_path) -> Path:
    """quick.sispo copied into a fresh project folder."""
    folder = tmp_path / "proj"
    folder.mkdir()
    target = folder / "quick.sispo"
    shutil.copy(EXAMPLES / "quick.sispo", target)
    return target


@pytest.fixture(autouse=True)
def _no_user_cache(tmp_path, monkeypatch):
    """Never touch the user's ~/.cache from tests."""
    monkeypatch.setenv("SISPO_CACHE", str(tmp_path / "default-cache"))
    monkeypatch.setenv("MPLBACKEND", "Agg")


def replace_line(path: Path, old: str, new: str) -> Path:
    """Replace one exact substring in a project file (asserting it is there)."""
    text = path.read_text()
    assert old in text, f"{old!r} not in {path.name}"
    path.write_text(text.replace(old, new, 1))
    return path


@contextmanager
def registered(registry, cls):
    """Register a test backend class in a pipeline registry for the block; yield the registered backend."""
    registry.register(cls)
    try:
        yield registry.get(cls.name)
    finally:
        registry.unregister(cls.name)


def look_at_origin(centres):
    """Camera rotations (rows x, y, z of world-to-camera, z the boresight) for centres all looking at the origin.

    x is level (perpendicular to world +z), y completes a right-handed OpenCV camera (y down in the image).
    """
    import numpy as np

    R = []
    for c in np.asarray(centres, dtype=float):
        z = -c / np.linalg.norm(c)
        x = np.cross([0, 0, 1.0], z)
        x /= np.linalg.norm(x)
        R.append(np.stack([x, np.cross(z, x), z]))
    return np.array(R)


def run_cli(argv) -> tuple[int, str]:
    """Run ``sispo argv`` in-process; return (exit code, stderr text), stdout discarded."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from pipeline import cli

    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue()


def assert_scene_matches_quick(arrays: dict, *, arcsec: float, metres: float = 1e-3) -> None:
    """Assert that scene arrays reproduce quick.sispo's geometry (an example written from it).

    Parameters
    ----------
    arrays : dict
        ``build_scene(...).arrays`` of the scene under test.
    arcsec : float
        Largest camera-attitude difference allowed [arcsec] (interpolation of the source's samples).
    metres : float
        Largest relative-position difference allowed [m].
    """
    import math

    import numpy as np

    from pipeline.project import load_project
    from pipeline.scene.compute import build_scene

    ref = build_scene(load_project(EXAMPLES / "quick.sispo").model).arrays
    assert np.abs(arrays["rel_r_m"] - ref["rel_r_m"]).max() < metres
    d = np.einsum("nij,nkj->nik", arrays["R_cam_from_icrf"], ref["R_cam_from_icrf"])
    angle = np.arccos(np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert math.degrees(angle.max()) * 3600 < arcsec


def artifacts_dir() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


os.environ.setdefault("QT_QPA_PLATFORM", "offscreen" if not os.environ.get("DISPLAY") else "xcb")
