"""The Hera example (Didymos and Dimorphos, 24 frames at 320 x 320) end to end: every stage, the secondary in
the frames and masked out of the primary's reconstruction, the primary scored. About 70 s wall (40 CPU-s)
here, so slow (`make test-slow`)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.batch import run_batch
from pipeline.cache import Cache
from pipeline.render.images import body_index_frame

from conftest import EXAMPLES


@pytest.mark.slow
def test_hera_example_end_to_end(tmp_path):
    out, cache = tmp_path / "out", tmp_path / "cache"
    outcome = run_batch(EXAMPLES / "hera_didymos_dimorphos.sispo", cache_dir=cache, out_dir=out)
    assert outcome.status == "ok", outcome.runs[0].error
    keys = {s["name"]: s["key"] for s in json.loads((out / "manifest.json").read_text())["stages"]}
    assert len(keys) == 6
    scene = Cache(cache).get(keys["scene"])
    assert [s["name"] for s in scene.result["secondaries"]] == ["Dimorphos"]
    assert (out / "stages" / "scene" / "truth_secondary_1.ply").is_file()
    render = Cache(cache).get(keys["render"])
    seen = []
    for name in sorted(render.item_names()):
        item = render.item(name)
        index = body_index_frame(item.file("frame.exr"), item.result, 320, 320)
        seen.append(((index == 1).sum(), (index == 2).sum()))
    seen = np.array(seen)
    assert np.all(seen[:, 0] > 2000) and np.all(seen[:, 1] > 50)  # both bodies in every frame
    summary = json.loads((out / "summary.json").read_text())["stages"]
    rec, ev = summary["reconstruct"], summary["evaluate"]
    assert rec["secondaries_masked"]["frames_with_secondary"] == 24 and rec["secondaries_masked"]["bodies"] == ["Dimorphos"]
    assert rec["chosen"] is not None and rec["registered"] >= 20 and rec["mesh_faces"] > 1000
    shape = ev["scores"]["shape"]["mesh"]
    # scored against the primary's truth: a mesh of Didymos within 10 % R (median) after the rigid fit
    assert np.isfinite(shape["accuracy_median_m"]) and shape["accuracy_median_pct_R"] < 10.0
    report = (out / "report.html").read_text()
    assert "Dimorphos" in report and "Multiple system" in report
