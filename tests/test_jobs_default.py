"""``--jobs`` defaults to the usable CPUs; each task unit's thread share follows what actually runs at once."""

from __future__ import annotations

import os

import pytest

from pipeline import cpus
from pipeline.cache import Cache
from pipeline.cli import build_parser
from pipeline.executors import LocalExecutor
from pipeline.executors.tasks import worker_jobs
from pipeline.graph import Graph, run_graph
from pipeline.project import load_project

from graph_stages import PixelsStage, TimesStage


@pytest.fixture
def three_cpus(monkeypatch):
    """A process allowed on 3 CPUs of a 16-CPU node (a batch-queue job, ``taskset``)."""
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {1, 4, 7}, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 16)


def test_usable_cpus_is_the_affinity_mask_not_the_node(three_cpus):
    assert cpus.usable_cpus() == 3


def test_jobs_default_resolves_to_the_usable_cpus(three_cpus, monkeypatch, tmp_path):
    args = build_parser().parse_args(["p.sispo", "--batch", "-q"])
    assert args.jobs is None  # resolved in cmd_batch, so the help and the run agree
    seen = {}

    def fake_run_batch(path, **kw):  # stop right after the CLI has resolved its arguments
        seen.update(kw)
        raise KeyboardInterrupt

    monkeypatch.setattr("pipeline.batch.run_batch", fake_run_batch)
    monkeypatch.setattr("pipeline.cli._install_signal_handlers", lambda token: None)  # keep pytest's SIGINT
    from pipeline.cli import cmd_batch

    cmd_batch(args, ["p.sispo", "--batch"])
    assert seen["jobs"] == 3
    assert "default: the usable CPUs" in build_parser().format_help()


def test_worker_share_uses_the_usable_cpus(three_cpus):
    assert worker_jobs(1) == 1  # one worker owns all 3 usable CPUs (was ceil(16 / 3) = 6 units -> 1 thread)
    assert worker_jobs(3) == 3


class _Probe(PixelsStage):
    """PixelsStage recording the concurrency and threads each unit saw."""

    seen: list = []

    def run_item(self, ctx, item, folder):
        self.seen.append(("item", ctx.concurrency, ctx.threads))
        return super().run_item(ctx, item, folder)

    def chunk_size(self, ctx):
        return 1000  # all frames in one chunk: one unit at a time

    def run(self, ctx, folder, items):
        self.seen.append(("combine", ctx.concurrency, ctx.threads))
        return super().run(ctx, folder, items)


class _Single(TimesStage):
    seen: list = []

    def run(self, ctx, folder, items):
        self.seen.append(("single", ctx.concurrency, ctx.threads))
        return super().run(ctx, folder, items)


def test_a_unit_running_alone_gets_every_usable_cpu(three_cpus, quick_copy, tmp_path):
    """jobs = 3 with one chunk and a single-unit stage: nothing runs beside them, so no CPU is left idle."""
    _Probe.seen, _Single.seen = [], []
    with LocalExecutor() as executor:
        run_graph(load_project(quick_copy), Graph([_Single(), _Probe()]), Cache(tmp_path / "c"), executor=executor,
                  jobs=3)
    assert _Single.seen == [("single", 1, 3)]
    assert {s for s in _Probe.seen if s[0] == "item"} == {("item", 1, 3)}
    assert _Probe.seen[-1] == ("combine", 1, 3)


def test_render_chunk_size_auto_gives_one_worker_per_job(quick_copy, tmp_path):
    """'auto' (the default): 40 frames over 3 jobs -> chunks of 14, i.e. 3 workers for the whole run
    (the old default of 8 frames started 5, each paying Blender's start-up, the mesh and the BVH)."""
    from pipeline.jobs import CancelToken, Progress
    from pipeline.stage import StageContext
    from pipeline.stages.render import RenderStage

    project = load_project(quick_copy).with_changes({"render.chunk_size": "auto"})
    assert project.model.render.chunk_size == "auto"
    ctx = StageContext(project, Cache(tmp_path / "c"), "k" * 64, {}, Progress(), CancelToken(), concurrency=3)
    assert RenderStage().chunk_size(ctx) == 14
    fixed = project.with_changes({"render.chunk_size": 5})
    assert RenderStage().chunk_size(StageContext(fixed, Cache(tmp_path / "c"), "k" * 64, {}, Progress(),
                                                 CancelToken(), concurrency=3)) == 5
