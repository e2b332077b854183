"""Fleet replay: many bags (or CDnet-layout folders) through the detection core on a Dask cluster, one report.

Every *job* is one input with its configuration:

``replay`` mode
    a bag (MCAP file or rosbag2 folder) and a ROS 2 params file of ``detection_node`` (a parameter set and its
    overrides): the job is :func:`noise_shadow_ros.replay.replay_bag`, exactly what ``noise-shadow replay BAG
    --config PARAMS.yaml --out OUT.mcap`` runs, into ``OUT/<job>/replay.mcap`` with the summary (per-frame
    lines included) in ``OUT/<job>/scores.json``;
``scene`` mode (chart-free: no profiles)
    a CDnet-layout folder (``input/``, ``groundtruth/``, ``temporalROI.txt``): the job is the ``noise-shadow
    video`` command (:mod:`noise_shadow_ros.cli.video`) into ``OUT/<job>/labels/``, scored with
    :func:`noise_shadow_ros.core.evaluate.evaluate_folders` when the folder has ``groundtruth/`` (as
    ``noise-shadow evaluate`` does); a bag: the node's scene calibration (``calibration_source: scene``; the
    scene options become the node's ``transfer``, ``confidence``, ``change_confidence`` and ``warmup_frames``)
    through ``replay_bag`` as in replay mode, scored against the bag's truth topic when it has one. (A params
    file with ``calibration_source: scene`` in replay mode is the same.)

**One Dask task per job.** A job's state is built from its own first frames (replay: the reference is the mean
of the first ``reference_frames`` frames and the detector's tables are built on it; scene mode: the scene
noise, the reference and the shadow ratios are calibrated on the first frames), and every later frame is
classified against it. Cutting one bag into chunks would either change the result (each chunk building its own
reference) or make the chunks wait for the first one (a chain, not parallel work), so the unit of parallelism
is the bag: a camera-day is many bags (``ros2 bag record --max-bag-duration``), and the fleet spreads those.

The client (:func:`run_fleet`) starts a ``LocalCluster`` on loopback (processes, one thread each, BLAS /
OpenMP / numba / OpenCV threads 1) unless it is given a scheduler address, submits the jobs, prints the
dashboard address and a progress bar of frames (the tasks send their frame counts as Dask events), and
gathers the small per-job results (counts, timings, a SHA-256 of the labels) into one report (:func:`fleet_report`, :func:`format_report`), compared with a previous one
(:func:`compare_reports`). A job that raises is reported with its error and the others go on; a worker that
dies mid-job loses that job only: the scheduler gives it to another worker (Dask's
``distributed.scheduler.allowed-failures``, 3 by default, then the job is reported as failed).

Inputs may be fsspec URLs (``s3://bucket/bags/*.mcap`` with ``s3fs`` installed on the workers, ``file://``,
...): each worker copies its bag to a local temporary folder first. Outputs go to a path every worker and the
client can write (shared storage), or to an fsspec URL: the worker writes the job locally and uploads each file
when it is done (:func:`_job_output`, atomically where the filesystem allows: :func:`_put_file`); the report
is written by the client the same way (:func:`write_report`).
"""
from __future__ import annotations

import contextlib
import dataclasses
import glob as globbing
import hashlib
import io
import json
import math
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

__all__ = [
    "FleetError",
    "FleetJob",
    "SCENE_OPTIONS",
    "make_job",
    "expand_inputs",
    "load_manifest",
    "run_job",
    "run_fleet",
    "start_local_cluster",
    "fleet_report",
    "compare_reports",
    "format_report",
    "write_report",
    "load_report",
    "write_text",
    "read_text",
]

REPORT_FORMAT = "noise_shadow_ros fleet report 1"
#: Thread pools a worker keeps at one thread (one task per process; the machine's cores are the workers).
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                     "NUMBA_NUM_THREADS": "1"}
#: The environment a worker process starts with (Dask's ``distributed.nanny.pre-spawn-environ``): one thread
#: per pool, and glibc's malloc keeping freed frame-sized buffers. Dask's own default sets
#: ``MALLOC_TRIM_THRESHOLD_=65536``, which (setting it at all turns glibc's adaptive mmap threshold off) makes
#: every array above 128 KiB a fresh mmap with its page faults: a 640x480 replay ran 2x slower in a worker than
#: in a plain process. With the mmap threshold at glibc's maximum (32 MiB) it runs as fast as in a plain one.
#: ``MALLOC_ARENA_MAX=1``: a Dask task runs in the worker's executor thread, not the main one, and glibc gives
#: every such thread an arena of its own, built of 64 MiB mmap'ed heaps that are unmapped whenever one empties
#: (whatever the trim threshold): a replay's frame-sized buffers were faulted in again and again, 117-560 minor
#: page faults a 640x480 frame in the task thread against 4 in the main thread, and the first bag on a fresh
#: executor thread cost 24.1 against 19.3 ms CPU a frame. With the one (main) arena the task thread faults
#: 8-13 times a frame (``bench/bench_fleet.py``'s "faults" column; serial 1). A worker runs one task thread, so
#: the arena's lock has no one to wait for but Dask's event loop.
WORKER_ENV = {**SINGLE_THREAD_ENV, "MALLOC_TRIM_THRESHOLD_": "268435456",
              "MALLOC_MMAP_THRESHOLD_": "33554432", "MALLOC_ARENA_MAX": "1"}
#: Dask's settings for a fleet (the LocalCluster's; ``config/dask_fleet.yaml`` for a cluster of your own):
#:
#: * ``worker-saturation`` 1.0: a worker holds only the task it runs (Dask's default 1.1 sends a one-thread
#:   worker a second task to queue, and a worker that dies then costs that task an attempt too);
#: * the worker's statistical profiler off and its monitors slower: by default a worker samples the running
#:   task's stack every 10 ms (``distributed.worker.profile``), measures the process every 500 ms
#:   (``admin.system-monitor``), ticks its event loop every 20 ms (``admin.tick``) and the nanny polls its memory
#:   every 100 ms (``worker.memory.monitor-interval``), each taking CPU and the GIL beside the task. Measured on
#:   640x480 bags (``bench/bench_fleet.py --dask-defaults``, CPU time per frame of ~25 ms): the worker process
#:   spent 3.2 ms per frame outside the task thread with Dask's defaults, 0.7 ms with these, and the client's
#:   process (scheduler, nannies) 133 ms per bag, 52 ms with these. (Dask's dashboard then has no profile page;
#:   the task stream, progress and memory pages are unchanged.)
DASK_CONFIG = {
    "distributed.scheduler.worker-saturation": 1.0,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.tick.interval": "200ms",
    "distributed.worker.memory.monitor-interval": "1s",
}
#: Options of ``noise-shadow video`` a scene-mode job may set (name -> type), as the command's flags.
SCENE_OPTIONS: dict[str, type | tuple] = {"transfer": str, "confidence": (int, float),
                                          "change_confidence": (int, float), "calibration": int, "method": str}
