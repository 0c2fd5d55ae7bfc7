"""Command line of SISPO Studio (``sispo``) and of ``python -m pipeline``.

Exit codes: 0 ok, 2 invalid project or arguments, 3 a stage failed,
130 cancelled (Ctrl-C or SIGTERM).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import time
from pathlib import Path

from . import __version__
from .cpus import usable_cpus

EXIT_OK, EXIT_INVALID, EXIT_STAGE_FAILED, EXIT_CANCELLED = 0, 2, 3, 130

DESCRIPTION = """\
SISPO Studio: mission analysis for spacecraft fly-bys of small bodies.

  sispo                              open the GUI
  sispo PROJECT.sispo                open the GUI on a project
  sispo --batch PROJECT.sispo        run the project headless (same as python -m pipeline)
  sispo --batch PROJECT.sispo --scheduler tcp://HOST:8786
                                     run its tasks on a Dask cluster (docs/cluster.md)
  sispo validate PROJECT.sispo       check a project file and print its SI values
  sispo import-sispo definition.json -o PROJECT.sispo
                                     convert a SISPO 0.1.0 definition.json
  sispo cache gc [--cache DIR]       delete cache entries no project run uses
  sispo cache info [--cache DIR]     show cache location and size
  sispo cache verify [--repair]      check every cache entry's checksums (--repair quarantines damaged ones)
  sispo examples [DIR]               copy the example projects into DIR (default ./sispo-examples)
"""

EPILOG = """\
exit codes: 0 ok, 2 invalid project or arguments, 3 a stage failed, 130 cancelled.
cache: --cache, else $SISPO_CACHE, else ~/.cache/sispo-studio. Results go to the
project's output.dir (relative to the project file) unless --out is given.
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like invalid projects
        self.print_usage(sys.stderr)
        print(f"sispo: error: {message}", file=sys.stderr)
        sys.exit(EXIT_INVALID)


def build_parser() -> argparse.ArgumentParser:
    """The main parser (GUI and batch options)."""
    parser = _Parser(prog="sispo", description=DESCRIPTION, epilog=EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("project", nargs="?", help="project file (*.sispo)")
    parser.add_argument("--batch", action="store_true", help="run headless instead of opening the GUI")
    parser.add_argument("--stages", metavar="LIST",
                        help="comma-separated stages to run (their upstream stages run or come from the cache)")
    parser.add_argument("--force", action="store_true", help="recompute the selected stages even when cached")
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="parallel items per stage with the local executor (default: the usable CPUs, "
                             f"{usable_cpus()} here)")
    parser.add_argument("--executor", choices=["local", "dask"], default=None,
                        help="where tasks run: local (this process, default) or dask (a Dask cluster)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="Dask scheduler tcp://HOST:8786, or local-cluster:N to start N workers here "
                             "(implies --executor dask; default $SISPO_SCHEDULER, else local-cluster:<CPUs>)")
    parser.add_argument("--cache", metavar="DIR", help="cache folder")
    parser.add_argument("--out", metavar="DIR", help="results folder (overrides output.dir)")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress output, only errors (COLMAP's too) and the final lines")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output: COLMAP's warnings and the stages' info (-vv: debug and every "
                             "COLMAP line)")
    parser.add_argument("--version", action="version", version=f"sispo-studio {__version__}")
    return parser


def _sub_parser(command: str) -> argparse.ArgumentParser:
    parser = _Parser(prog=f"sispo {command}")
    if command == "validate":
        parser.add_argument("project")
    elif command == "import-sispo":
        parser.add_argument("definition", help="SISPO 0.1.0 or 0.2.0 definition.json")
        parser.add_argument("-o", "--output", required=True, help="project file to write")
        parser.add_argument("--from-version", choices=["0.1.0", "0.2.0"],
                            help="the SISPO version the file was written for (default: detected from its keys)")
        parser.add_argument("--as-intended", action="store_true",
                            help="read the file's evident intent instead of what SISPO's code simulated")
        parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    elif command == "examples":
        parser.add_argument("folder", nargs="?", default="sispo-examples", help="where to copy them")
        parser.add_argument("--overwrite", action="store_true", help="replace example files already there")
    elif command == "cache":
        parser.add_argument("action", choices=["gc", "info", "verify"])
        parser.add_argument("--cache", metavar="DIR")
        parser.add_argument("--dry-run", action="store_true", help="gc: only say what would be removed")
        parser.add_argument("--repair", action="store_true",
                            help="verify: move damaged entries to quarantine/ (the next run recomputes them)")
    return parser


