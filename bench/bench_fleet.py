"""Fleet replay on Dask: 8 simulated bags, serial vs a LocalCluster of 1 and 2 workers; speed-up, CPU time per
frame in a worker and in-process, scheduling overhead per task, and the machines one camera-day needs to be
replayed in an hour.

    python bench/bench_fleet.py [--bags 8] [--size 640x480] [--frames 12] [--repeats 3] [--dask-defaults] [--json]

Rule, fixed before measuring: the product's defaults (``config/detection.yaml``: the ``indoor_halogen`` parameter
set and its method; :data:`noise_shadow_ros.fleet.DASK_CONFIG` for the cluster), no setting chosen from these
figures (nothing is tuned, so no data is held out). The bags are ``scripts/make_bags.py``'s scene bag (10 empty
frames for the reference, then ``--frames`` frames with moving objects and shadows, CDnet ground truth) at
``--size``: all ``--bags`` alike, so every task is the same work and the speed-up is not confounded by uneven bags.

**The same work in every way.** Each way runs the same jobs through the same function, the fleet's task
:func:`noise_shadow_ros.fleet.run_job` (``replay_bag`` into ``replay.mcap`` under a temporary name and renamed,
the labels' SHA-256 taken as they are written, ``scores.json`` written atomically with fsync, OpenCV at one
thread):

``serial``
    ``run_job`` for each job in this process, one after another (warm: a job ran before the timing), with a
    worker's environment (the bench starts itself again with :data:`noise_shadow_ros.fleet.WORKER_ENV`: glibc
    malloc's thresholds, one thread per pool). Its time has no Dask in it: no pickling, no scheduler, no
    result's way back;
``1 worker`` / ``2 workers``
    :func:`noise_shadow_ros.fleet.run_fleet` on a ``LocalCluster`` (processes, one thread each, 127.0.0.1, no
    dashboard) started for this run and warmed up (every worker ran a job in the thread its tasks run in), so
    the figures are the steady state of a running cluster; its start-up is reported apart. Only one cluster
    exists at a time (none idles beside the one measured). The client's process also holds the scheduler and
    the nannies ("client CPU");
``2 plain processes`` (the machine's ceiling, not a product way)
    the jobs split over two spawned Python processes of this bench (``concurrent.futures``, every process warmed
    up with a job first), no Dask at all: what two cores of this machine give for two copies of the same work. Its
    speed-up over serial is the most any 2-worker fleet can reach here; on this VM both cores busy cost each
    frame more CPU than one alone (shared caches, memory, the host), which is why it is measured and not assumed;
``1 worker, Dask defaults`` (``--dask-defaults``)
    as ``1 worker`` but with Dask's own profiler and monitor settings in place of ``DASK_CONFIG``'s.

The ways run ``--repeats`` times, interleaved (rotated order) so that other load on the machine hits all alike;
medians are reported. Wall-clock ratios need a quiet machine; the robust figures on a shared one are CPU times
per input frame: ``task CPU`` (the task thread's own ``time.thread_time()``, measured inside ``run_job``) and
``process CPU`` (serial: this process's ``time.process_time()``; fleets: the worker processes' CPU time by
``psutil``, every thread of them), which differ only by what Dask's threads in the worker take; and the task
thread's minor page faults per frame (``getrusage(RUSAGE_THREAD)``: memory the allocator mapped afresh).

Scheduling overhead per task: on 1 worker, (the fleet's wall time - the sum of the tasks' own run times measured
inside the worker) / bags, i.e. the time per bag the worker was not replaying (pickling the job, the scheduler,
the result's way back; the median over the repeats); and the wall time per no-op task through the same
submission path (``run_fleet`` with a task that does nothing), 64 of them on 2 workers. Also printed: the CPU
time per frame the task spent before this version on reading its output bag again for the labels' digest.

Projection: one camera-day = 30 Hz x 86 400 s = 2 592 000 frames; machines like this one needed to replay it in
one hour = that / (3600 x the 2-worker fleet's input frames per second). One task per bag, so the day must be
recorded as at least that many bags x workers (``ros2 bag record --max-bag-duration``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

CAMERA_DAY_FRAMES = 30 * 86_400


def _make_bags():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_bags", ROOT / "scripts" / "make_bags.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _noop(job, out_dir) -> dict:
    return {"name": job.name, "source": job.source, "status": "ok", "input_frames": 0, "processed": 0,
            "process_s": 0.0}


def _serial(jobs, out: Path) -> dict:
    """The fleet's task (:func:`noise_shadow_ros.fleet.run_job`) for every job, one after another, here."""
    from noise_shadow_ros import fleet

    t0 = time.perf_counter()
    rows = [fleet.run_job(job, str(out)) for job in jobs]
    bad = [r["name"] for r in rows if r["status"] != "ok"]
    if bad:
        raise RuntimeError(f"serial: jobs failed: {bad}")
    return {"wall": time.perf_counter() - t0, "rows": rows}


