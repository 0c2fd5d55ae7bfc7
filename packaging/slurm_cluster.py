"""Start a Dask cluster of SLURM jobs for SISPO Studio (dask-jobqueue) and keep it up until Ctrl-C.

Run it on the cluster's login node inside the SISPO Studio venv (``pip install 'sispo-studio[cluster]'``
or ``pip install dask-jobqueue==0.9.0``), then, from a second shell on the same node::

    sispo --batch study.sispo --scheduler tcp://LOGIN-NODE:8786 --cache /shared/sispo-cache

Each SLURM job runs ``--processes`` single-threaded Dask workers on ``--cores`` CPUs (one task per CPU:
a render chunk's Blender worker then gets the job's CPUs divided among the workers). ``--dry-run`` prints
the job script that would be submitted and exits (no SLURM needed). See ``docs/cluster.md``.
"""

from __future__ import annotations

import argparse
import sys
import time


def build_parser() -> argparse.ArgumentParser:
    """Command line of the launcher."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--jobs", type=int, default=2, help="SLURM jobs to submit (default 2)")
    p.add_argument("--cores", type=int, default=16, help="CPUs per job (default 16)")
    p.add_argument("--processes", type=int, default=None, help="Dask workers per job (default: --cores)")
    p.add_argument("--memory", default="64GB", help="memory per job (default 64GB)")
    p.add_argument("--walltime", default="04:00:00", help="job time limit (default 04:00:00)")
    p.add_argument("--queue", default=None, help="SLURM partition (-p)")
    p.add_argument("--account", default=None, help="SLURM account (-A)")
    p.add_argument("--venv", required=True, help="SISPO Studio venv on the shared filesystem (activated in each job)")
    p.add_argument("--port", type=int, default=8786, help="scheduler port on this node (default 8786)")
    p.add_argument("--local-dir", default=None, help="node-local scratch for the workers (e.g. $TMPDIR)")
    p.add_argument("--dry-run", action="store_true", help="print the job script and exit")
    return p


def make_cluster(args):
    """The :class:`dask_jobqueue.SLURMCluster` for ``args`` (not yet scaled)."""
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError:
        sys.exit("slurm_cluster.py needs dask-jobqueue: pip install 'sispo-studio[cluster]'")
    processes = args.processes or args.cores
    return SLURMCluster(
        cores=args.cores,
        processes=processes,  # cores // processes threads per worker: 1 by default
        memory=args.memory,
        walltime=args.walltime,
        queue=args.queue,
        account=args.account,
        job_name="sispo-worker",
        job_script_prologue=[f"source {args.venv}/bin/activate"],
        worker_extra_args=["--local-directory", args.local_dir] if args.local_dir else [],
        python=f"{args.venv}/bin/python",
        scheduler_options={"port": args.port, "dashboard_address": ":0"},
    )


def main(argv: list[str] | None = None) -> int:
    """Start the cluster, scale it to ``--jobs`` jobs and wait."""
    args = build_parser().parse_args(argv)
    cluster = make_cluster(args)
    try:
        if args.dry_run:
            print(cluster.job_script())
            return 0
        cluster.scale(jobs=args.jobs)
        print(f"scheduler: {cluster.scheduler_address}  ({args.jobs} SLURM jobs of {args.cores} CPUs requested)")
        print(f"run:  sispo --batch PROJECT.sispo --scheduler {cluster.scheduler_address} --cache /shared/sispo-cache")
        while True:
            time.sleep(60)
    except KeyboardInterrupt:
        print("stopping the cluster (cancelling its SLURM jobs)")
    finally:
        cluster.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
