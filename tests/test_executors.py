"""The Dask executor against the local one: same cache keys, same files and metrics, lost workers, cancel.

One LocalCluster (2 worker processes, 1 thread each) serves the module; the executor reaches it through
its ``tcp://`` address, as it would a lab server. The project is quick.sispo cut to 6 frames in chunks of
3, so that each stage has several tasks while the module stays around a minute on 2 cores.
"""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import replace_line
from pipeline.batch import run_batch
from pipeline.cache import Cache
from pipeline.executors import LocalExecutor
from pipeline.executors.cluster import DaskExecutor
from pipeline.fsutil import sha256_file
from pipeline.jobs import CancelToken, Progress

STAGES = ["compress"]  # and its upstream stages: scene, render, compose
TIMING = re.compile(r"(seconds|_s_mean$|_s$)")
BYTE_UNSTABLE = {"frame.exr"}  # Cycles writes its render times into the EXR header; compared by pixels


def small_project(path: Path, study: str = "") -> Path:
    replace_line(path, "frames = 40", "frames = 6")
    replace_line(path, "chunk_size = 20", "chunk_size = 3")
    text = path.read_text()
    text = re.sub(r"rd = \[.*?\n\]\n", "rd = [{ codec = \"jpeg\", levels = [75] }]\n", text, flags=re.S)
    path.write_text(text + study)
    return path


SWEEP = """
[study]
mode = "product"

[study.axes]
compression = [
  { codec = "png", level = 6 },
  { codec = "jpeg", level = 75 },
]
"""


def untimed(value):
    """``value`` without timing fields (they differ between any two runs)."""
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if not TIMING.search(k)}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value


def cache_contents(root: Path) -> dict[str, dict]:
    """Key -> (result without timings, file hashes) of every committed entry."""
    out = {}
    for meta_file in (root / "objects").glob("*/*/entry.json"):
        meta = json.loads(meta_file.read_text())
        files = {name: digest for name, digest in meta["files"].items() if name not in BYTE_UNSTABLE}
        out[meta["key"]] = {"result": untimed(meta["result"]), "files": files, "items": meta["items"]}
    return out


def assert_same_cache(a: Path, b: Path) -> None:
    from pipeline.render.images import read_exr_layer

    ca, cb = cache_contents(a), cache_contents(b)
    assert sorted(ca) == sorted(cb)
    for key in ca:
        assert ca[key] == cb[key], key
    exrs = sorted((a / "objects").glob("*/*/frame.exr"))
    assert exrs
    for path in exrs:
        other = b / path.relative_to(a)
        assert np.array_equal(read_exr_layer(path), read_exr_layer(other)), path.parent.name


def assert_complete(root: Path) -> None:
    """Every visible entry is whole: entry.json present and every listed file has its recorded hash."""
    for folder in (root / "objects").glob("*/*"):
        meta = json.loads((folder / "entry.json").read_text())
        for name, info in meta["files"].items():
            assert sha256_file(folder / name) == info["sha256"], f"{folder.name}/{name}"
            assert (folder / name).stat().st_size == info["size"], f"{folder.name}/{name}"


def summaries(outcome) -> dict:
    return {o.run.run_id: untimed(json.loads((o.folder / "summary.json").read_text())["stages"])
            for o in outcome.runs}


def keys(outcome) -> dict:
    return {o.run.run_id: {r.name: r.key for r in o.records} for o in outcome.runs}


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=40) as cl, distributed.Client(cl) as client:
        yield cl, client


@pytest.fixture
def dask_executor(cluster):
    with DaskExecutor(cluster[0].scheduler_address) as executor:
        yield executor


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    """quick.sispo (6 frames) and its two-point sweep on the local executor."""
    import shutil

    from conftest import EXAMPLES

    out = {}
    for name, study in (("single", ""), ("sweep", SWEEP)):
        folder = tmp_path_factory.mktemp(f"local-{name}")
        project = folder / "quick.sispo"
        shutil.copy(EXAMPLES / "quick.sispo", project)
        small_project(project, study)
        outcome = run_batch(project, stages=STAGES, cache_dir=folder / "cache", out_dir=folder / "out", executor=LocalExecutor())
        assert outcome.status == "ok"
        out[name] = (project, folder / "cache", outcome)
    return out


def test_quick_on_cluster_is_identical_to_local(baseline, dask_executor, tmp_path):
    project, local_cache, local = baseline["single"]
    events = []
    progress = Progress()
    progress.subscribe(lambda event, task: events.append((event, task.name, task.done)))
    outcome = run_batch(project, stages=STAGES, cache_dir=tmp_path / "cache", out_dir=tmp_path / "out", executor=dask_executor,
                        progress=progress)
    assert outcome.status == "ok", outcome.runs[0].error
    assert keys(outcome) == keys(local)
    assert summaries(outcome) == summaries(local)
    assert_same_cache(local_cache, tmp_path / "cache")
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["executor"]["name"] == "dask" and manifest["executor"]["workers"] == 2
    # the jobs panel / bars see every render frame arrive as its task completes
    render = [done for event, name, done in events if name == "render" and event == "advance"]
    assert render == [1, 2, 3, 4, 5, 6]


