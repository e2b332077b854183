"""Fleet replay (noise_shadow_ros.fleet, ``noise-shadow fleet-replay``) on a 2-worker LocalCluster: outputs equal
to serial ``replay_bag`` / ``noise-shadow video`` byte for byte, a failing bag reported while the others finish,
a worker killed mid-bag losing only that task (retried elsewhere), reports compared, manifests checked, and no
Dask process left behind."""
from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from test_sample_bags import make_bags

distributed = pytest.importorskip("distributed", reason="dask[distributed] is not installed (make venv installs it)")

from noise_shadow_ros import fleet  # noqa: E402
from noise_shadow_ros.replay import DetectionConfig, replay_bag  # noqa: E402

pytestmark = pytest.mark.timeout(300)
OUTPUT_TOPICS = ("labels", "change_mask", "shadow_mask", "shadow_free", "scores")


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Two tiny scene bags (different sizes: different content), one as a rosbag2-style folder, two params
    files (two methods), a corrupt bag and a bag without the image topic."""
    root = tmp_path_factory.mktemp("fleet_inputs")
    small = make_bags.make_scene_bag(root / "cam1" / "small.mcap", reference_frames=2, frames=3, size=(64, 48))
    wide = make_bags.make_scene_bag(root / "cam2" / "wide.mcap", reference_frames=2, frames=3, size=(80, 56))
    folder = root / "cam3" / "folder_bag"
    folder.mkdir(parents=True)
    shutil.copy(small, folder / "folder_bag_0.mcap")
    likelihood = _write(root / "likelihood.yaml", "/**/detection_node:\n  ros__parameters:\n"
                        "    profile: indoor_halogen\n    method: shadow_likelihood\n    reference_frames: 2\n")
    limited = _write(root / "limited.yaml", "/**/detection_node:\n  ros__parameters:\n"
                     "    profile: indoor_halogen\n    method: noise_limited\n    reference_frames: 2\n")
    corrupt = root / "broken" / "corrupt.mcap"
    corrupt.parent.mkdir()
    corrupt.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 64)
    return {"root": root, "small": small, "wide": wide, "folder": folder, "likelihood": likelihood,
            "limited": limited, "corrupt": corrupt}


def _children() -> set[int]:
    import psutil

    out = set()
    for p in psutil.Process().children(recursive=True):
        try:
            # multiprocessing's resource tracker (started with the first spawned process) lives as long as
            # this process, by design; it is not a Dask process
            if p.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(p.cmdline()):
                out.add(p.pid)
        except psutil.NoSuchProcess:
            pass
    return out


def _no_process_left(before: set[int], what: str) -> None:
    deadline = time.monotonic() + 30
    while _children() - before and time.monotonic() < deadline:
        time.sleep(0.1)  # worker processes exit asynchronously after close(); bounded
    assert not _children() - before, f"{what} left processes behind: {sorted(_children() - before)}"


@contextlib.contextmanager
def _cluster(workers: int, config: dict):
    """A LocalCluster of ``workers`` processes on loopback, no dashboard, with ``config`` for its scheduler, and
    its client. Afterwards none of the processes it started (nor their restarts) may be left."""
    import dask

    before, environ = _children(), dict(os.environ)
    with dask.config.set(config):
        cluster = fleet.start_local_cluster(workers, dashboard=False)
    c = distributed.Client(cluster, set_as_default=False)
    try:
        c.wait_for_workers(workers, timeout=120)
        yield c
    finally:
        c.close()
        cluster.close()
        _no_process_left(before, "the LocalCluster")
        os.environ.clear()
        os.environ.update(environ)  # a restarted worker's nanny wrote the workers' environment here


@pytest.fixture(scope="module")
def client():
    """The tests' LocalCluster: 2 worker processes."""
    with _cluster(2, {}) as c:
        yield c


def test_the_local_cluster_listens_on_loopback_only_one_thread_per_worker(client):
    import psutil

    pids = {os.getpid(), *client.run(os.getpid).values()}
    listening = [c.laddr for pid in pids for c in psutil.Process(pid).net_connections("inet")
                 if c.status == psutil.CONN_LISTEN]
    assert listening and all(addr.ip == "127.0.0.1" for addr in listening), listening
    assert set(client.nthreads().values()) == {1}
    env = client.run(lambda: {k: os.environ.get(k) for k in fleet.WORKER_ENV})
    assert all(e == fleet.WORKER_ENV for e in env.values())
    assert os.environ.get("MALLOC_MMAP_THRESHOLD_") is None  # the nanny's write into this process undone


