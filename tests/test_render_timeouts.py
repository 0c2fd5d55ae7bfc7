"""Worker timeouts that fit the work (a heartbeat scaled by pixels x samples x rate), kills and retries
logged at the normal verbosity, and an ETA weighed by each frame's expected work."""

from __future__ import annotations

import logging
import sys
import textwrap
import time
from types import SimpleNamespace

import pytest

from pipeline.jobs import CancelToken, Progress, run_process
from pipeline.render import job as render_job
from pipeline.render.job import (RATE_PRIOR_CPU_S, TIMEOUT_FLOOR_S, TIMEOUT_SAFETY, WORKER_STARTUP_S, Heartbeat,
                                 frame_work)

W, H = 2464, 2054


def _setup(threads=2, frame_timeout_s=None, **kw):
    return SimpleNamespace(width=W, height=H, job={"render": {"threads": threads}}, frame_timeout_s=frame_timeout_s,
                           measured_rate_s=None, **kw)


def test_a_256_spp_full_frame_gets_time_to_finish():
    """The case that was killed at 600 s and restarted from zero: now the limit follows the work."""
    frame = {"id": "f0060", "samples": 256, "crop": None}
    beat = Heartbeat(_setup(), [frame])
    expected = W * H * 256 * RATE_PRIOR_CPU_S / 2
    assert beat.expected_s() == pytest.approx(expected, rel=1e-3)
    assert beat.limit_s() == pytest.approx(WORKER_STARTUP_S + TIMEOUT_SAFETY * expected, rel=1e-3)
    assert beat.limit_s() > 8 * 600  # (the old fixed 600 s); a 2304 spp frame gets 9x more again
    assert "f0060" in beat.describe() and "prior" in beat.describe()


def test_the_limit_follows_the_measured_rate_and_the_next_frame():
    small = {"id": "f0000", "samples": 20, "crop": [0, 0, 40, 40]}
    big = {"id": "f0001", "samples": 20, "crop": [0, 0, 1200, 1100]}
    setup = _setup()
    beat = Heartbeat(setup, [small, big])
    assert beat.limit_s() == WORKER_STARTUP_S + TIMEOUT_FLOOR_S  # a tiny first frame: the floor
    beat.finished("f0000", 0.5)  # 0.5 s for 40x40x20 (+ overhead): the measured rate replaces the prior
    rate = 0.5 / frame_work(small, W, H)
    assert setup.measured_rate_s == pytest.approx(rate)
    assert beat.expected_s() == pytest.approx(frame_work(big, W, H) * rate)
    assert beat.limit_s() == pytest.approx(max(TIMEOUT_FLOOR_S, TIMEOUT_SAFETY * beat.expected_s()))
    assert "measured" in beat.describe()
    fixed = Heartbeat(_setup(frame_timeout_s=900.0), [small, big])
    assert fixed.limit_s() == 960.0  # a fixed render.frame_timeout per frame, 60 s more for the start-up
    fixed.finished("f0000", 0.5)
    assert fixed.limit_s() == 900.0


def test_frame_work_of_empty_zoomed_and_full_frames():
    from pipeline.boxes import EMPTY

    assert frame_work({"crop": EMPTY, "samples": 9}, W, H) == render_job.FRAME_OVERHEAD_PX_SPP
    assert frame_work({"crop": None, "zoom": 30.0, "samples": 4}, W, H) == 48 * 48 * 4 + render_job.FRAME_OVERHEAD_PX_SPP
    assert frame_work({"crop": None, "samples": 2}, W, H) == W * H * 2 + render_job.FRAME_OVERHEAD_PX_SPP


def test_run_process_heartbeat_kills_only_a_silent_worker():
    talker = [sys.executable, "-c", "import time\nfor i in range(8):\n    print(i, flush=True); time.sleep(0.2)"]
    res = run_process(talker, idle_timeout_s=lambda: 0.8)
    assert res.returncode == 0 and not res.timed_out and res.seconds > 1.2  # alive past 0.8 s: it keeps talking
    silent = [sys.executable, "-c", "import time; print('start', flush=True); time.sleep(30)"]
    t0 = time.monotonic()
    res = run_process(silent, idle_timeout_s=lambda: 0.8)
    assert res.timed_out and time.monotonic() - t0 < 10


HANGING_WORKER = textwrap.dedent("""
    import json, sys, time
    job = json.load(open(sys.argv[-1]))
    for k, frame in enumerate(job["frames"]):
        if frame["id"] == "f0002":
            time.sleep(60)  # hangs on this frame, every time
        open(frame["out"], "w").write("x")
        print("FRAME", frame["id"], "0.01", flush=True)
""")


def test_a_hung_worker_is_killed_retried_once_and_logged(tmp_path, monkeypatch, caplog):
    """The Cycles engine's retry loop with a worker that hangs on one frame: the other frames finish,
    the kill and the retry are warnings (shown without -v), the hung frame fails with the reason."""
    from pipeline.render.engines.cycles import CyclesEngine

    script = tmp_path / "worker.py"
    script.write_text(HANGING_WORKER)

    def fake_launch(job, frames, folder, token, timeout_s, on_line, idle_timeout_s=None):
        import json

        path = tmp_path / "job.json"
        path.write_text(json.dumps({**job, "frames": frames}))
        return run_process([sys.executable, str(script), str(path)], token=token, on_line=on_line,
                           idle_timeout_s=idle_timeout_s)

    monkeypatch.setattr(render_job, "launch_worker", fake_launch)
    monkeypatch.setattr(render_job, "WORKER_STARTUP_S", 1.0)
    monkeypatch.setattr(render_job, "TIMEOUT_FLOOR_S", 1.0)
    frames = [{"id": f"f{k:04d}", "samples": 1, "crop": [0, 0, 8, 8]} for k in range(4)]
    setup = _setup(folder=tmp_path, device_used=None)
    done, failed = {}, {}
    with caplog.at_level(logging.WARNING, logger="pipeline.render.engines.cycles"):
        CyclesEngine().render(setup, frames, {f["id"]: tmp_path / f"{f['id']}.exr" for f in frames}, CancelToken(),
                              lambda i, facts: done.setdefault(i, facts), lambda i, why: failed.setdefault(i, why))
    assert sorted(done) == ["f0000", "f0001", "f0003"] and list(failed) == ["f0002"]
    assert "no frame finished in time" in failed["f0002"] and "after one retry" in failed["f0002"]
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 2 and "retrying them in a new worker" in warnings[0] and "giving up" in warnings[1]
    assert "frame f0002" in warnings[0]


def test_eta_weighs_items_by_their_expected_work():
    """Ten frames, the last one 91 % of the work: after the nine small ones the ETA is the big one's."""
    progress = Progress()
    task = progress.start("render", total=10)
    progress.set_work("render", 100.0)
    task.started = time.monotonic() - 9.0  # nine small frames took 9 s (1 unit of work per second)
    for _ in range(9):
        progress.advance("render", work=1.0)
    assert task.eta_s == pytest.approx(91.0, rel=0.02)  # unweighted it would say 1 s
    progress.advance("render", work=91.0)
    assert task.eta_s is None