#: A scene option -> the ``detection_node`` parameter it is for a bag in scene mode (the node's scene calibration).
SCENE_NODE_PARAMETERS = {"transfer": "transfer", "confidence": "confidence", "change_confidence": "change_confidence",
                         "calibration": "warmup_frames"}
_MANIFEST_KEYS = {"bag", "cdnet", "name", "config", "scene", "topic", "truth_topic", "node", "compression"}
_GLOB = "*?["


class FleetError(ValueError):
    """A user error in the fleet's inputs (manifest, paths, configuration, scheduler): one line naming it."""


@dataclass(frozen=True)
class FleetJob:
    """One input and its configuration (see the module docstring). ``parameters`` are the params file's
    parameters for the node (replay mode) or the ``noise-shadow video`` options (scene mode)."""

    name: str
    source: str
    kind: str  # "bag" | "cdnet"
    mode: str  # "replay" | "scene"
    parameters: dict = field(default_factory=dict)
    config_file: str = ""
    topic: str = "/camera/image_raw"
    truth_topic: str | None = "/ground_truth/labels"
    node: str = "/detection_node"
    compression: str = "zstd"


# ------------------------------------------------------------------------------------------ inputs
def _is_url(source: str) -> bool:
    return "://" in str(source)


def expand_inputs(item: str, base: Path | None = None) -> list[str]:
    """A path, glob pattern or fsspec URL (pattern) -> the inputs it names, sorted. Raises FleetError when it
    names nothing."""
    item = str(item)
    if _is_url(item):
        if not any(ch in item for ch in _GLOB):
            return [item]
        import fsspec

        fs, _, paths = fsspec.get_fs_token_paths(item)
        protocol = fs.protocol[0] if isinstance(fs.protocol, (tuple, list)) else fs.protocol
        found = sorted(p if _is_url(p) else f"{protocol}://{p}" for p in paths)
    else:
        path = Path(item).expanduser()
        if base is not None and not path.is_absolute():
            path = base / path
        if any(ch in item for ch in _GLOB):
            found = sorted(globbing.glob(str(path)))
        else:
            found = [str(path)] if path.exists() else []
            if not found:
                raise FleetError(f"no such bag or folder: '{path}'")
    if not found:
        raise FleetError(f"'{item}' matches no bag or folder")
    return found


def _kind_of(source: str) -> str:
    """``cdnet`` for a folder with ``input/``, else ``bag``."""
    if _is_url(source):
        return "bag"
    return "cdnet" if (Path(source) / "input").is_dir() else "bag"


def _scene_argv(options: Mapping[str, Any], where: str) -> dict:
    if options is True or options is None:
        return {}
    if not isinstance(options, Mapping):
        raise FleetError(f"{where}: 'scene' must be true or a map of {sorted(SCENE_OPTIONS)}")
    out = {}
    for key, value in options.items():
        if key not in SCENE_OPTIONS:
            raise FleetError(f"{where}: unknown scene option {key!r} (known: {', '.join(sorted(SCENE_OPTIONS))})")
        kind = SCENE_OPTIONS[key]
        if isinstance(value, bool) or not isinstance(value, kind):
            raise FleetError(f"{where}: scene option {key!r} must be a {getattr(kind, '__name__', 'number')}, "
                             f"got {value!r}")
        out[key] = value
    # the video command's own parser checks the values (choices, transfer names) before anything is submitted
    _video_args("in", "out", out, where)
    return out


def _video_args(source: str, out: str, options: Mapping[str, Any], where: str = "scene mode"):
    from noise_shadow_ros.cli import build_parser

    argv = ["video", str(source), "--out", str(out), "--json"]
    for key, value in options.items():
        argv += [f"--{key.replace('_', '-')}", str(value)]
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr):
            return build_parser().parse_args(argv)
    except SystemExit:
        message = stderr.getvalue().strip().splitlines()
        raise FleetError(f"{where}: {message[-1] if message else 'bad scene options'}") from None


def make_job(source: str, *, name: str, config: str | os.PathLike | None = None, scene: Any = None,
             kind: str | None = None, topic: str = "/camera/image_raw",
             truth_topic: str | None = "/ground_truth/labels", node: str = "/detection_node",
             compression: str = "zstd", where: str | None = None) -> FleetJob:
    """One checked job. ``config`` (a params file, read here on the client and checked with the node's rules)
    gives replay mode, ``scene`` (true or options) scene mode; exactly one of them."""
    from noise_shadow_ros.replay import DetectionConfig, read_parameters_file

    where = where or str(source)
    kind = kind or _kind_of(source)
    node = node if node.startswith("/") else "/" + node
    if (config is None) == (scene is None or scene is False):
        raise FleetError(f"{where}: give a params file (config) or scene mode (scene), one of them")
    if compression not in ("zstd", "lz4", "none"):
        raise FleetError(f"{where}: compression must be zstd, lz4 or none, got {compression!r}")
    if config is not None:
        if kind == "cdnet":
            raise FleetError(f"{where}: a CDnet folder is replayed in scene mode (chart-free): its camera has no "
                             f"noise or illuminant profile, so a parameter set does not apply")
        try:
            parameters = read_parameters_file(config, node)
            DetectionConfig.from_parameters(parameters)
        except ValueError as exc:
            raise FleetError(f"{where}: {exc}") from None
        return FleetJob(name, str(source), kind, "replay", parameters, str(config), topic, truth_topic, node,
                        compression)
    options = _scene_argv(scene, where)
    if kind == "bag":
        # a bag in scene mode is the node's scene calibration (calibration_source: scene), replayed and scored
        # against the bag's truth topic exactly as `noise-shadow replay` with such a params file does
        if "method" in options:
            raise FleetError(f"{where}: scene option 'method' is for CDnet folders (noise-shadow video); a bag in "
                             f"scene mode runs the node's scene calibration (calibration_source: scene)")
        parameters = {"calibration_source": "scene",
                      **{SCENE_NODE_PARAMETERS[key]: value for key, value in options.items()}}
        try:
            DetectionConfig.from_parameters(parameters)
        except ValueError as exc:
            raise FleetError(f"{where}: {exc}") from None
        return FleetJob(name, str(source), kind, "scene", parameters, "", topic, truth_topic, node, compression)
    return FleetJob(name, str(source), kind, "scene", options, "", topic, truth_topic, node, compression)