def _malloc_arenas_after_allocating() -> int:
    """In the calling thread: allocate a frame-sized buffer, then count glibc malloc's arenas (``malloc_info``'s
    ``<heap nr=...>`` elements; every thread that allocates gets one of its own unless MALLOC_ARENA_MAX says)."""
    import ctypes
    import re
    import tempfile

    libc = ctypes.CDLL("libc.so.6")
    libc.fdopen.restype = ctypes.c_void_p
    libc.fdopen.argtypes = [ctypes.c_int, ctypes.c_char_p]
    libc.malloc_info.argtypes = [ctypes.c_int, ctypes.c_void_p]
    libc.fclose.argtypes = [ctypes.c_void_p]
    frame = np.ones((480, 640), np.float32)  # 1.2 MB: below the mmap threshold, from this thread's arena
    fd, path = tempfile.mkstemp(suffix=".xml")
    try:
        stream = libc.fdopen(os.dup(fd), b"w")
        assert libc.malloc_info(0, stream) == 0
        libc.fclose(stream)
        xml = Path(path).read_text()
    finally:
        os.close(fd)
        os.unlink(path)
    del frame
    return len(re.findall(r"<heap nr=", xml))


def test_a_task_allocates_from_the_one_malloc_arena_of_its_worker(client):
    """MALLOC_ARENA_MAX=1 reaches glibc in the workers: a task's thread (the worker's executor thread) allocates
    from the process's one arena, not from an arena of its own, whose heaps glibc unmaps whenever they empty."""
    arenas = client.gather([client.submit(_malloc_arenas_after_allocating, workers=[w], pure=False)
                            for w in client.nthreads()])
    assert arenas == [1, 1]
    # the count is real: a thread of this process (no MALLOC_ARENA_MAX) gets an arena of its own
    if os.environ.get("MALLOC_ARENA_MAX") is None:
        box = []
        worker = threading.Thread(target=lambda: box.append(_malloc_arenas_after_allocating()))
        worker.start()
        worker.join()
        assert box[0] >= 2


def _flat(document: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in document.items():
        if isinstance(value, dict) and key != "pre-spawn-environ":
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_the_shipped_dask_config_for_clusters_is_the_local_clusters(tmp_path):
    import yaml

    document = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / "dask_fleet.yaml").read_text())
    flat = _flat(document)
    spawn = flat.pop("distributed.nanny.pre-spawn-environ")
    assert {k: str(v) for k, v in spawn.items()} == fleet.WORKER_ENV
    assert flat == fleet.DASK_CONFIG


def test_the_workers_run_without_the_profiler_and_with_slow_monitors(client):
    """The settings reach the worker processes (the nanny hands its config on), so the task is not sampled."""
    import dask

    def settings(dask_worker):
        return {key: dask.config.get(key) for key in fleet.DASK_CONFIG}, dask_worker.periodic_callbacks.keys()

    for got, callbacks in client.run(settings).values():
        assert got == fleet.DASK_CONFIG
        assert "profile" not in callbacks and "profile-cycle" not in callbacks


def _topic_bytes(bag: Path, node: str = "/detection_node") -> dict[str, list]:
    """Every output message's content: images' header, geometry, encoding and pixel bytes; the scores' JSON.
    (Not the serialised bytes: rclpy leaves CDR padding bytes uninitialised, so even two serial runs differ
    there.)"""
    from noise_shadow_ros.ros.bag import BagReader

    out: dict[str, list] = {}
    with BagReader(bag) as reader:
        for name in OUTPUT_TOPICS:
            topic = f"{node}/{name}"
            out[name] = []
            for m in reader.messages([topic]) if topic in reader.topics else []:
                msg = m.message()
                if name == "scores":
                    out[name].append((m.log_time_ns, msg.data))
                else:
                    out[name].append((m.log_time_ns, msg.header.stamp.sec, msg.header.stamp.nanosec,
                                      msg.header.frame_id, msg.height, msg.width, msg.encoding, msg.step,
                                      bytes(msg.data)))
    return out


def _serial(bag: Path, params: Path, out: Path):
    return replay_bag(bag, DetectionConfig.from_file(params), out)