SUBCOMMANDS = ("validate", "import-sispo", "cache", "examples")


def _setup_logging(verbose: int, quiet: bool = False) -> None:
    """Python logging and COLMAP's glog level (before anything imports pycolmap; see :mod:`.colmap_log`)."""
    from . import colmap_log

    logging.basicConfig(level=colmap_log.python_level(verbose, quiet),
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    colmap_log.configure(verbose, quiet)


def _install_signal_handlers(token) -> None:
    def _handler(signum, frame):
        if token.cancelled:
            raise KeyboardInterrupt
        token.cancel(f"cancelled by {signal.Signals(signum).name}")
        print("\nsispo: cancelling (press Ctrl-C again to abort)...", file=sys.stderr)

    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)


def cmd_batch(args, argv: list[str]) -> int:
    """Run a project headless; returns the exit code."""
    from .batch import run_batch
    from .executors import ExecutorError, make_executor
    from .jobs import CancelToken, Progress
    from .project import ProjectError
    from .progress_bars import attach_bars

    if not args.project:
        print("sispo: error: --batch needs a project file", file=sys.stderr)
        return EXIT_INVALID
    if args.jobs is None:
        args.jobs = usable_cpus()
    if args.jobs < 1:
        print(f"sispo: error: --jobs = {args.jobs}: expected an integer >= 1", file=sys.stderr)
        return EXIT_INVALID
    stages = [s.strip() for s in args.stages.split(",") if s.strip()] if args.stages else None
    token, progress = CancelToken(), Progress()
    try:
        executor = make_executor(args.executor or ("dask" if args.scheduler else "local"), args.scheduler)
    except ExecutorError as exc:
        print(f"sispo: error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    if not args.quiet:
        attach_bars(progress)
    if args.verbose == 1 and not args.quiet:
        from .colmap_log import explain_known_warnings, user_level

        if user_level() is None:
            print(f"sispo: {explain_known_warnings()}", file=sys.stderr)
    if threading_main():
        _install_signal_handlers(token)
    started = time.time()
    try:
        with executor:
            outcome = run_batch(args.project, stages=stages, force=args.force, jobs=args.jobs, cache_dir=args.cache,
                                out_dir=args.out, progress=progress, token=token, argv=argv, executor=executor)
    except ProjectError as exc:
        print(f"sispo: invalid project: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except ExecutorError as exc:
        print(f"sispo: error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except KeyboardInterrupt:
        print("sispo: aborted", file=sys.stderr)
        return EXIT_CANCELLED
    except OSError as exc:  # disk full or a folder gone mid-run: one line, never a traceback
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"sispo: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return EXIT_STAGE_FAILED
    for run in outcome.runs:
        line = f"{run.run.run_id}: {run.status}"
        line += "".join(f"  {r.name} {'cached' if r.cache_hit else r.status} {r.seconds:.2f}s" for r in run.records)
        print(line)
        if run.error:
            print(f"sispo: {run.error}", file=sys.stderr)
    print(f"results: {outcome.folder}")
    print(_report_line(outcome, started))
    if outcome.status == "cancelled":
        return EXIT_CANCELLED
    return EXIT_STAGE_FAILED if outcome.status == "failed" else EXIT_OK


def _report_line(outcome, started: float) -> str:
    """The last line of a batch run: the report's full path, or why this run wrote none.

    A ``report.html`` older than ``started`` (a previous run's, in a reused folder) is not this run's.
    """
    report = Path(outcome.folder).resolve() / "report.html"
    try:
        if report.stat().st_mtime >= started - 1.0:  # 1 s: file systems with coarse time stamps
            return f"report: {report}"
    except OSError:
        pass
    return f"report: none written to {report} (output.report = false, or the run stopped before it)"


def threading_main() -> bool:
    """True in the main thread (signal handlers can only be installed there)."""
    import threading

    return threading.current_thread() is threading.main_thread()


def cmd_validate(args) -> int:
    """Validate a project and print a short SI summary."""
    from .project import ProjectError, load_project
    from .project.study import expand_study

    try:
        project = load_project(args.project)
        runs = expand_study(project)
    except ProjectError as exc:
        print(f"sispo: invalid project: {exc}", file=sys.stderr)
        return EXIT_INVALID
    m = project.model
    print(f"{Path(args.project).name}: valid (schema {m.schema_version}), {len(runs)} run(s)")
    if m.scene.kind == "flyby":
        print(f"  encounter: {m.encounter.distance:.6g} m at {m.encounter.speed:.6g} m/s, {m.encounter.date.text}")
        print(f"  sampling: {m.sampling.frames} frames over {m.sampling.duration:.6g} s ({m.sampling.mode})")
    elif m.scene.kind == "states":
        print(f"  scene: {m.sampling.frames} frames from given states, first at {m.scene.states[0].epoch.text}")
    else:
        print(f"  scene: {m.sampling.frames} frames over {m.sampling.duration:.6g} s around {m.scene.epoch.text}, "
              f"states from {m.scene.sc_oem} and {m.scene.body_oem}")
    print(f"  instrument: {m.instrument.width}x{m.instrument.height} px, f = {m.instrument.focal_length:.6g} m")
    for line in body_lines(m):
        print(f"  {line}")
    print(f"  results: {project.output_dir}")
    for note in project.migrations:
        print(f"  migrated {note}")
    rows = si_values(project)
    if rows:
        print("SI values of the fields the file sets (as written -> as used):")
        for name, written, used in rows:
            print(f"  {name} = {written}" + (f" -> {used}" if used != written else ""))
    return EXIT_OK


def body_lines(model) -> list[str]:
    """One line per body of the system (SI): name, role, diameter; a secondary's semi-major axis and period.

    The period is the file's, or Kepler's third law from its ``gm`` (labelled so).
    """
    import math

    lines = [f"body: {model.body.name} (primary), diameter {model.body.diameter:.6g} m"]
    for sec in model.secondaries:
        orbit = sec.orbit
        if orbit.period is not None:
            period = f"period {orbit.period:.6g} s"
        else:
            period = f"period {2.0 * math.pi * math.sqrt(orbit.a ** 3 / orbit.gm):.6g} s (from gm)"
        lines.append(f"body: {sec.name} (secondary), diameter {sec.diameter:.6g} m, a = {orbit.a:.6g} m, {period}")
    return lines


def _si_text(written, value) -> str:
    """``value`` (the validated model's) as text, with its SI unit when ``written`` carried a unit."""
    from .timescales import Epoch
    from .units import _UNITS, si_unit

    if isinstance(value, Epoch):  # the instant the stages use: a TDB Julian date
        return f"JD {value.jd1 + value.jd2:.8f} TDB"
    if isinstance(value, float) and isinstance(written, str):
        unit = written.strip().partition(" ")[2].strip()
        for dimension, units in _UNITS.items():
            if unit in units:
                return f"{value:.9g} {si_unit(dimension)}"
        return f"{value:.9g}"
    if isinstance(value, bool) or value is None:
        return str(value).lower() if isinstance(value, bool) else "none"
    return str(value)


def si_values(project) -> list[tuple[str, str, str]]:
    """``(section.field, value as written, value as used in SI)`` for every scalar field the file sets.

    Quantities (``"20 km"``) show the SI value the stages use (``20000 m``); lists and tables
    (``rd``, ``[study]``) are shown as written.
    """
    rows = []
    for section, values in project.raw.items():
        if not isinstance(values, dict) or section == "study":
            continue
        model_section = getattr(project.model, section, None)
        for key, written in values.items():
            if isinstance(written, (dict, list)):
                rows.append((f"{section}.{key}", str(written), str(written)))
                continue
            value = getattr(model_section, key, written) if model_section is not None else written
            shown = f'"{written}"' if isinstance(written, str) else _si_text(written, written)
            same = value is written or (isinstance(written, str) and str(value) == written)
            rows.append((f"{section}.{key}", shown, shown if same else _si_text(written, value)))
    return rows


def cmd_import(args) -> int:
    """Convert a SISPO 0.1.0 / 0.2.0 definition.json (every problem of the file on one line)."""
    from .project import ProjectError
    from .project.legacy import LegacyError, import_definition

    out = Path(args.output)
    if out.exists() and not args.overwrite:
        print(f"sispo: error: {out} exists; pass --overwrite to replace it (the old file is kept as .bak)",
              file=sys.stderr)
        return EXIT_INVALID
    try:
        project, warnings = import_definition(args.definition, out, version=args.from_version,
                                              as_intended=args.as_intended)
    except (LegacyError, ProjectError) as exc:
        print(f"sispo: cannot import: {exc}", file=sys.stderr)
        return EXIT_INVALID
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr)
    project.save(out)
    print(f"wrote {out}")
    return EXIT_OK


def cmd_cache(args) -> int:
    """Cache maintenance."""
    from .cache import Cache

    try:
        cache = Cache(args.cache)
    except OSError as exc:  # a file where the folder should be, or no permission: one line
        print(f"sispo: error: cache folder {args.cache or 'default'}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_INVALID
    if args.action == "info":
        keys = cache.keys()
        size = sum(f.stat().st_size for f in cache.objects.rglob("*") if f.is_file())
        print(f"cache: {cache.root}\nentries: {len(keys)}\nsize: {size / 1e6:.1f} MB")
        return EXIT_OK
    if args.action == "verify":
        checked = len(list(cache.objects.glob("*/*")))
        bad = cache.verify(repair=args.repair)
        for key, label, reason in bad:
            print(f"damaged: {label}: {reason}")
        damaged = len({key for key, _, _ in bad})
        if bad and args.repair:
            print(f"{checked} entries checked, {damaged} damaged: quarantined (the next run recomputes them)")
            return EXIT_OK
        print(f"{checked} entries checked, {damaged} damaged")
        if bad:
            print("sispo: cache has damaged entries; run `sispo cache verify --repair` (or just run: damaged "
                  "entries are recomputed on use)", file=sys.stderr)
            return EXIT_STAGE_FAILED
        return EXIT_OK
    stats = cache.gc(dry_run=args.dry_run)
    if stats.get("no_lock"):
        print(f"sispo: cache {cache.root}: cannot lock gc.lock ({stats['no_lock']}), so running runs cannot be seen; "
              "nothing removed", file=sys.stderr)
        return EXIT_STAGE_FAILED
    if stats.get("busy"):
        print(f"sispo: cache {cache.root} is in use by a running batch or GUI run; nothing removed (run gc when it "
              "ends)", file=sys.stderr)
        return EXIT_STAGE_FAILED
    verb = "would remove" if args.dry_run else "removed"
    print(f"{verb} {stats['removed']} entries ({stats['bytes_freed'] / 1e6:.1f} MB), kept {stats['kept']}")
    return EXIT_OK


def cmd_examples(args) -> int:
    """Copy the shipped example projects (they come with the package) into a folder."""
    import shutil

    from .resources import resource_dir

    # the projects, and the CCSDS files and SPICE kernels the OEM and SPICE examples read beside them
    sources = sorted(p for pattern in ("*.sispo", "*.oem", "*.aem", "*.tm", "*.bsp", "*.bc", "*.tsc", "*.tf") for p in resource_dir("examples").glob(pattern))
    if not sources:
        print(f"sispo: error: no example projects found in {resource_dir('examples')}", file=sys.stderr)
        return EXIT_INVALID
    folder = Path(args.folder)
    clash = [src.name for src in sources if (folder / src.name).exists()]
    if clash and not args.overwrite:
        print(f"sispo: error: {folder / clash[0]} exists; pass --overwrite to replace the examples there",
              file=sys.stderr)
        return EXIT_INVALID
    folder.mkdir(parents=True, exist_ok=True)
    for src in sources:
        shutil.copyfile(src, folder / src.name)
        print(folder / src.name)
    return EXIT_OK


def main(argv: list[str] | None = None, batch_only: bool = False) -> int:
    """Entry point; ``batch_only`` (``python -m pipeline``) treats a bare project as ``--batch``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in SUBCOMMANDS:
        args = _sub_parser(argv[0]).parse_args(argv[1:])
        _setup_logging(getattr(args, "verbose", 0))
        commands = {"validate": cmd_validate, "import-sispo": cmd_import, "cache": cmd_cache, "examples": cmd_examples}
        return commands[argv[0]](args)
    args = build_parser().parse_args(argv)
    _setup_logging(args.verbose, args.quiet)
    if args.batch or batch_only:
        return cmd_batch(args, argv)
    print("sispo: the GUI is started by the 'sispo' command of the app; use --batch here", file=sys.stderr)
    return EXIT_INVALID