def _job_names(sources: Sequence[str]) -> list[str]:
    """Names from the paths below the inputs' common folder (``cam1/bag_0.mcap`` -> ``cam1__bag_0``)."""
    stems = [s.rstrip("/") for s in sources]
    if len(stems) == 1:
        return [Path(stems[0]).name.removesuffix(".mcap")]
    common = os.path.commonpath([s.replace("://", ":/") for s in stems])
    names = []
    for s in stems:
        rel = os.path.relpath(s.replace("://", ":/"), common)
        names.append(rel.removesuffix(".mcap").replace(os.sep, "__").replace("/", "__"))
    return names


def _unique(jobs: list[FleetJob]) -> list[FleetJob]:
    seen: dict[str, str] = {}
    for job in jobs:
        if job.name in seen:
            raise FleetError(f"two jobs are named {job.name!r} ({seen[job.name]} and {job.source}): give them "
                             f"names in the manifest")
        if not job.name or job.name.startswith(".") or "/" in job.name or os.sep in job.name:
            raise FleetError(f"job name {job.name!r} ({job.source}) must be a plain folder name")
        seen[job.name] = job.source
    return jobs


def jobs_from_inputs(items: Sequence[str], *, config=None, scene=None, **options) -> list[FleetJob]:
    """Jobs for command-line inputs (paths, globs, URLs), all with one configuration."""
    sources = [s for item in items for s in expand_inputs(item)]
    names = _job_names(sources)
    return _unique([make_job(s, name=n, config=config, scene=scene, **options) for s, n in zip(sources, names)])


def load_manifest(path: str | os.PathLike) -> list[FleetJob]:
    """Jobs from a YAML manifest (loaded safely)::

        defaults:                       # optional: any job key, for every job
          config: params.yaml           # replay mode: a detection_node params file (a parameter set)
        jobs:
          - bag: cam1/*.mcap            # a bag, a glob of bags or an fsspec URL
          - bag: cam2/rosbag2_folder
            config: outdoor.yaml
            name: cam2                  # default: from the path
          - cdnet: /data/cdnet/highway  # a CDnet-layout folder (scene mode)
            scene: {transfer: srgb, confidence: 2}

    Relative paths are relative to the manifest's folder. Other keys: ``topic``, ``truth_topic``, ``node``,
    ``compression``. A glob with ``name`` gets ``<name>__<path>`` names.
    """
    from noise_shadow_ros.core.profile_io import ProfileError, load_yaml

    path = Path(path)
    try:
        document = load_yaml(path, what="manifest")
    except ProfileError as exc:
        raise FleetError(str(exc)) from None
    unknown = set(document) - {"defaults", "jobs"}
    if unknown:
        raise FleetError(f"manifest {path}: unknown top-level key(s) {sorted(unknown)} (expected defaults, jobs)")
    defaults = document.get("defaults") or {}
    entries = document.get("jobs")
    if not isinstance(defaults, Mapping):
        raise FleetError(f"manifest {path}: 'defaults' must be a map")
    if not isinstance(entries, list) or not entries:
        raise FleetError(f"manifest {path}: 'jobs' must be a non-empty list")
    base = path.parent
    jobs: list[FleetJob] = []
    for k, entry in enumerate(entries, 1):
        where = f"manifest {path}, job {k}"
        if not isinstance(entry, Mapping):
            raise FleetError(f"{where}: expected a map with 'bag' or 'cdnet'")
        merged = {**defaults, **entry}
        if "config" in entry and "scene" not in entry:
            merged.pop("scene", None)
        if "scene" in entry and "config" not in entry:
            merged.pop("config", None)
        unknown = set(merged) - _MANIFEST_KEYS
        if unknown:
            raise FleetError(f"{where}: unknown key(s) {sorted(unknown)} (known: {', '.join(sorted(_MANIFEST_KEYS))})")
        if ("bag" in entry) == ("cdnet" in entry):
            raise FleetError(f"{where}: give 'bag' or 'cdnet', one of them")
        kind = "bag" if "bag" in entry else "cdnet"
        sources = expand_inputs(entry[kind], base)
        config = merged.get("config")
        if config is not None and not _is_url(str(config)) and not Path(config).is_absolute():
            config = base / config
        names = _job_names(sources)
        if merged.get("name"):
            name = str(merged["name"])
            names = [name] if len(sources) == 1 else [f"{name}__{n}" for n in names]
        options = {key: merged[key] for key in ("topic", "truth_topic", "node", "compression") if key in merged}
        for source, name in zip(sources, names):
            jobs.append(make_job(source, name=name, config=config, scene=merged.get("scene"), kind=kind,
                                 where=f"{where} ({source})", **options))
    return _unique(jobs)


# ------------------------------------------------------------------------------------------ the task
def _json(document: Any) -> str:
    """Strict JSON text as every command writes it (NaN and inf as null), indented, one trailing newline."""
    from noise_shadow_ros.cli import json_text

    return json_text(document, indent=1) + "\n"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _single_threaded() -> None:
    """One thread per task: OpenCV's pool here (BLAS/OpenMP/numba read WORKER_ENV at start-up)."""
    import cv2

    cv2.setNumThreads(1)


@contextlib.contextmanager
def _staged(source: str):
    """A local path for ``source``: itself, or (an fsspec URL) a copy in a temporary folder, removed after."""
    if not _is_url(source):
        yield Path(source)
        return
    import fsspec

    fs, path = fsspec.core.url_to_fs(source)
    folder = Path(tempfile.mkdtemp(prefix="noise_shadow_fleet_"))
    try:
        local = folder / Path(path.rstrip("/")).name
        if fs.isdir(path):
            fs.get(path.rstrip("/") + "/", str(local) + "/", recursive=True)
        else:
            fs.get(path, str(local))
        yield local
    finally:
        shutil.rmtree(folder, ignore_errors=True)