def test_fleet_equals_serial_replay_byte_for_byte_on_two_workers(inputs, client, tmp_path):
    manifest = _write(tmp_path / "fleet.yaml", f"""\
defaults:
  config: {inputs['likelihood']}
jobs:
  - bag: {inputs['root']}/cam*/*.mcap          # cam1__small, cam2__wide with the default params file
  - bag: {inputs['small']}
    name: small_limited
    config: {inputs['limited']}
  - bag: file://{inputs['folder']}             # a folder bag through fsspec (staged to a local copy)
    name: via_fsspec
""")
    jobs = fleet.load_manifest(manifest)
    assert [j.name for j in jobs] == ["cam1__small", "cam2__wide", "small_limited", "via_fsspec"]
    seen, events = [], []
    report = fleet.run_fleet(jobs, tmp_path / "out", client=client, progress=seen.append,
                             frame_progress=events.append)
    assert sorted(r["name"] for r in seen) == sorted(j.name for j in jobs)
    # every job's frames reached the client as they were replayed: the bag's count first, then its frames
    for job in jobs:
        mine = [e for e in events if e["job"] == job.name]
        assert mine and mine[0]["done"] == 0 and {e["total"] for e in mine} == {5}, mine
        assert [e["done"] for e in mine] == sorted(e["done"] for e in mine) and mine[-1]["done"] == 5
    rows = {r["name"]: r for r in report["jobs"]}
    assert all(r["status"] == "ok" for r in rows.values()), rows
    assert all(r["pid"] != os.getpid() for r in rows.values())  # ran on the workers

    expected = {"cam1__small": (inputs["small"], inputs["likelihood"]),
                "cam2__wide": (inputs["wide"], inputs["likelihood"]),
                "small_limited": (inputs["small"], inputs["limited"]),
                "via_fsspec": (inputs["folder"], inputs["likelihood"])}
    totals = None
    for name, (bag, params) in expected.items():
        serial = _serial(bag, params, tmp_path / f"serial_{name}.mcap")
        ours = _topic_bytes(tmp_path / "out" / name / "replay.mcap")
        theirs = _topic_bytes(tmp_path / f"serial_{name}.mcap")
        assert ours["labels"] and len(ours["labels"]) == serial.processed == 3
        assert ours == theirs, name  # labels, masks, shadow-free images and per-frame scores, byte for byte
        row = rows[name]
        assert row["counts"] == {k: getattr(serial.total, k) for k in row["counts"]}
        assert row["f_measure"] == pytest.approx(serial.total.f_measure)
        assert row["shadow_as_change"] == pytest.approx(serial.total.shadow_as_change / serial.total.shadow_pixels)
        assert (row["input_frames"], row["processed"]) == (len(serial.frames), serial.processed)
        # the digest taken as the labels were written is that of the labels in the bag, and of serial's
        assert row["labels_sha256"] == fleet._labels_digest_bag(tmp_path / f"serial_{name}.mcap",
                                                                "/detection_node/labels")
        assert 0 < row["task_cpu_s"] <= row["task_s"] + 0.05
        scores = json.loads((tmp_path / "out" / name / "scores.json").read_text())
        assert scores["scores"]["counts"] == row["counts"] and len(scores["per_frame"]) == len(serial.frames)
        totals = serial.total if totals is None else totals + serial.total
    # the same labels give the same digest; another method gives other labels
    assert rows["cam1__small"]["labels_sha256"] == rows["via_fsspec"]["labels_sha256"]
    assert rows["cam1__small"]["labels_sha256"] != rows["small_limited"]["labels_sha256"]
    overall = report["overall"]
    assert (overall["jobs"], overall["ok"], overall["processed"]) == (4, 4, 12)
    assert overall["f_measure"] == pytest.approx(totals.f_measure)
    assert not list((tmp_path / "out").rglob(".partial-*"))
    path, table = fleet.write_report(report, tmp_path / "out" / "report.json")
    assert json.loads(Path(path).read_text())["overall"]["processed"] == 12
    text = Path(table).read_text()
    assert "cam2__wide" in text and f"{totals.f_measure:.3f}" in text