#: Dask's own defaults for the keys :data:`noise_shadow_ros.fleet.DASK_CONFIG` changes (``--dask-defaults``).
DASK_DEFAULTS = {"distributed.worker.profile.enabled": True, "distributed.admin.system-monitor.interval": "500ms",
                 "distributed.admin.tick.interval": "20ms", "distributed.worker.memory.monitor-interval": "100ms"}


def _cpu(pids) -> float:
    """CPU seconds (user + system) of the processes ``pids`` so far."""
    import psutil

    total = 0.0
    for pid in pids:
        times = psutil.Process(pid).cpu_times()
        total += times.user + times.system
    return total


def _plain_once(jobs, out: Path, processes: int, warm_out: Path) -> dict:
    """The jobs on ``processes`` plain spawned processes (no Dask): the machine's own ceiling for the speed-up."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from noise_shadow_ros import fleet

    with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")) as pool:
        warmed: set[int] = set()
        for attempt in range(5):  # until every process has run a job (one process may take both of a round)
            warmed |= {r["pid"] for r in pool.map(fleet.run_job, [jobs[0]] * processes,
                                                    [str(warm_out / f"p{attempt}_{k}") for k in range(processes)])}
            if len(pool._processes) == processes and warmed >= set(pool._processes):  # noqa: SLF001
                break
        pids = list(pool._processes)  # noqa: SLF001 (the pool's own processes, for their CPU time)
        cpu0 = _cpu(pids)
        t0 = time.perf_counter()
        rows = list(pool.map(fleet.run_job, jobs, [str(out)] * len(jobs)))
        wall = time.perf_counter() - t0
        used = _cpu(pids) - cpu0
    bad = [r["name"] for r in rows if r["status"] != "ok"]
    if bad:
        raise RuntimeError(f"2 plain processes: jobs failed: {bad}")
    return {"wall": wall, "rows": rows, "used": used}


def _fleet_once(jobs, out: Path, workers: int, dask_config, warm_out: Path) -> dict:
    """Start a LocalCluster of ``workers``, warm every worker with one job, then time one fleet run; close it.
    One cluster at a time, so that no idle scheduler, nanny or worker of another one takes CPU meanwhile."""
    import distributed

    from noise_shadow_ros import fleet

    t0 = time.perf_counter()
    cluster = fleet.start_local_cluster(workers, dashboard=False, dask_config=dask_config)
    client = distributed.Client(cluster, set_as_default=False)
    try:
        client.wait_for_workers(workers, timeout=300)
        startup = time.perf_counter() - t0
        # imports, numba kernels, profiles: once per process, and in the thread that runs the tasks (the worker's
        # executor thread, not client.run's event-loop thread: a thread's first bag costs more, its malloc arena
        # and OpenCV's buffers are its own)
        warm = [client.submit(fleet.run_job, jobs[0], str(warm_out / f"w{k}"), workers=[address], pure=False)
                for k, address in enumerate(client.nthreads())]
        bad = [r["name"] for r in client.gather(warm) if r["status"] != "ok"]
        if bad:
            raise RuntimeError(f"warm-up: jobs failed: {bad}")
        del warm
        pids = list(client.run(os.getpid).values())
        cpu0, workers0 = time.process_time(), _cpu(pids)
        t0 = time.perf_counter()
        report = fleet.run_fleet(jobs, out, client=client)
        wall = time.perf_counter() - t0
        return {"wall": wall, "report": report, "startup": startup, "pids": pids,
                "client_cpu": time.process_time() - cpu0, "workers_cpu": _cpu(pids) - workers0}
    finally:
        client.close()
        cluster.close()


def run(n_bags: int, size, frames: int, repeats: int, dask_defaults: bool = False) -> dict:
    import cloudpickle

    from noise_shadow_ros import fleet
    from noise_shadow_ros.sim.flat import parse_size

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    make_bags = _make_bags()
    w, h = parse_size(size)
    params = str(ROOT / "config" / "detection.yaml")
    result: dict = {"bags": n_bags, "size": f"{w}x{h}", "frames_per_bag": None, "repeats": repeats,
                    "cpu_count": os.cpu_count(), "load_average_start": os.getloadavg()}
    ways = {"serial": None, "1 worker": (1, None), "2 workers": (2, None), "2 plain processes": "plain"}
    if dask_defaults:
        ways["1 worker, Dask defaults"] = (1, DASK_DEFAULTS)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        one = make_bags.make_scene_bag(tmp / "bag_0.mcap", frames=frames, size=(w, h))
        bags = [str(one)]
        for k in range(1, n_bags):  # the same bag under other names (same work per task)
            copy = tmp / f"bag_{k}.mcap"
            copy.write_bytes(one.read_bytes())
            bags.append(str(copy))
        jobs = fleet.jobs_from_inputs(bags, config=params)
        fleet.run_job(jobs[0], str(tmp / "warm"))  # imports, numba kernels loaded, OpenCV at 1 thread as in a task
        walls: dict[str, list[float]] = {k: [] for k in ways}
        throughput: dict[str, list[float]] = {k: [] for k in ways}
        task_cpu: dict[str, list[float]] = {k: [] for k in ways}   # ms of the task thread's CPU per frame
        task_wall: dict[str, list[float]] = {k: [] for k in ways}  # ms of the task's wall time per frame
        process_cpu: dict[str, list[float]] = {k: [] for k in ways}  # ms per frame: this process / the workers
        faults: dict[str, list[float]] = {k: [] for k in ways}  # the task thread's minor page faults per frame
        fleets = [k for k in ways if isinstance(ways[k], tuple)]
        client_cpu: dict[str, list[float]] = {k: [] for k in fleets}  # ms per bag, this process
        startup: dict[str, list[float]] = {k: [] for k in fleets}
        order = list(ways)
        idle: list[float] = []
        for r in range(repeats):
            for way in order[r % len(order):] + order[:r % len(order)]:
                out = tmp / f"out_{r}_{way.replace(' ', '_').replace(',', '')}"
                out.mkdir()
                if way == "serial":
                    cpu0 = time.process_time()
                    run_ = _serial(jobs, out)
                    wall, rows, used = run_["wall"], run_["rows"], time.process_time() - cpu0
                elif ways[way] == "plain":
                    run_ = _plain_once(jobs, out, 2, tmp / f"warm_{r}_plain")
                    wall, rows, used = run_["wall"], run_["rows"], run_["used"]
                else:
                    n, config = ways[way]
                    run_ = _fleet_once(jobs, out, n, config, tmp / f"warm_{r}_{way.replace(' ', '_')}")
                    wall, rows, used = run_["wall"], run_["report"]["jobs"], run_["workers_cpu"]
                    client_cpu[way].append(1e3 * run_["client_cpu"] / n_bags)
                    startup[way].append(run_["startup"])
                    bad = [j["name"] for j in rows if j["status"] != "ok"]
                    if bad:
                        raise RuntimeError(f"{way}: jobs failed: {bad}")
                    if way == "1 worker":
                        busy = sum(j["task_s"] for j in rows)
                        idle.append(1e3 * (run_["report"]["overall"]["wall_s"] - busy) / n_bags)
                n_frames = sum(j["input_frames"] for j in rows)
                result["frames_per_bag"] = n_frames // n_bags
                walls[way].append(wall)
                throughput[way].append(n_frames / wall)
                task_cpu[way].append(1e3 * sum(j["task_cpu_s"] for j in rows) / n_frames)
                task_wall[way].append(1e3 * sum(j["task_s"] for j in rows) / n_frames)
                process_cpu[way].append(1e3 * used / n_frames)
                if all("task_minor_faults" in j for j in rows):
                    faults[way].append(sum(j["task_minor_faults"] for j in rows) / n_frames)
        # what the task did before: read its output bag again for the labels' digest (now taken as it writes)
        last = tmp / f"out_{repeats - 1}_serial" / jobs[0].name / "replay.mcap"
        cpu0 = time.thread_time()
        fleet._labels_digest_bag(last, "/detection_node/labels")
        result["digest_by_reading_again_ms_per_frame"] = 1e3 * (time.thread_time() - cpu0) / result["frames_per_bag"]
        import distributed

        with distributed.Client(fleet.start_local_cluster(2, dashboard=False), set_as_default=False) as client:
            client.wait_for_workers(2, timeout=300)
            t0 = time.perf_counter()
            noop_jobs = [fleet.FleetJob(f"noop_{k}", "-", "bag", "replay") for k in range(64)]
            fleet.run_fleet(noop_jobs, tmp / "noop", client=client, task=_noop)
            result["noop_task_ms_2_workers"] = 1e3 * (time.perf_counter() - t0) / len(noop_jobs)
            client.cluster.close()
    med = statistics.median
    medians = {way: med(v) for way, v in walls.items()}
    result["ways"] = list(ways)
    result["wall_s"] = walls
    result["median_wall_s"] = medians
    result["median_input_fps"] = {way: med(v) for way, v in throughput.items()}
    result["task_cpu_ms_per_frame"] = {way: med(v) for way, v in task_cpu.items()}
    result["task_cpu_ms_per_frame_runs"] = task_cpu
    result["task_wall_ms_per_frame"] = {way: med(v) for way, v in task_wall.items()}
    result["process_cpu_ms_per_frame"] = {way: med(v) for way, v in process_cpu.items()}
    result["task_minor_faults_per_frame"] = {way: med(v) if v else None for way, v in faults.items()}
    result["client_process_cpu_ms_per_bag"] = {way: med(v) for way, v in client_cpu.items()}
    result["startup_s"] = {way: med(v) for way, v in startup.items()}
    result["speedup_1_worker"] = medians["serial"] / medians["1 worker"]
    result["speedup_2_workers"] = medians["serial"] / medians["2 workers"]
    result["speedup_2_vs_1_worker"] = medians["1 worker"] / medians["2 workers"]
    result["speedup_2_plain_processes"] = medians["serial"] / medians["2 plain processes"]
    result["speedup_2_workers_per_repeat"] = [s_ / w_ for s_, w_ in zip(walls["serial"], walls["2 workers"])]
    result["speedup_2_plain_per_repeat"] = [s_ / w_ for s_, w_ in zip(walls["serial"], walls["2 plain processes"])]
    result["overhead_ms_per_task"] = med(idle)
    result["overhead_ms_per_task_runs"] = idle
    result["wall_difference_ms_per_bag_1_worker_vs_serial"] = 1e3 * (medians["1 worker"] - medians["serial"]) / n_bags
    result["serial_ms_per_input_frame"] = 1e3 * medians["serial"] / (result["frames_per_bag"] * n_bags)
    fps = result["median_input_fps"]["2 workers"]
    result["camera_day_frames"] = CAMERA_DAY_FRAMES
    result["machines_for_camera_day_in_1h"] = math.ceil(CAMERA_DAY_FRAMES / (3600 * fps))
    result["load_average_end"] = os.getloadavg()
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bags", type=int, default=8, help="simulated bags (default %(default)s)")
    parser.add_argument("--size", default="640x480", help="image size WxH (default %(default)s)")
    parser.add_argument("--frames", type=int, default=12, help="scene frames per bag after the 10 reference frames")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats; medians reported")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    parser.add_argument("--dask-defaults", action="store_true",
                        help="also a 1-worker cluster with Dask's default profiler and monitors (the fix's effect)")
    args = parser.parse_args(argv)
    from noise_shadow_ros.fleet import WORKER_ENV

    if argv is None and any(os.environ.get(k) != v for k, v in WORKER_ENV.items()):
        # the same process environment as a worker's (glibc malloc's thresholds, one thread per pool): glibc
        # reads it at start-up only, so start again with it
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **WORKER_ENV})
    r = run(args.bags, args.size, args.frames, args.repeats, args.dask_defaults)
    print(f"{r['bags']} bags of {r['frames_per_bag']} frames at {r['size']} (10 into the reference), "
          f"{r['repeats']} interleaved repeats on {r['cpu_count']} CPUs, load average "
          f"{r['load_average_start'][0]:.1f} -> {r['load_average_end'][0]:.1f}")
    print(f"{'way':24s} {'median wall s':>13s} {'frames/s':>9s} {'speed-up':>9s} {'task CPU':>9s} {'task wall':>9s} "
          f"{'process CPU':>11s} {'client CPU':>10s} {'faults':>7s}   walls")
    print(f"{'':24s} {'':>13s} {'':>9s} {'vs serial':>9s} {'ms/frame':>9s} {'ms/frame':>9s} {'ms/frame':>11s} "
          f"{'ms/bag':>10s} {'/frame':>7s}")
    for way in r["ways"]:
        speedup = r["median_wall_s"]["serial"] / r["median_wall_s"][way]
        client = r["client_process_cpu_ms_per_bag"].get(way)
        faults = r["task_minor_faults_per_frame"].get(way)
        print(f"{way:24s} {r['median_wall_s'][way]:13.2f} {r['median_input_fps'][way]:9.1f} {speedup:9.2f} "
              f"{r['task_cpu_ms_per_frame'][way]:9.2f} {r['task_wall_ms_per_frame'][way]:9.2f} "
              f"{r['process_cpu_ms_per_frame'][way]:11.2f} {'-' if client is None else f'{client:.0f}':>10s} "
              f"{'-' if faults is None else f'{faults:.0f}':>7s}   "
              + " ".join(f"{x:.2f}" for x in r["wall_s"][way]))
    print(f"2 workers vs 1 worker: {r['speedup_2_vs_1_worker']:.2f}x; scheduling overhead "
          f"{r['overhead_ms_per_task']:.0f} ms per task (1 worker: wall - tasks' own time; median wall 1 worker - "
          f"serial {r['wall_difference_ms_per_bag_1_worker_vs_serial']:.0f} ms per bag), a no-op task "
          f"{r['noop_task_ms_2_workers']:.1f} ms; cluster start-up {r['startup_s']['1 worker']:.1f} s (1 worker), "
          f"{r['startup_s']['2 workers']:.1f} s (2)")
    print(f"2 workers reach {r['speedup_2_workers'] / r['speedup_2_plain_processes']:.0%} of the machine's own "
          f"ceiling (2 plain processes, no Dask: {r['speedup_2_plain_processes']:.2f}x over serial); per repeat, "
          f"2 workers " + " ".join(f"{x:.2f}" for x in r["speedup_2_workers_per_repeat"]) + "x, plain "
          + " ".join(f"{x:.2f}" for x in r["speedup_2_plain_per_repeat"]) + "x")
    print(f"the labels' digest by reading the output bag again (the task before this fix): "
          f"{r['digest_by_reading_again_ms_per_frame']:.2f} ms CPU per frame")
    print(f"per frame: serial end to end {r['serial_ms_per_input_frame']:.1f} ms; "
          f"one camera-day ({r['camera_day_frames']:,} frames) in one hour: {r['machines_for_camera_day_in_1h']} "
          f"machines like this one (2 workers each)")
    if args.json:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