def test_sweep_on_cluster_is_identical_and_shares_upstream(baseline, dask_executor, tmp_path):
    project, local_cache, local = baseline["sweep"]
    progress = Progress()
    outcome = run_batch(project, stages=STAGES, cache_dir=tmp_path / "cache", out_dir=tmp_path / "out", executor=dask_executor,
                        progress=progress)
    assert outcome.status == "ok", [o.error for o in outcome.runs]
    assert [o.run.run_id for o in outcome.runs] == [o.run.run_id for o in local.runs]
    assert keys(outcome) == keys(local)
    assert summaries(outcome) == summaries(local)
    assert_same_cache(local_cache, tmp_path / "cache")
    # the two points ran at once, yet each shared stage was computed by exactly one of them
    for stage in ("scene", "render", "compose"):
        computed = [r.cache_hit for o in outcome.runs for r in o.records if r.name == stage]
        assert sorted(computed) == [False, True], stage
    assert {name.split("/")[0] for name in progress.tasks} == {o.run.run_id for o in outcome.runs}


def test_killed_worker_mid_task_still_completes(baseline, cluster, dask_executor, tmp_path):
    project, local_cache, local = baseline["single"]
    _, client = cluster
    killed: list[str] = []

    def _kill(worker: str) -> None:  # SIGKILL the worker process while its Blender worker renders
        pid = client.run(os.getpid, workers=[worker])[worker]
        os.kill(pid, signal.SIGKILL)
        killed.append(worker)

    killer = _when_render_runs(client, _kill, 0.5)
    outcome = run_batch(project, stages=STAGES, cache_dir=tmp_path / "cache", out_dir=tmp_path / "out", executor=dask_executor)
    killer.join(timeout=5)
    assert killed, "no render task was seen running"
    assert outcome.status == "ok", outcome.runs[0].error
    assert keys(outcome) == keys(local)
    assert summaries(outcome) == summaries(local)
    assert_complete(tmp_path / "cache")
    assert_same_cache(local_cache, tmp_path / "cache")
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it; later tests get two workers again


def _when_render_runs(client, action, delay_s: float) -> threading.Thread:
    """Call ``action(worker)`` ``delay_s`` after a render task is first seen running on a worker."""
    def _watch():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            for worker, tasks in client.processing().items():
                if any(str(t).startswith("render-") for t in tasks):
                    time.sleep(delay_s)
                    action(worker)
                    return
            time.sleep(0.05)

    thread = threading.Thread(target=_watch, daemon=True)
    thread.start()
    return thread


def test_cancel_stops_cluster_tasks_and_their_blender_workers(baseline, cluster, dask_executor, tmp_path):
    project = baseline["single"][0]
    _, client = cluster
    token = CancelToken()
    watcher = _when_render_runs(client, lambda worker: token.cancel("test cancel"), 0.3)
    outcome = run_batch(project, stages=STAGES, cache_dir=tmp_path / "cache", out_dir=tmp_path / "out", executor=dask_executor,
                        token=token)
    watcher.join(timeout=5)
    assert outcome.status == "cancelled"
    assert {r.name: r.status for r in outcome.runs[0].records}["render"] == "cancelled"
    deadline = time.monotonic() + 20
    while any(client.processing().values()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(client.processing().values()), "cluster tasks still running after cancel"
    time.sleep(3.0)  # a Blender worker left running would commit its frames by now
    assert_complete(tmp_path / "cache")
    cache = Cache(tmp_path / "cache")
    stages = {cache.get(k).meta["stage"] for k in cache.keys()}
    assert "scene" in stages and "render" not in stages  # no frame was committed after the cancel
    # the same executor runs the next batch (the GUI's Retry): the cancel belonged to the first one only
    again = run_batch(project, stages=STAGES, cache_dir=tmp_path / "cache", out_dir=tmp_path / "out",
                      executor=dask_executor)
    assert again.status == "ok", again.runs[0].error
    assert_same_cache(baseline["single"][1], tmp_path / "cache")


@pytest.mark.slow
def test_full_quick_on_cluster_is_identical_to_local(dask_executor, quick_copy, tmp_path):
    """quick.sispo as shipped (40 frames, every stage; reconstruct and evaluate run as one task each).

    Every key and every other stage summary must match exactly; reconstruction is only nearly reproducible
    (the same choice and registrations, point counts within a few per cent: docs/cluster.md), so its and the
    evaluation's summaries are compared for the same fields and the same chosen model.
    """
    local = run_batch(quick_copy, cache_dir=tmp_path / "local-cache", out_dir=tmp_path / "local-out")
    assert local.status == "ok", local.runs[0].error
    remote = run_batch(quick_copy, cache_dir=tmp_path / "cache", out_dir=tmp_path / "out", executor=dask_executor)
    assert remote.status == "ok", remote.runs[0].error
    assert keys(remote) == keys(local)
    nearly = {"reconstruct", "evaluate"}
    ours, theirs = summaries(remote)["main"], summaries(local)["main"]
    assert {k: v for k, v in ours.items() if k not in nearly} == {k: v for k, v in theirs.items() if k not in nearly}
    for stage in nearly & set(theirs):
        assert sorted(ours[stage]) == sorted(theirs[stage]), stage
    assert ours["reconstruct"]["chosen"] == theirs["reconstruct"]["chosen"]