def test_a_failing_bag_is_reported_and_the_others_finish(inputs, client, tmp_path):
    jobs = [fleet.make_job(str(inputs["corrupt"]), name="corrupt", config=inputs["likelihood"]),
            fleet.make_job(str(inputs["small"]), name="other_topic", config=inputs["likelihood"],
                           topic="/camera/absent"),
            fleet.make_job(str(inputs["small"]), name="good", config=inputs["likelihood"])]
    report = fleet.run_fleet(jobs, tmp_path / "out", client=client)
    rows = {r["name"]: r for r in report["jobs"]}
    assert rows["good"]["status"] == "ok" and rows["good"]["processed"] == 3
    assert rows["corrupt"]["status"] == "failed" and "BagError" in rows["corrupt"]["error"]
    assert str(inputs["corrupt"]) in rows["corrupt"]["error"]
    assert rows["other_topic"]["status"] == "failed" and "no topic /camera/absent" in rows["other_topic"]["error"]
    assert "\n" not in rows["corrupt"]["error"]
    assert (report["overall"]["ok"], report["overall"]["failed"]) == (1, 2)
    text = fleet.format_report(report)
    assert "failed: corrupt" in text and "1/3 ok" in text


def _die_mid_bag(job, out_dir):
    """Run the real task, but on the first attempt of a job named ``crash*`` (``crash_always``: every attempt)
    kill this worker process as soon as the output bag is being written (mid-bag)."""
    from pathlib import Path

    out = Path(out_dir) / job.name
    marker = Path(out_dir) / f"{job.name}.deaths"
    deaths = int(marker.read_text()) if marker.exists() else 0
    if job.name == "crash_always" or (job.name.startswith("crash") and deaths == 0):
        stale = set(out.glob(".partial-*"))  # left by an attempt that died

        def watch():
            while True:
                if set(out.glob(".partial-*")) - stale:  # this attempt is writing its output bag
                    marker.write_text(str(deaths + 1))
                    os._exit(1)
                time.sleep(0.001)

        threading.Thread(target=watch, daemon=True).start()
    return fleet.run_job(job, out_dir)


