"""``noise-shadow fleet-replay``: many bags / CDnet folders replayed on a Dask cluster, one report.

    noise-shadow fleet-replay INPUT... (--config PARAMS.yaml | --scene) --out DIR [--workers N]
    noise-shadow fleet-replay --manifest FLEET.yaml --out DIR [--scheduler tcp://HOST:8786]
        [--against PREVIOUS/report.json] [--tolerance 0.005] [--report PATH] [--no-dashboard] [--json]

INPUT: bags (``.mcap`` files, rosbag2 folders), CDnet-layout folders, glob patterns or fsspec URLs. With
``--config`` every bag is replayed as ``noise-shadow replay BAG --config PARAMS.yaml`` does; with ``--scene`` every
input goes through ``noise-shadow video`` (chart-free). A manifest gives each input its own configuration
(:func:`noise_shadow_ros.fleet.load_manifest`). One Dask task per bag: ``DIR/<job>/replay.mcap`` (or ``labels/``)
and ``DIR/<job>/scores.json``, then ``DIR/report.json`` and ``DIR/report.txt`` (frames, frames/s, F,
shadow-as-change per job and overall; with ``--against``, the changes and regressions).

Without ``--scheduler`` a LocalCluster of ``--workers`` processes (default: the CPU count) on 127.0.0.1. ``DIR``
(and ``--report``, ``--against``) may be an fsspec URL (``s3://bucket/run``; the workers upload their outputs).
On a terminal a progress bar of frames (stderr); none with ``--json`` or when stderr is not a terminal.

Exit status: 0 every job ok and no regression; 1 a job failed (its error is in the report; the others ran) or
regressed; 2 a user error (bad manifest, input, params file, unreachable scheduler), nothing run.
"""
from __future__ import annotations

import sys


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fleet-replay", help="replay many bags or CDnet folders on a Dask cluster (one task per bag) into one report",
        description="Replay many bags (MCAP, rosbag2 folders) or CDnet-layout folders on a Dask cluster, one task per "
                    "bag, into per-bag outputs and one report: frames, frames/s, F and shadow-as-change per bag and "
                    "overall, compared with a previous report (exit status 1 on a failed bag or a regression).",
    )
    parser.add_argument("inputs", nargs="*", metavar="INPUT",
                        help="bags, rosbag2 folders, CDnet folders, globs or fsspec URLs (or use --manifest)")
    parser.add_argument("--manifest", metavar="FLEET.yaml", help="jobs, each with its own configuration")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--config", metavar="PARAMS.yaml", help="detection_node params file for every INPUT bag")
    mode.add_argument("--scene", action="store_true", help="scene mode (chart-free, noise-shadow video) for every "
                                                           "INPUT")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output folder or fsspec URL (s3://bucket/run), writable by every worker "
                             "(DIR/<job>/...)")
    parser.add_argument("--report", metavar="PATH", help="report JSON (default DIR/report.json; table beside it)")
    parser.add_argument("--against", metavar="REPORT.json", help="a previous report: show changes and regressions")
    parser.add_argument("--tolerance", type=float, default=0.005,
                        help="F drop / shadow-as-change rise (absolute, 0..1) counted as a regression "
                             "(default %(default)s)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://HOST:8786); "
                                                               "default: a LocalCluster on this machine")
    parser.add_argument("--workers", type=int, default=None,
                        help="LocalCluster worker processes, one thread each (default: the CPU count)")
    parser.add_argument("--topic", default="/camera/image_raw", help="image topic (default %(default)s)")
    parser.add_argument("--truth-topic", default="/ground_truth/labels",
                        help="ground-truth topic, scored when present (default %(default)s)")
    parser.add_argument("--node", default="/detection_node", help="node name for the params file and output topics")
    parser.add_argument("--no-dashboard", action="store_true", help="no Dask dashboard (LocalCluster)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object as the last line")
    parser.set_defaults(func=run)


def run(args) -> int:
    from noise_shadow_ros.cli import CommandError, emit_json
    from noise_shadow_ros import fleet

    if args.scheduler and args.workers:
        raise CommandError("--workers is for the LocalCluster; a --scheduler's cluster has its own workers")
    if not 0 <= args.tolerance <= 1:
        raise CommandError(f"--tolerance must be in [0, 1], got {args.tolerance}")
    try:
        previous = fleet.load_report(args.against) if args.against else None
        if args.manifest:
            if args.inputs or args.config or args.scene:
                raise CommandError("give INPUTs with --config/--scene, or --manifest, not both")
            jobs = fleet.load_manifest(args.manifest)
        else:
            if not args.inputs:
                raise CommandError("no inputs: give bags / folders / globs, or --manifest")
            if not (args.config or args.scene):
                raise CommandError("give --config PARAMS.yaml (replay mode) or --scene (scene mode) for the inputs, "
                                   "or a --manifest")
            jobs = fleet.jobs_from_inputs(args.inputs, config=args.config, scene=True if args.scene else None,
                                          topic=args.topic, truth_topic=args.truth_topic, node=args.node)
    except fleet.FleetError as exc:
        raise CommandError(str(exc)) from None
    # a bar of frames on a terminal; nothing with --json or when stderr is not a terminal (a log, CI)
    bar = None if args.json or not sys.stderr.isatty() else fleet._ProgressBar(len(jobs))

    def log(line: str) -> None:
        print(line, file=sys.stderr)

    print(f"{len(jobs)} job(s) -> {args.out}", file=sys.stderr)
    try:
        report = fleet.run_fleet(jobs, args.out, scheduler=args.scheduler, workers=args.workers,
                                 dashboard=not args.no_dashboard, log=log, progress=bar,
                                 frame_progress=bar.frames if bar else None)
    except fleet.FleetError as exc:
        raise CommandError(str(exc)) from None
    if previous is not None:
        try:
            fleet.compare_reports(report, previous, tolerance=args.tolerance)
        except fleet.FleetError as exc:
            raise CommandError(f"{args.against}: {exc}") from None
    path, table = fleet.write_report(report, args.report or f"{args.out}/report.json")
    if args.json:
        emit_json(report)
    else:
        print(fleet.format_report(report))
        print(f"report: {path} (table {table})")
    bad = report["overall"]["jobs"] - report["overall"]["ok"]
    regressions = (report.get("against") or {}).get("regressions", [])
    return 1 if bad or regressions else 0
