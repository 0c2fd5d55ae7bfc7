"""PNG by libspng: lossless, level 6 by default and no larger than libpng's level 9 on a noisy frame; the
compress report measures a non-default level against the default."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.batch import run_batch
from pipeline.compress.codecs import get_codec
from pipeline.project import load_project

from test_toy_engine import SPHERE, SplatEngine  # noqa: F401  (the engine the fixture registers)
from test_toy_engine import toy_engine  # noqa: F401


def _noisy_frame(dtype=np.uint8, seed=0):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:300, 0:400]
    body = ((x - 200) ** 2 + (y - 150) ** 2 < 90**2) * 120.0
    frame = np.clip(rng.poisson(body + 3.0) + rng.normal(0, 2.5, body.shape), 0, np.iinfo(dtype).max)
    return frame.astype(dtype)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_png_is_lossless_and_level_6_is_the_default(dtype):
    import cv2

    codec = get_codec("png")
    frame = _noisy_frame(dtype)
    data = codec.encode(frame, None)
    assert codec.level.default == 6 and data[:4] == b"\x89PNG"
    np.testing.assert_array_equal(codec.decode(data, frame.shape, frame.dtype), frame)
    libpng9 = cv2.imencode(".png", frame, [cv2.IMWRITE_PNG_COMPRESSION, 9])[1]
    assert len(data) <= 1.01 * len(libpng9)  # at a fraction of the CPU (bench_png.py)
    assert "imagecodecs" in codec.libraries and codec.version == 2  # the streams changed: new cache keys


def test_compress_report_measures_a_non_default_level(toy_engine, quick_copy, tmp_path):  # noqa: F811
    project = load_project(quick_copy).with_changes({**SPHERE, "compression.level": 9, "compression.rd": []})
    project.save(quick_copy)
    out = tmp_path / "o"
    outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=out, stages=["compress"])
    assert outcome.status == "ok", outcome.runs[0].error
    cost = {r.name: r for r in outcome.runs[0].records}["compress"].entry.result["level_cost"]
    assert cost["level"] == 9 and cost["default"] == 6 and cost["bytes"] <= cost["default_bytes"]
    assert cost["cpu_ratio"] == pytest.approx(cost["cpu_s"] / cost["default_cpu_s"])
    assert "against the default 6 on the middle frame" in (out / "report.html").read_text()