def test_a_worker_dying_mid_bag_loses_only_its_task_which_is_retried(inputs, tmp_path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test module
    _serial(inputs["small"], inputs["likelihood"], tmp_path / "serial.mcap")
    serial = _topic_bytes(tmp_path / "serial.mcap")
    # its own cluster: a task may be lost with its worker once (allowed-failures 1) before it is given up; three
    # workers for three deaths, so that the test never waits on a nanny restarting a worker on a loaded machine
    with _cluster(3, {"distributed.scheduler.allowed-failures": 1}) as client:
        jobs = [fleet.make_job(str(inputs["small"]), name=name, config=inputs["likelihood"])
                for name in ("crash_once", "steady", "steady_too")]
        report = fleet.run_fleet(jobs, tmp_path / "out", client=client, task=_die_mid_bag)
        rows = {r["name"]: r for r in report["jobs"]}
        assert (tmp_path / "out" / "crash_once.deaths").read_text() == "1"  # it did die once, mid-bag...
        assert rows["crash_once"]["status"] == "ok", rows["crash_once"]["error"]  # ...and was finished elsewhere
        assert _topic_bytes(tmp_path / "out" / "crash_once" / "replay.mcap") == serial
        assert not list((tmp_path / "out" / "crash_once").glob(".partial-*"))  # the dead attempt's file is gone
        for name in ("steady", "steady_too"):
            assert rows[name]["status"] == "ok", rows[name]["error"]
            assert _topic_bytes(tmp_path / "out" / name / "replay.mcap") == serial

        # a job that kills every worker it runs on is given up after allowed-failures and reported, not fatal
        jobs = [fleet.make_job(str(inputs["small"]), name=name, config=inputs["likelihood"])
                for name in ("crash_always", "steady")]
        report = fleet.run_fleet(jobs, tmp_path / "again", client=client, task=_die_mid_bag)
        rows = {r["name"]: r for r in report["jobs"]}
        assert (tmp_path / "again" / "crash_always.deaths").read_text() == "2"
        assert rows["crash_always"]["status"] == "failed" and "KilledWorker" in rows["crash_always"]["error"]
        assert not (tmp_path / "again" / "crash_always" / "replay.mcap").exists()
        assert rows["steady"]["status"] == "ok", rows["steady"]["error"]
        assert _topic_bytes(tmp_path / "again" / "steady" / "replay.mcap") == serial


def test_outputs_go_to_an_fsspec_url_atomically_and_equal_serial(inputs, tmp_path):
    """``--out memory://...``: every job's files uploaded under the URL (to a temporary name, then moved: no
    partial object is ever visible), the report beside them, and a previous report read back from the URL.
    fsspec's memory filesystem lives in one process, so this cluster's 2 workers are threads of this one."""
    import fsspec

    fs = fsspec.filesystem("memory")
    url = "memory://fleet_test_out/run1"
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
                                       scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})  # inproc:// comms
    moves = []
    original_mv = type(fs).mv

    def spy_mv(self, path1, path2, **kwargs):
        moves.append((path1, path2, self.exists(path2)))  # the final name does not exist before the move
        return original_mv(self, path1, path2, **kwargs)

    try:
        with distributed.Client(cluster, set_as_default=False) as c, \
                pytest.MonkeyPatch.context() as mp:
            mp.setattr(type(fs), "mv", spy_mv)
            folder = _cdnet_folder(tmp_path / "cdnet" / "sim")
            jobs = [fleet.make_job(str(inputs["small"]), name="small", config=inputs["likelihood"]),
                    fleet.make_job(str(inputs["corrupt"]), name="corrupt", config=inputs["likelihood"]),
                    fleet.make_job(str(folder), name="cdnet", scene={"calibration": 8})]
            report = fleet.run_fleet(jobs, url, client=c)
        rows = {r["name"]: r for r in report["jobs"]}
        assert rows["small"]["status"] == "ok" and rows["corrupt"]["status"] == "failed"
        assert rows["small"]["out"] == f"{url}/small/replay.mcap"
        assert sorted(fs.ls("/fleet_test_out/run1/small", detail=False)) == \
            ["/fleet_test_out/run1/small/replay.mcap", "/fleet_test_out/run1/small/scores.json"]
        assert not fs.exists("/fleet_test_out/run1/corrupt")  # a failed job uploads nothing
        small_moves = [(Path(a).name.startswith(".partial-"), Path(b).name, existed) for a, b, existed in moves
                       if "/small/" in b]
        assert small_moves == [(True, "replay.mcap", False), (True, "scores.json", False)]  # scores.json last
        # a CDnet folder's labels/ uploaded whole: the same PNGs the worker made (its digest), scored
        assert rows["cdnet"]["status"] == "ok" and rows["cdnet"]["out"] == f"{url}/cdnet/labels"
        fs.get("/fleet_test_out/run1/cdnet/labels/", str(tmp_path / "labels") + "/", recursive=True)
        assert len(list((tmp_path / "labels").glob("*.png"))) == 12
        assert fleet._labels_digest_folder(tmp_path / "labels") == rows["cdnet"]["labels_sha256"]
        assert rows["cdnet"]["counts"]["frames"] == 4 and fs.exists("/fleet_test_out/run1/cdnet/scores.json")
        local = tmp_path / "downloaded.mcap"
        fs.get("/fleet_test_out/run1/small/replay.mcap", str(local))
        _serial(inputs["small"], inputs["likelihood"], tmp_path / "serial.mcap")
        assert _topic_bytes(local) == _topic_bytes(tmp_path / "serial.mcap")
        scores = json.loads(fs.cat("/fleet_test_out/run1/small/scores.json"))
        assert scores["scores"]["counts"] == rows["small"]["counts"]

        path, table = fleet.write_report(report, f"{url}/report.json")
        assert (path, table) == (f"{url}/report.json", f"{url}/report.txt")
        assert fleet.load_report(path)["overall"]["ok"] == 2
        assert fs.cat("/fleet_test_out/run1/report.txt").decode().startswith("job")
        assert not [p for p in fs.find("/fleet_test_out") if ".partial-" in p]
        with pytest.raises(fleet.FleetError, match="no such report"):
            fleet.load_report("memory://fleet_test_out/absent.json")
    finally:
        cluster.close()
        fs.rm("/fleet_test_out", recursive=True)


def _cdnet_folder(root: Path, frames: int = 12) -> Path:
    from noise_shadow_ros.sim import shadows_scene
    from noise_shadow_ros.sim.writer import write_scene

    scene = shadows_scene("i400_ccd", "indoor", frames=frames, size=(96, 72), seed=5)
    write_scene(scene, root)
    (root / "temporalROI.txt").write_text(f"9 {frames}\n")
    return root


