"""Secure defaults of the local Dask cluster (issue #14, item 9): every listener of a local-cluster run is on a
loopback address, and its connections are TLS."""

from __future__ import annotations

import ipaddress

import pytest

pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")

from pipeline.executors.cluster import DaskExecutor  # noqa: E402


def _listeners() -> list[tuple[int, str, int]]:
    """(pid, address, port) of every listening inet socket of this process and its children."""
    me = psutil.Process()
    out = []
    for proc in [me] + me.children(recursive=True):
        try:
            conns = proc.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        out.extend((proc.pid, c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN)
    return out


def test_local_cluster_listens_on_loopback_only_with_tls(quick_copy, tmp_path):
    from pipeline.batch import run_batch

    before = {(ip, port) for _, ip, port in _listeners()}
    with DaskExecutor("local-cluster:1") as executor:
        assert executor.client.scheduler.address.startswith("tls://127.0.0.1:")
        outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", stages=["scene"],
                            executor=executor)
        assert outcome.status == "ok"
        sockets = [s for s in _listeners() if (s[1], s[2]) not in before]
        info = executor.client.scheduler_info()
        assert info["workers"] and all(addr.startswith("tls://127.0.0.1:") for addr in info["workers"])
    assert len(sockets) >= 4  # scheduler, its dashboard, a worker, its nanny (at least)
    for pid, ip, port in sockets:
        assert ipaddress.ip_address(ip).is_loopback, f"process {pid} listens on {ip}:{port}"