#: fsspec protocols of object stores: an object becomes visible only once its upload is complete, so a file is
#: uploaded to its final key directly (a PUT is atomic per object); any other remote filesystem gets a temporary
#: name and a rename (``fs.mv``).
OBJECT_STORES = frozenset({"s3", "s3a", "gs", "gcs", "abfs", "az", "adl", "oss", "r2"})


def _local_path(target: str) -> Path | None:
    """The local path of ``target`` (a path or a ``file://`` URL), or None for any other URL."""
    target = str(target)
    if not _is_url(target):
        return Path(target)
    if target.startswith("file://"):
        import fsspec

        return Path(fsspec.core.url_to_fs(target)[1])
    return None


def _join(base: str, *parts: str) -> str:
    return "/".join([str(base).rstrip("/"), *parts])


def _put_file(local: Path, target: str) -> None:
    """Copy the local file ``local`` to ``target`` (path or fsspec URL) atomically where the filesystem allows:
    a local path by a temporary name in the same folder and a rename, an object store by one upload to the
    final key, any other fsspec filesystem by an upload to a temporary name and a move."""
    path = _local_path(target)
    if path is not None:  # streamed (a bag may be large), fsync'd and renamed, as profile_io.atomic_write_bytes
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, partial = tempfile.mkstemp(prefix=f".partial-{path.name}.", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as handle, open(local, "rb") as source:
                shutil.copyfileobj(source, handle, 1 << 20)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(partial, path)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
        return
    import fsspec

    fs, key = fsspec.core.url_to_fs(target)
    parent = key.rsplit("/", 1)[0] if "/" in key else ""
    protocols = {fs.protocol} if isinstance(fs.protocol, str) else set(fs.protocol)
    if parent:
        fs.makedirs(parent, exist_ok=True)
    if protocols & OBJECT_STORES:
        fs.put_file(str(local), key)
        return
    partial = f"{parent}/.partial-{uuid.uuid4().hex[:8]}-{key.rsplit('/', 1)[-1]}" if parent else \
        f".partial-{uuid.uuid4().hex[:8]}-{key}"
    try:
        fs.put_file(str(local), partial)
        fs.mv(partial, key)
    except BaseException:
        with contextlib.suppress(Exception):
            fs.rm(partial)
        raise


def write_text(target: str | os.PathLike, text: str) -> str:
    """``text`` (UTF-8) to ``target``, a path or an fsspec URL, atomically where the filesystem allows
    (:func:`_put_file`). Returns ``target`` as a string."""
    path = _local_path(str(target))
    if path is not None:
        from noise_shadow_ros.core.profile_io import atomic_write_text

        atomic_write_text(path, text)
        return str(target)
    with tempfile.TemporaryDirectory(prefix="noise_shadow_fleet_") as folder:
        local = Path(folder) / "upload"
        local.write_text(text, encoding="utf-8")
        _put_file(local, str(target))
    return str(target)


def read_text(source: str | os.PathLike) -> str:
    """The UTF-8 text of a path or fsspec URL."""
    path = _local_path(str(source))
    if path is not None:
        return path.read_text(encoding="utf-8")
    import fsspec

    with fsspec.open(str(source), "rt", encoding="utf-8") as handle:
        return handle.read()


@contextlib.contextmanager
def _job_output(out_dir: str, name: str):
    """``(folder, publish)`` for a job's outputs. A local ``out_dir`` (a path or ``file://``): the folder is
    ``out_dir/name`` itself (each output is written there under a temporary name and renamed) and ``publish``
    does nothing. A remote URL: the folder is a local temporary one, and ``publish(result)`` uploads every
    file in it to ``out_dir/name/...`` (:func:`_put_file`) and points the result's ``out`` at the URL; the
    temporary folder is removed afterwards."""
    local = _local_path(out_dir)
    if local is not None:
        folder = local / name
        folder.mkdir(parents=True, exist_ok=True)
        yield folder, lambda result: None
        return
    folder = Path(tempfile.mkdtemp(prefix="noise_shadow_fleet_out_"))
    target = _join(out_dir, name)

    def publish(result: dict) -> None:
        files = sorted(p for p in folder.rglob("*") if p.is_file() and not p.name.startswith(".partial-"))
        # scores.json last: a reader that sees it finds the job's other outputs complete
        for path in sorted(files, key=lambda p: p.name == "scores.json"):
            _put_file(path, _join(target, *path.relative_to(folder).parts))
        if result.get("out"):
            result["out"] = _join(target, *Path(result["out"]).relative_to(folder).parts)

    try:
        yield folder, publish
    finally:
        shutil.rmtree(folder, ignore_errors=True)


class _LabelsDigest:
    """SHA-256 of a replay's labels: every image's header, geometry, encoding and pixels, in order.

    Over the decoded fields, not the serialised bytes: ``rclpy.serialization`` leaves the CDR alignment padding
    uninitialised, so two runs with equal labels write messages that differ in one or two padding bytes. Fed as
    the replay writes (``replay_bag(on_outputs=...)``), or from a bag (:func:`_labels_digest_bag`)."""

    def __init__(self):
        self._sha = hashlib.sha256()

    def add(self, msg) -> None:
        self._sha.update(json.dumps([msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id,
                                     msg.height, msg.width, msg.encoding, msg.is_bigendian, msg.step]).encode())
        self._sha.update(bytes(msg.data))

    def on_outputs(self, frame, images: Mapping) -> None:
        self.add(images["labels"])

    def hexdigest(self) -> str:
        return self._sha.hexdigest()


def _labels_digest_bag(bag: Path, topic: str) -> str:
    """:class:`_LabelsDigest` of the labels topic of a bag already written."""
    from noise_shadow_ros.ros.bag import BagReader

    digest = _LabelsDigest()
    with BagReader(bag) as reader:
        if topic in reader.topics:
            for m in reader.messages([topic]):
                digest.add(m.message())
    return digest.hexdigest()


def _labels_digest_folder(folder: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(folder.glob("*.png")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


PROGRESS_TOPIC = "noise_shadow_fleet_progress"


def progress_topic(out_dir: str) -> str:
    """The Dask event topic a fleet's tasks report their frames on (one per output folder)."""
    return f"{PROGRESS_TOPIC}:{out_dir}"


class _FrameReporter:
    """A running job's frames, sent to the client as Dask events (``Worker.log_event`` on
    :func:`progress_topic`): ``{"job", "total", "done"}`` when the job starts, at most every ``interval``
    seconds while it runs, and when it ends. Outside a Dask worker (a serial run) it does nothing."""

    def __init__(self, out_dir: str, job: str, total: int | None, interval: float = 0.25):
        try:
            from distributed import get_worker

            self._worker = get_worker()
        except (ImportError, ValueError):  # not in a worker
            self._worker = None
        self.topic, self.job, self.total, self.interval = progress_topic(out_dir), job, total, interval
        self.done, self._sent = 0, 0.0
        self._send()

    def _send(self) -> None:
        if self._worker is not None:
            self._sent = time.monotonic()
            self._worker.log_event(self.topic, {"job": self.job, "total": self.total, "done": self.done})

    def frame(self, _frame=None) -> None:
        self.done += 1
        if time.monotonic() - self._sent >= self.interval:
            self._send()

    def finish(self, done: int | None = None) -> None:
        if done is not None:
            self.done = done
        self._send()


def _bag_frames(bag: Path, topic: str) -> int | None:
    """Messages on ``topic`` by the bag's statistics (the progress bar's total), or None."""
    from noise_shadow_ros.ros.bag import BagReader

    try:
        with warnings.catch_warnings(), BagReader(bag) as reader:
            warnings.simplefilter("ignore")
            info = reader.topic_info().get(topic)
        return info.message_count if info is not None else None
    except Exception:  # replay_bag reports the bag's own problem
        return None


def _replay(job: FleetJob, local: Path, out: Path, out_dir: str = "") -> dict:
    from noise_shadow_ros.core.profile_io import atomic_write_text
    from noise_shadow_ros.replay import DetectionConfig, replay_bag

    config = DetectionConfig.from_parameters(job.parameters)
    target = out / "replay.mcap"
    partial = out / f".partial-{os.getpid()}-{uuid.uuid4().hex[:8]}-replay.mcap"
    digest = _LabelsDigest()  # as the labels are written: reading the output bag again cost 10 % of a replay
    frames = _FrameReporter(out_dir, job.name, _bag_frames(local, job.topic))
    try:
        report = replay_bag(local, config, partial, topic=job.topic, truth_topic=job.truth_topic, node=job.node,
                            compression=job.compression, on_outputs=digest.on_outputs, progress=frames.frame)
        frames.finish(len(report.frames))
        os.replace(partial, target)  # a worker that dies mid-bag leaves a partial file, never a short replay.mcap
    finally:
        if partial.exists():
            partial.unlink()
    for stale in out.glob(".partial-*-replay.mcap"):  # left by an attempt whose worker died
        stale.unlink(missing_ok=True)
    summary = report.summary()
    summary.update(bag=job.source, out=str(target), config_file=job.config_file)
    atomic_write_text(out / "scores.json", _json(summary))
    return {
        "status": "truncated" if report.truncated else "ok",
        "error": report.problem if report.truncated else None,
        "input_frames": len(report.frames), "processed": report.processed,
        "reference_frames": report.reference_frames, "skipped": dict(report.skipped),
        "process_s": report.process_s, "wall_s": report.wall_s, "setup_s": report.setup_s,
        "counts": dataclasses.asdict(report.total) if report.total is not None else None,
        "labels_sha256": digest.hexdigest(),
        "out": str(target),
    }


def _scene(job: FleetJob, local: Path, out: Path, out_dir: str = "") -> dict:
    from noise_shadow_ros.core.evaluate import evaluate_folders
    from noise_shadow_ros.core.profile_io import atomic_write_text

    args = _video_args(str(local), out, job.parameters, job.name)  # a CDnet folder (a bag goes to _replay)
    stdout = io.StringIO()
    # the video command has no per-frame hook: its frames are reported when it ends
    frames = _FrameReporter(out_dir, job.name, sum(1 for p in (local / "input").iterdir() if p.is_file())
                            if (local / "input").is_dir() else None)
    with contextlib.redirect_stdout(stdout):
        args.func(args)  # the `noise-shadow video` command
    summary = json.loads(stdout.getvalue().strip().splitlines()[-1])
    frames.finish(int(summary["frames"]))
    counts = None
    if job.kind == "cdnet" and (local / "groundtruth").is_dir():
        total, info = evaluate_folders(out, local)
        counts = dataclasses.asdict(total)
        summary["evaluation"] = {**info, "scores": total.scores()}
    summary.update(source=job.source, options=job.parameters)
    atomic_write_text(out / "scores.json", _json(summary))
    frames = int(summary["frames"])
    return {
        "status": "ok", "error": None, "input_frames": frames, "processed": frames,
        "reference_frames": int(summary["calibration_frames"]), "skipped": {},
        "process_s": float(summary["seconds"]), "wall_s": float(summary["seconds"]), "setup_s": 0.0,
        "counts": counts, "labels_sha256": _labels_digest_folder(out / "labels"), "out": str(out / "labels"),
    }


def run_job(job: FleetJob, out_dir: str) -> dict:
    """Replay one job into ``out_dir/<job name>/`` (on a worker). Never raises for the job's own failure: the
    result says ``status: failed`` with the error in one line (a worker that dies is the scheduler's business)."""
    started, cpu, faults = time.perf_counter(), time.thread_time(), _thread_minor_faults()
    _single_threaded()
    result: dict[str, Any] = {"name": job.name, "source": job.source, "kind": job.kind, "mode": job.mode,
                              "config_file": job.config_file, "host": socket.gethostname(), "pid": os.getpid()}
    try:
        with _staged(job.source) as local, _job_output(str(out_dir), job.name) as (out, publish):
            result.update(_replay(job, local, out, str(out_dir)) if job.kind == "bag"
                          else _scene(job, local, out, str(out_dir)))
            publish(result)
    except (Exception, SystemExit) as exc:  # the CLI's CommandError, BagError, a profile's ValueError, ...
        result.update(status="failed", error=_one_line(exc))
    result["task_s"] = time.perf_counter() - started
    result["task_cpu_s"] = time.thread_time() - cpu  # this thread's CPU time: the robust figure on a busy machine
    if faults is not None:  # this thread's minor page faults (memory the allocator had to map afresh)
        result["task_minor_faults"] = _thread_minor_faults() - faults
    return result


def _thread_minor_faults() -> int | None:
    """Minor page faults of the calling thread so far (Linux ``getrusage(RUSAGE_THREAD)``), or None elsewhere."""
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
    except (ImportError, AttributeError, OSError):
        return None


def _failed(job: FleetJob, error: str) -> dict:
    return {"name": job.name, "source": job.source, "kind": job.kind, "mode": job.mode,
            "config_file": job.config_file, "status": "failed", "error": error}


# ------------------------------------------------------------------------------------------ the client
def start_local_cluster(workers: int | None = None, *, dashboard: bool = True, dask_config: Mapping | None = None):
    """A ``LocalCluster`` on loopback only: ``workers`` processes (default: the CPU count) under nannies, one
    thread each, thread pools at one thread, :data:`DASK_CONFIG` (``dask_config`` overrides keys of it); Dask's
    dashboard on 127.0.0.1 (or none)."""
    import dask
    from distributed import LocalCluster

    workers = int(os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise FleetError(f"--workers must be >= 1, got {workers}")
    settings = {**DASK_CONFIG, **(dask_config or {}), "distributed.nanny.pre-spawn-environ": dict(WORKER_ENV)}
    with dask.config.set(settings), \
            _environ_kept():
        # without the dashboard the scheduler still serves its health/metrics routes: on a free loopback port
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address="127.0.0.1:8787" if dashboard else None,
                            scheduler_kwargs=None if dashboard else {"dashboard_address": "127.0.0.1:0"},
                            silence_logs=40)


def _saved_environ() -> dict:
    return {k: os.environ.get(k) for k in (*WORKER_ENV, "PYTHONHASHSEED")}


def _restore_environ(saved: Mapping) -> None:
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@contextlib.contextmanager
def _environ_kept():
    """Dask's nanny writes the workers' pre-spawn environment into this process's ``os.environ`` (before it
    spawns each worker, restarts included); put the caller's back afterwards so that later subprocesses of
    this process do not inherit it."""
    saved = _saved_environ()
    try:
        yield
    finally:
        _restore_environ(saved)


class _ProgressBar:
    """A one-line progress bar of frames on a terminal (stderr), redrawn in place: the share of the fleet done
    (each job counts by its frames done / its frames), frames done of those announced so far (``+`` while
    some jobs have not started), jobs done and failed, the fleet's frames/s and the time. Its
    :meth:`frames` takes the tasks' progress events (:class:`_FrameReporter`), calling it takes a job's result.
    Use it only on a terminal: the command gives none with ``--json`` or when stderr is not one."""

    def __init__(self, total: int, stream=None, width: int = 28, min_interval: float = 0.1):
        self.total, self.done, self.failed, self.width, self.min_interval = total, 0, 0, width, min_interval
        self.stream = stream or sys.stderr
        self.started: float | None = None  # the first job's start (the cluster's start-up is not in frames/s)
        self.jobs: dict[str, list] = {}  # name -> [done, total, finished]
        self._lock = threading.Lock()
        self._drawn = 0.0

    def frames(self, event: Mapping) -> None:
        with self._lock:
            self.started = self.started or time.perf_counter()
            state = self.jobs.setdefault(str(event.get("job")), [0, None, False])
            if not state[2]:
                state[0] = max(state[0], int(event.get("done") or 0))
                state[1] = event.get("total") if event.get("total") is not None else state[1]
            self._draw()

    def __call__(self, result: dict) -> None:
        with self._lock:
            self.started = self.started or time.perf_counter()
            self.done += 1
            self.failed += result.get("status") != "ok"
            state = self.jobs.setdefault(result["name"], [0, None, False])
            frames = result.get("input_frames")
            if frames is not None:
                state[0] = state[1] = int(frames)
            elif state[1] is None:  # failed before its frames were counted
                state[1] = state[0]
            state[2] = True
            self._draw(force=True)

    def fraction(self) -> float:
        share = 0.0
        for done, total, finished in self.jobs.values():
            share += 1.0 if finished else (min(1.0, done / total) if total else 0.0)
        return share / max(self.total, 1)

    def line(self) -> str:
        fraction = self.fraction()
        filled = round(self.width * fraction)
        frames = sum(s[0] for s in self.jobs.values())
        known = sum(s[1] or 0 for s in self.jobs.values())
        more = "+" if len(self.jobs) < self.total or any(s[1] is None for s in self.jobs.values()) else ""
        seconds = time.perf_counter() - (self.started or time.perf_counter())
        rate = frames / seconds if seconds > 0 else 0.0
        return (f"[{'#' * filled}{'-' * (self.width - filled)}] {100 * fraction:3.0f} %  {frames}/{known}{more} "
                f"frames, {self.done}/{self.total} jobs ({self.failed} failed), {rate:.1f} frames/s, "
                f"{seconds:.1f} s")

    def _draw(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._drawn < self.min_interval:
            return
        self._drawn = now
        end = "\n" if self.done == self.total else ""
        self.stream.write("\r\033[K" + self.line() + end)
        self.stream.flush()


def _input_size(source: str) -> int:
    """Bytes of a local bag or folder (0 for a URL or what cannot be read): the order jobs are started in."""
    if _is_url(source):
        return 0
    path = Path(source)
    try:
        if path.is_dir():
            return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        return path.stat().st_size
    except OSError:
        return 0


def run_fleet(jobs: Sequence[FleetJob], out_dir: str | os.PathLike, *, client=None, scheduler: str | None = None,
              workers: int | None = None, dashboard: bool = True, progress: Callable[[dict], None] | None = None,
              frame_progress: Callable[[dict], None] | None = None, log: Callable[[str], None] | None = None,
              task: Callable[[FleetJob, str], dict] = run_job) -> dict:
    """Run ``jobs`` on a Dask cluster and return the :func:`fleet_report` (not yet compared or written).

    ``client``: an existing ``distributed.Client`` (left open); else ``scheduler`` (an address such as
    ``tcp://10.0.0.5:8786``) is connected to, or a :func:`start_local_cluster` of ``workers`` is started, and
    closed at the end. ``progress`` is called with every job's result as it arrives, ``frame_progress`` (from
    the client's event loop thread) with the running jobs' ``{"job", "total", "done"}`` frame counts as the
    workers send them (:class:`_FrameReporter`), ``log`` with the dashboard line. ``task`` is what runs on the workers (:func:`run_job`).
    """
    from distributed import Client, as_completed
    from distributed.scheduler import KilledWorker

    jobs = list(jobs)
    out_dir = str(out_dir)
    local_out = _local_path(out_dir)
    if local_out is not None:
        local_out.mkdir(parents=True, exist_ok=True)
    cluster = None
    own = client is None
    started = time.perf_counter()
    environ = _saved_environ()
    if own:
        if scheduler:
            try:
                client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise FleetError(f"cannot reach the Dask scheduler at {scheduler}: {_one_line(exc)}") from None
            try:
                client.wait_for_workers(1, timeout=60)
            except TimeoutError:
                client.close()
                raise FleetError(f"the Dask scheduler at {scheduler} has no worker (start some with "
                                 f"'dask worker {scheduler} --nthreads 1')") from None
        else:
            cluster = start_local_cluster(workers, dashboard=dashboard)
            client = Client(cluster)
    try:
        info = client.scheduler_info()
        cluster_info = {"scheduler": client.scheduler.address, "workers": len(info.get("workers", {})),
                        "threads": sum(w.get("nthreads", 0) for w in info.get("workers", {}).values()),
                        "dashboard": client.dashboard_link if dashboard else None,
                        "local_cluster": cluster is not None}
        if log:
            log(f"Dask scheduler {cluster_info['scheduler']} with {cluster_info['workers']} worker(s); dashboard: "
                f"{cluster_info['dashboard'] or 'off'}")
        if frame_progress:
            client.subscribe_topic(progress_topic(out_dir), lambda event: frame_progress(event[1]))
        submitted = time.perf_counter()
        token = uuid.uuid4().hex[:8]
        # Larger inputs first (the longest jobs start early, the short ones fill the tail), and no more jobs
        # handed to the cluster than it has threads: a job waits on the scheduler, not in a worker's queue,
        # so a worker that dies loses only the job it was running (Dask's worker-saturation does not apply to
        # a few independent tasks).
        waiting = sorted(range(len(jobs)), key=lambda k: -_input_size(jobs[k].source))
        running = as_completed(loop=client.loop)
        futures: dict = {}
        threads = {"limit": 1, "asked": -math.inf}

        def submit_more() -> None:
            # the cluster's threads, asked of the scheduler at most once a second (a round trip of 1.5-3 ms
            # here, on the path from one job's end to the next one's start): workers that join or leave count
            # within a second (until then, after a worker died, one job may wait in another worker's queue)
            if time.monotonic() - threads["asked"] >= 1.0:
                threads.update(limit=max(1, sum(client.nthreads().values())), asked=time.monotonic())
            while waiting and running.count() < threads["limit"]:
                k = waiting.pop(0)
                future = client.submit(task, jobs[k], str(out_dir), key=f"fleet-replay-{token}-{k}", pure=False)
                futures[future] = jobs[k]
                running.add(future)

        submit_more()
        results: dict[str, dict] = {}
        for future in running:
            job = futures.pop(future)
            submit_more()  # the freed thread's next job first, then this one's result (a fetch from the worker)
            try:
                result = future.result()
            except KilledWorker as exc:
                result = _failed(job, f"KilledWorker: the workers running it died too often (Dask's "
                                      f"distributed.scheduler.allowed-failures) ({exc})")
            except Exception as exc:  # a task that raised (a custom task, or an unpicklable result)
                result = _failed(job, _one_line(exc))
            results[job.name] = result
            future.release()
            if progress:
                progress(result)
        wall = time.perf_counter() - submitted
    finally:
        if frame_progress:
            with contextlib.suppress(Exception):
                client.unsubscribe_topic(progress_topic(out_dir))
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
                _restore_environ(environ)  # a restarted worker wrote its environment again
    cluster_info["startup_s"] = submitted - started
    return fleet_report([results[j.name] for j in jobs], wall, cluster_info)


# ------------------------------------------------------------------------------------------ the report
def _scores(counts: Mapping | None) -> dict:
    """F-measure, shadow-as-change (true shadow pixels reported as scene change) and the thesis's object %."""
    if not counts:
        return {"f_measure": None, "shadow_as_change": None, "object": None, "scored_frames": 0}
    from noise_shadow_ros.core.evaluate import Confusion

    total = Confusion(**counts)
    sac = total.shadow_as_change / total.shadow_pixels if total.shadow_pixels else float("nan")
    return {"f_measure": total.f_measure, "shadow_as_change": sac, "object": total.object,
            "scored_frames": total.frames}


def _finite(value) -> float | None:
    return value if isinstance(value, (int, float)) and math.isfinite(value) else None


def fleet_report(results: Sequence[dict], wall_s: float, cluster: Mapping | None = None) -> dict:
    """Per-job rows and the overall row: frames, frames/s, F, shadow-as-change; counts summed over the jobs."""
    from noise_shadow_ros.core.evaluate import Confusion

    rows = []
    total, any_counts = Confusion(), False
    processed = frames = 0
    process_s = 0.0
    for r in results:
        row = dict(r)
        ok = r.get("status") in ("ok", "truncated")
        if ok:
            row["frames_per_second"] = r["processed"] / r["process_s"] if r.get("process_s") else None
            row.update(_scores(r.get("counts")))
            processed += r.get("processed", 0)
            frames += r.get("input_frames", 0)
            process_s += r.get("process_s", 0.0)
            if r.get("counts"):
                total = total + Confusion(**r["counts"])
                any_counts = True
        rows.append(row)
    overall = {
        "jobs": len(results), "ok": sum(r.get("status") == "ok" for r in results),
        "failed": sum(r.get("status") == "failed" for r in results),
        "truncated": sum(r.get("status") == "truncated" for r in results),
        "input_frames": frames, "processed": processed, "wall_s": wall_s,
        "frames_per_second": processed / wall_s if wall_s > 0 else None,  # the fleet's throughput
        "core_frames_per_second": processed / process_s if process_s > 0 else None,
        **_scores(dataclasses.asdict(total) if any_counts else None),
    }
    return {"format": REPORT_FORMAT, "created_unix": time.time(), "cluster": dict(cluster or {}),
            "jobs": rows, "overall": overall}


def compare_reports(current: dict, previous: dict, *, tolerance: float = 0.005) -> dict:
    """Per job (by name) and overall: the change of F and of shadow-as-change against ``previous``; a
    regression is F lower or shadow-as-change higher by more than ``tolerance`` (absolute, 0..1), or a job that
    was ok and now is not. Labels that differ bit-wise are listed (``labels_changed``) whether or not scores
    moved. Adds ``against`` to ``current`` and returns it."""
    if previous.get("format") != REPORT_FORMAT:
        raise FleetError(f"the previous report is not a fleet report (format {previous.get('format')!r})")
    before = {row["name"]: row for row in previous.get("jobs", [])}
    regressions, changed, rows = [], [], {}

    def delta(now: Mapping, then: Mapping) -> dict:
        out = {}
        for key in ("f_measure", "shadow_as_change", "frames_per_second"):
            a, b = _finite(now.get(key)), _finite(then.get(key))
            out[key] = None if a is None or b is None else a - b
        return out

    for row in current["jobs"]:
        then = before.get(row["name"])
        if then is None:
            continue
        d = delta(row, then)
        why = []
        if then.get("status") == "ok" and row.get("status") != "ok":
            why.append(f"{row.get('status')} (was ok)")
        if d["f_measure"] is not None and d["f_measure"] < -tolerance:
            why.append(f"F {d['f_measure']:+.4f}")
        if d["shadow_as_change"] is not None and d["shadow_as_change"] > tolerance:
            why.append(f"shadow-as-change {100 * d['shadow_as_change']:+.2f} pp")
        d["labels_changed"] = bool(row.get("labels_sha256") and then.get("labels_sha256")
                                   and row["labels_sha256"] != then["labels_sha256"])
        if d["labels_changed"]:
            changed.append(row["name"])
        if why:
            regressions.append({"name": row["name"], "why": why})
        d["regression"] = why
        rows[row["name"]] = d
    overall = delta(current["overall"], previous.get("overall", {}))
    current["against"] = {
        "previous_created_unix": previous.get("created_unix"), "tolerance": tolerance, "jobs": rows,
        "overall": overall, "regressions": regressions, "labels_changed": changed,
        "new_jobs": [r["name"] for r in current["jobs"] if r["name"] not in before],
        "missing_jobs": sorted(set(before) - {r["name"] for r in current["jobs"]}),
    }
    return current


def _fmt(value, kind: str) -> str:
    value = _finite(value)
    if value is None:
        return "n/a"
    if kind == "f":
        from noise_shadow_ros.cli import f_text

        return f_text(value)
    return {"pct": f"{100 * value:.2f} %", "fps": f"{value:.1f}"}[kind]


def format_report(report: dict) -> str:
    """The report as a plain-text table (one row per job, then overall; with ``against``, the changes)."""
    against = report.get("against") or {}
    rows = [("job", "status", "frames", "frames/s", "F", "shadow->change", "vs previous")]
    for r in report["jobs"]:
        d = against.get("jobs", {}).get(r["name"])
        if d is None:
            note = "new" if against else ""
        else:
            parts = [f"F {d['f_measure']:+.4f}" if d["f_measure"] is not None else "",
                     f"s->c {100 * d['shadow_as_change']:+.2f} pp" if d["shadow_as_change"] is not None else "",
                     "labels changed" if d["labels_changed"] else "labels same",
                     "REGRESSION" if d["regression"] else ""]
            note = ", ".join(p for p in parts if p)
        status = r.get("status", "?")
        rows.append((r["name"], status, str(r.get("input_frames", "-")) if status != "failed" else "-",
                     _fmt(r.get("frames_per_second"), "fps"), _fmt(r.get("f_measure"), "f"),
                     _fmt(r.get("shadow_as_change"), "pct"), note))
    o = report["overall"]
    d = against.get("overall")
    note = ""
    if d:
        note = ", ".join(p for p in [f"F {d['f_measure']:+.4f}" if d["f_measure"] is not None else "",
                                     f"s->c {100 * d['shadow_as_change']:+.2f} pp"
                                     if d["shadow_as_change"] is not None else ""] if p)
    rows.append(("overall", f"{o['ok']}/{o['jobs']} ok", str(o["input_frames"]), _fmt(o["frames_per_second"], "fps"),
                 _fmt(o["f_measure"], "f"), _fmt(o["shadow_as_change"], "pct"), note))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.insert(len(lines) - 1, "  ".join("-" * w for w in widths))
    lines.append(f"frames/s: a job's core rate; overall: processed frames / wall time of the fleet "
                 f"({o['wall_s']:.1f} s on {report['cluster'].get('workers', '?')} worker(s))")
    for r in report["jobs"]:
        if r.get("error"):
            lines.append(f"{r['status']}: {r['name']} ({r['source']}): {r['error']}")
    for reg in against.get("regressions", []):
        lines.append(f"regression: {reg['name']}: {', '.join(reg['why'])}")
    for name in against.get("missing_jobs", []):
        lines.append(f"missing: {name} was in the previous report")
    return "\n".join(lines)


def write_report(report: dict, path: str | os.PathLike) -> tuple[str, str]:
    """``path`` (JSON; a path or an fsspec URL) and the table beside it (``.txt``), each atomically where the
    filesystem allows (:func:`write_text`)."""
    path = str(path)
    table = (path[:-len(".json")] if path.endswith(".json") else path) + ".txt"
    write_text(path, _json(report))
    write_text(table, format_report(report) + "\n")
    return path, table


def load_report(path: str | os.PathLike) -> dict:
    """A report written by :func:`write_report` (a path or an fsspec URL)."""
    try:
        report = json.loads(read_text(path))
    except FileNotFoundError:
        raise FleetError(f"no such report: '{path}'") from None
    except ImportError as exc:
        raise FleetError(f"{path}: {_one_line(exc)}") from None
    except (OSError, ValueError) as exc:
        raise FleetError(f"{path}: not a readable JSON report ({_one_line(exc)})") from None
    if not isinstance(report, dict):
        raise FleetError(f"{path}: not a fleet report")
    return report