def test_scene_mode_on_a_cdnet_folder_equals_the_video_command(tmp_path, client, capsys):
    from noise_shadow_ros.cli import main
    from noise_shadow_ros.core.evaluate import evaluate_folders

    folder = _cdnet_folder(tmp_path / "cdnet" / "sim_highway")
    job = fleet.make_job(str(folder), name="sim_highway", scene={"calibration": 8, "confidence": 2.5})
    assert job.kind == "cdnet" and job.mode == "scene"
    report = fleet.run_fleet([job], tmp_path / "out", client=client)
    row = report["jobs"][0]
    assert row["status"] == "ok" and row["input_frames"] == 12 and row["reference_frames"] == 8
    assert main(["video", str(folder), "--out", str(tmp_path / "serial"), "--calibration", "8",
                 "--confidence", "2.5"]) == 0
    capsys.readouterr()
    ours = sorted((tmp_path / "out" / "sim_highway" / "labels").glob("*.png"))
    theirs = sorted((tmp_path / "serial" / "labels").glob("*.png"))
    assert [p.name for p in ours] == [p.name for p in theirs] and len(ours) == 12
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(ours, theirs))
    total, info = evaluate_folders(tmp_path / "serial", folder)
    assert info["frames_scored"] == 4  # the temporal ROI 9..12
    assert row["counts"]["frames"] == 4 and row["f_measure"] == pytest.approx(total.f_measure)


def test_scene_mode_on_a_bag_is_the_nodes_scene_calibration_scored_and_equal_to_serial(tmp_path, client):
    """A bag in scene mode (``scene:`` options, or a params file with ``calibration_source: scene``) is replayed
    with the node's scene calibration and scored against the bag's truth topic, equal to serial replay."""
    bag = make_bags.make_scene_bag(tmp_path / "scene.mcap", reference_frames=4, frames=8, size=(96, 72))
    params = _write(tmp_path / "scene.yaml", "/**/detection_node:\n  ros__parameters:\n"
                    "    calibration_source: scene\n    warmup_frames: 8\n    confidence: 2.5\n")
    manifest = _write(tmp_path / "fleet.yaml", f"""\
jobs:
  - bag: {bag}
    name: by_options
    scene: {{calibration: 8, confidence: 2.5}}
  - bag: {bag}
    name: by_params
    config: {params}
""")
    jobs = fleet.load_manifest(manifest)
    assert [j.mode for j in jobs] == ["scene", "replay"]
    assert jobs[0].parameters == {"calibration_source": "scene", "warmup_frames": 8, "confidence": 2.5}
    report = fleet.run_fleet(jobs, tmp_path / "out", client=client)
    serial = _serial(bag, params, tmp_path / "serial.mcap")
    assert serial.processed == 4 and serial.reference_frames == 8 and serial.total.frames == 4
    theirs = _topic_bytes(tmp_path / "serial.mcap")
    for row in report["jobs"]:
        assert row["status"] == "ok", row["error"]
        assert (row["processed"], row["reference_frames"]) == (4, 8)
        assert _topic_bytes(tmp_path / "out" / row["name"] / "replay.mcap") == theirs, row["name"]
        assert row["counts"] == {k: getattr(serial.total, k) for k in row["counts"]}
        assert row["f_measure"] == pytest.approx(serial.total.f_measure)
        assert row["shadow_as_change"] == pytest.approx(serial.total.shadow_as_change / serial.total.shadow_pixels)
    assert report["overall"]["scored_frames"] == 8


# ------------------------------------------------------------------------------------------ no cluster
def _row(name, f, sac, sha="a", status="ok"):
    return {"name": name, "status": status, "f_measure": f, "shadow_as_change": sac, "frames_per_second": 10.0,
            "labels_sha256": sha, "input_frames": 5, "source": name, "error": None if status == "ok" else "boom"}


def _report(rows, f=0.8, sac=0.1):
    return {"format": fleet.REPORT_FORMAT, "created_unix": 0.0, "cluster": {"workers": 2}, "jobs": rows,
            "overall": {"jobs": len(rows), "ok": sum(r["status"] == "ok" for r in rows), "input_frames": 5,
                        "wall_s": 1.0, "frames_per_second": 5.0, "f_measure": f, "shadow_as_change": sac}}


