"""The executor command line and the examples of docs/cluster.md, run as written there.

* ``dask scheduler`` + ``dask worker`` on this machine stand in for the lab server;
* ``--scheduler local-cluster:1`` is the laptop form;
* the SLURM launcher (``packaging/slurm_cluster.py``) prints the job script it would submit.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT
from test_executors import small_project

pytest.importorskip("distributed")
DASK = str(Path(sys.executable).with_name("dask"))


def _sispo(*args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "pipeline", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, message", [
    (["--scheduler", "foo"], "--scheduler = 'foo': expected tcp://HOST:PORT or local-cluster:N"),
    (["--executor", "local", "--scheduler", "local-cluster:2"], "--scheduler needs --executor dask"),
    (["--scheduler", "local-cluster:0"], "--scheduler = 'local-cluster:0': local-cluster needs at least 1 worker"),
])
def test_bad_executor_arguments_exit_2_with_one_line(quick_copy, tmp_path, args, message):
    res = _sispo("--batch", quick_copy, "--cache", tmp_path / "c", "--out", tmp_path / "o", *args)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [f"sispo: error: {message}"]
    assert not (tmp_path / "o").exists()


def test_unreachable_scheduler_is_one_clear_error():
    from pipeline.executors import ExecutorError
    from pipeline.executors.cluster import DaskExecutor

    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(ExecutorError) as info:
        DaskExecutor(address, connect_timeout_s=1).open()
    text = str(info.value)
    assert text.startswith(f"--scheduler {address}: no Dask scheduler answered within 1 s") and "\n" not in text


def _start_lab(tmp_path: Path, worker_prefix: list[str] | None = None):
    """``dask scheduler`` and ``dask worker --nworkers 2 --nthreads 1``, as in docs/cluster.md."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "dask-logs"
    logs.mkdir(exist_ok=True)
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=open(logs / "scheduler.log", "w"))]
    worker = [DASK, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard",
              "--local-directory", str(tmp_path / "dask-scratch")]
    procs.append(subprocess.Popen((worker_prefix or []) + worker, stdout=subprocess.DEVNULL,
                                  stderr=open(logs / "worker.log", "w")))
    return address, procs


def _stop_lab(procs) -> None:
    for proc in reversed(procs):
        proc.terminate()
    for proc in reversed(procs):
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _wait_for_workers(address: str, n: int) -> None:
    from distributed import Client

    with Client(address, timeout="30s") as client:
        client.wait_for_workers(n, timeout=60)


@pytest.fixture
def lab_server(tmp_path):
    address, procs = _start_lab(tmp_path)
    try:
        _wait_for_workers(address, 2)
        yield address
    finally:
        _stop_lab(procs)


def test_lab_server_example_runs_as_written(quick_copy, tmp_path, lab_server):
    project = small_project(quick_copy)
    cache, out = tmp_path / "shared-cache", tmp_path / "results"
    res = _sispo("--batch", project, "--scheduler", lab_server, "--cache", cache, "--out", out, "--stages", "compress",
                 "-q")
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines()[0].startswith("main: ok  scene done")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["executor"] == {"name": "dask", "scheduler": lab_server, "workers": 2, "threads": 2, "retries": 2}
    assert [s["status"] for s in manifest["stages"]] == ["done"] * 4
    again = _sispo("--batch", project, "--scheduler", lab_server, "--cache", cache, "--out", out,
                   "--stages", "compress", "-q")
    assert again.returncode == 0, again.stderr
    first = again.stdout.splitlines()[0]
    assert first.startswith("main: ok") and [w for w in first.split() if w in ("cached", "done")] == ["cached"] * 4


def test_cache_not_shared_with_the_workers_is_exit_2(quick_copy, tmp_path):
    """Workers in their own mount namespace, where the cache folder is an empty tmpfs: they cannot see it."""
    cache = tmp_path / "cache"
    cache.mkdir()
    probe = subprocess.run(["unshare", "-m", "--propagation", "private", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("needs unshare -m (root) to give the workers a filesystem of their own")
    hide = ["unshare", "-m", "--propagation", "private", "sh", "-c", f'mount -t tmpfs tmpfs "{cache}" && exec "$0" "$@"']
    address, procs = _start_lab(tmp_path, hide)
    try:
        _wait_for_workers(address, 2)
        res = _sispo("--batch", quick_copy, "--scheduler", address, "--cache", cache, "--out", tmp_path / "o", "-q")
    finally:
        _stop_lab(procs)
    assert res.returncode == 2
    line = res.stderr.strip().splitlines()
    assert len(line) == 1 and line[0].startswith(f"sispo: error: --cache {cache.resolve()}: 2 of 2 Dask workers (e.g. tcp://")
    assert line[0].endswith("do not see this folder; put the cache on a filesystem shared by this machine and the workers")
    assert not (tmp_path / "o").exists()


def test_laptop_local_cluster_form(quick_copy, tmp_path):
    started = time.monotonic()
    res = _sispo("--batch", quick_copy, "--scheduler", "local-cluster:1", "--stages", "scene",
                 "--cache", tmp_path / "c", "--out", tmp_path / "o", "-q")
    assert res.returncode == 0, res.stderr
    manifest = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert manifest["executor"]["scheduler"] == "local-cluster:1" and manifest["executor"]["workers"] == 1
    assert manifest["stages"][0]["name"] == "scene" and manifest["stages"][0]["status"] == "done"
    assert time.monotonic() - started < 120


def test_slurm_launcher_job_script():
    pytest.importorskip("dask_jobqueue")
    res = subprocess.run([sys.executable, str(ROOT / "packaging" / "slurm_cluster.py"), "--venv", "/shared/sispo/.venv",
                          "--cores", "8", "--queue", "normal", "--account", "proj", "--port", "0", "--dry-run"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    script = res.stdout
    for line in ("#SBATCH -p normal", "#SBATCH -A proj", "#SBATCH --cpus-per-task=8", "#SBATCH -t 04:00:00",
                 "source /shared/sispo/.venv/bin/activate"):
        assert line in script.splitlines(), line
    worker = [ln for ln in script.splitlines() if "dask_worker" in ln]
    assert len(worker) == 1 and worker[0].startswith("/shared/sispo/.venv/bin/python -m distributed.cli.dask_worker")
    assert "--nthreads 1" in worker[0] and "--nworkers 8" in worker[0]