def test_compare_reports_finds_regressions_and_changed_labels():
    previous = _report([_row("same", 0.80, 0.10), _row("worse_f", 0.80, 0.10), _row("more_shadow", 0.8, 0.10),
                        _row("now_failed", 0.8, 0.1), _row("gone", 0.8, 0.1), _row("tiny", 0.8, 0.1)])
    current = _report([_row("same", 0.80, 0.10), _row("worse_f", 0.78, 0.10, sha="b"),
                       _row("more_shadow", 0.80, 0.12, sha="c"), _row("now_failed", None, None, status="failed"),
                       _row("tiny", 0.797, 0.104, sha="d"), _row("new", 0.9, 0.0)], f=0.79, sac=0.11)
    against = fleet.compare_reports(current, previous, tolerance=0.005)["against"]
    assert {r["name"] for r in against["regressions"]} == {"worse_f", "more_shadow", "now_failed"}
    assert against["jobs"]["worse_f"]["f_measure"] == pytest.approx(-0.02)
    assert against["jobs"]["more_shadow"]["shadow_as_change"] == pytest.approx(0.02)
    assert against["labels_changed"] == ["worse_f", "more_shadow", "tiny"]  # within tolerance, but not the same
    assert against["new_jobs"] == ["new"] and against["missing_jobs"] == ["gone"]
    assert against["overall"]["f_measure"] == pytest.approx(-0.01)
    text = fleet.format_report(current)
    assert "regression: worse_f: F -0.0200" in text and "regression: more_shadow: shadow-as-change +2.00 pp" in text
    assert "missing: gone" in text
    with pytest.raises(fleet.FleetError, match="not a fleet report"):
        fleet.compare_reports(current, {"format": "something else"})


def test_put_file_uploads_to_the_final_key_on_an_object_store_and_renames_elsewhere(tmp_path):
    """An object store (here a memory filesystem registered as ``s3``, no network) gets one upload to the final
    key (a PUT is atomic per object); a local path gets a temporary name and a rename, a URL of another
    filesystem a temporary name and a move. Nothing partial is left."""
    import fsspec
    from fsspec.implementations.memory import MemoryFileSystem

    class FakeS3(MemoryFileSystem):
        protocol = ("s3",)
        store, pseudo_dirs = {}, [""]  # its own objects, not memory://'s

    calls = []

    class Spy(FakeS3):
        def put_file(self, lpath, rpath, **kwargs):
            calls.append(("put", rpath))
            return super().put_file(lpath, rpath, **kwargs)

        def mv(self, path1, path2, **kwargs):
            calls.append(("mv", path2))
            return super().mv(path1, path2, **kwargs)

    source = tmp_path / "source.bin"
    source.write_bytes(b"\x00\x01" * 50_000)
    real = fsspec.core.url_to_fs
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fsspec.core, "url_to_fs", lambda url, **kw: (Spy(), url.split("://", 1)[1])
                   if url.startswith("s3://") else real(url, **kw))
        fleet._put_file(source, "s3://bucket/run/job/replay.mcap")
    assert calls == [("put", "bucket/run/job/replay.mcap")]  # no temporary object, no copy
    assert Spy().cat("bucket/run/job/replay.mcap") == source.read_bytes()
    fleet._put_file(source, str(tmp_path / "local" / "a.bin"))
    fleet._put_file(source, f"file://{tmp_path}/local/b.bin")
    assert sorted(p.name for p in (tmp_path / "local").iterdir()) == ["a.bin", "b.bin"]
    assert (tmp_path / "local" / "b.bin").read_bytes() == source.read_bytes()


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_the_progress_bar_counts_frames_of_running_jobs_and_finished_jobs():
    stream = _Terminal()
    bar = fleet._ProgressBar(4, stream=stream, width=20, min_interval=0.0)
    bar.frames({"job": "a", "total": 100, "done": 0})
    bar.frames({"job": "a", "total": 100, "done": 50})
    bar.frames({"job": "b", "total": None, "done": 7})  # a CDnet folder of unknown length: no share yet
    assert bar.fraction() == pytest.approx(0.5 / 4)
    assert "[##------------------]  12 %  57/100+ frames, 0/4 jobs (0 failed)" in bar.line()
    bar({"name": "a", "status": "ok", "input_frames": 100})
    bar.frames({"job": "a", "total": 100, "done": 60})  # late event of a finished job: ignored
    bar({"name": "c", "status": "failed"})
    assert bar.fraction() == pytest.approx(2 / 4)
    assert "107/100+ frames, 2/4 jobs (1 failed)" in bar.line()
    bar({"name": "b", "status": "ok", "input_frames": 9})
    bar({"name": "d", "status": "ok", "input_frames": 1})
    assert bar.line().startswith("[####################] 100 %  110/110 frames, 4/4 jobs (1 failed)")
    text = stream.getvalue()
    assert text.count("\r\033[K") == 8 and text.endswith("\n") and text.count("\n") == 1  # one line, redrawn


@pytest.mark.parametrize("body, match", [
    ("jobs: []\n", "'jobs' must be a non-empty list"),
    ("jobs:\n  - bag: {small}\n    config: {likelihood}\n    colour: red\n", r"unknown key\(s\) \['colour'\]"),
    ("jobs:\n  - bag: {small}\n    cdnet: {small}\n    config: {likelihood}\n", "give 'bag' or 'cdnet'"),
    ("jobs:\n  - bag: {small}\n", "give a params file"),
    ("jobs:\n  - bag: {root}/nothing*.mcap\n    scene: true\n", "matches no bag"),
    ("jobs:\n  - bag: {root}/absent.mcap\n    scene: true\n", "no such bag or folder"),
    ("jobs:\n  - cdnet: {cdnet}\n    config: {likelihood}\n", "scene mode"),
    ("jobs:\n  - bag: {small}\n    scene: {{gain: 2}}\n", "unknown scene option 'gain'"),
    ("jobs:\n  - bag: {small}\n    scene: {{method: magic}}\n", "invalid choice"),
    ("jobs:\n  - bag: {small}\n    scene: {{method: detector}}\n", "'method' is for CDnet folders"),
    ("jobs:\n  - bag: {small}\n    scene: {{calibration: 4}}\n", "warmup_frames"),
    ("jobs:\n  - bag: {small}\n    config: {root}/absent.yaml\n", "does not exist"),
    ("jobs:\n  - bag: {small}\n    config: {likelihood}\n  - bag: {small}\n    config: {limited}\n",
     "two jobs are named 'small'"),
    ("jobs: [\n", "not valid YAML"),
])
def test_bad_manifests_are_named(inputs, tmp_path, body, match):
    (tmp_path / "cdnet" / "input").mkdir(parents=True)  # a CDnet-layout folder
    names = {**{k: str(v) for k, v in inputs.items()}, "cdnet": str(tmp_path / "cdnet")}
    manifest = _write(tmp_path / "m.yaml", body.format(**names))
    with pytest.raises(fleet.FleetError, match=match):
        fleet.load_manifest(manifest)


def test_cli_runs_its_own_local_cluster_compares_and_leaves_no_process(inputs, tmp_path, capsys):
    from noise_shadow_ros.cli import main

    before = _children()
    previous = _report([_row("cam1__small", 0.999, 0.0), _row("cam2__wide", 0.0, 1.0)])
    (tmp_path / "previous.json").write_text(json.dumps(previous))
    code = main(["fleet-replay", f"{inputs['root']}/cam*/*.mcap", "--config", str(inputs["likelihood"]),
                 "--out", str(tmp_path / "out"), "--workers", "2", "--no-dashboard",
                 "--against", str(tmp_path / "previous.json")])
    captured = capsys.readouterr()
    assert code == 1  # cam1__small regressed against the (made-up) previous F of 0.999
    assert "regression: cam1__small" in captured.out and "cam2__wide" in captured.out
    assert "regression: cam2__wide" not in captured.out
    assert "with 2 worker(s); dashboard: off" in captured.err
    assert "frames/s" not in captured.err  # no progress bar: stderr is not a terminal
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["overall"]["ok"] == 2 and report["cluster"]["workers"] == 2
    assert (tmp_path / "out" / "report.txt").read_text().startswith("job")
    _no_process_left(before, "the CLI's LocalCluster")
    # user errors: exit 2, one line, nothing run
    assert main(["fleet-replay", "--out", str(tmp_path / "x"), "--scene"]) == 2
    assert main(["fleet-replay", str(inputs["small"]), "--out", str(tmp_path / "x")]) == 2
    assert main(["fleet-replay", "--manifest", str(tmp_path / "absent.yaml"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "give --config" in err and "manifest file does not exist" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
