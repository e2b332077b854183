"""Benchmark: detection_node throughput and latency over DDS, camera and node(s) in separate processes.

This process is the camera: it publishes frames at 30 Hz with the stamp set at publication and subscribes to
each node's ``labels`` and ``frame_stats``; the detection node runs as another process (the ``detection_node``
console script of this venv), always with the project's shared-memory DDS profile (``local_dds_environment``:
localhost only, nothing leaves the machine).

Calibration sources (``--calibration``)
    ``scene`` (default; issue 16's targets): ``calibration_source:=scene``, ``transfer:=srgb``, no profile, no
    reference image. Frames: CDnet 2014 highway (``../shared/data/cdnet2014/highway``, real traffic video),
    ``--frames`` consecutive frames from frame 470 on (the labelled part, cars in view), upscaled bilinearly to
    the size and looped; without the data set, a simulated street video (``sim.street_scene``, sRGB, no JPEG).
    The node warms up on its first ``--warmup-frames`` frames (default 100, the node's default; they get no
    labels). **The warm-up is not measured**: the window starts ``--warmup`` seconds (default 2) after every
    camera's first labels arrived, and then runs ``--seconds``. The frames on which the scene learners do their
    periodic work (the noise window steps every frame, the noise refresh every 64 frames, the shadow model's
    learning) are all inside the window.
    ``lab``: the ``indoor_halogen`` parameter set, a simulated ``shadows`` scene (rgb8) and its empty background as
    ``reference_image``; the window starts ``--warmup`` seconds after the first frame.

Inputs (``--input``)
    ``raw``: ``sensor_msgs/Image`` rgb8 on ``image_raw``. ``jpeg``: ``sensor_msgs/CompressedImage`` on
    ``image_raw/compressed`` (``compressed:=true``), each distinct frame encoded once before the run (OpenCV,
    quality ``--jpeg-quality`` 90) and the encoded bytes replayed, so the camera costs no encoding time and the
    node's decoding (``cv2.imdecode``, full resolution) is inside its latency.

Cameras (``--cameras N``): N cameras at 30 Hz each (namespaces ``/cam0`` ...), served by N ``detection_node``
processes (``--layout processes``, the default) or by N nodes in one process with a multi-threaded executor
(``--layout executor``, a thread per node; ``--executor single`` for one thread). Processes are the recommended
layout: the chart-free frame path is Python driving numpy / numba / OpenCV, and in one process the cameras' frame
paths take turns at the GIL (measured on main 7f8d15a at load 12-16: 2.7 frames/s a camera at 39 % CPU, against
8.2 at 99 % as processes), while processes use both cores; what they cost is memory (``RSS``, printed) and
one DDS participant each. On a loaded machine N processes also get N shares of the scheduler, one process one:
compare the layouts on a quiet machine.

Reported per size (all cameras pooled): frames sent in the window, label images received for them, received
rate per camera, dropped frames (sent in the window, never answered), latency from the image stamp to the
node's publication of its labels (their DDS source timestamp; median, p99), and where a frame's time goes, from
the node's ``~/frame_stats`` (median / p99 ms): ``wait`` stamp to the node's callback (transport and queueing),
``input`` decoding / conversion to an array, ``session`` the core's session (``core`` is the detection inside
it, ``time_total_ms``), ``outputs`` building and publishing the output messages, ``rcpt`` the labels'
publication to their arrival here; plus the node processes' CPU (% of one core, over the window; 200 % is this
whole 2-core machine), their minor page faults per answered frame and resident memory, and the 1-minute load
average at the start and end of the window. The node subscribes
with QoS depth 1 (``--qos-depth``: always the newest frame; its default of 5 is for bags played into a pausing
node) and ``best_available``; only ``labels`` has a subscriber (the other outputs and ``~/overlay`` are not
built). Targets (issue 16, scene calibration): 1920x1080 rgb8 at 30 Hz with no drops and p99 under 50 ms;
640x480 with p99 under 15 ms; JPEG at 1920x1080 30 Hz with no drops; four cameras at 640x480 30 Hz with no drops
and p99 under 50 ms (issue 6: the same for the lab calibration at one camera). The machine is shared (2 cores):
numbers vary with its load; the README's figures say the load they were taken at.

    source scripts/dev-env.sh && python bench/bench_throughput.py [--json] [--sizes 640x480,1920x1080]
        [--calibration scene|lab] [--input raw|jpeg] [--cameras 4 --layout processes|executor] [--seconds 10]
    python bench/bench_throughput.py --all          # every set-up of issue 16, one after the other (~3 min)
    python bench/bench_throughput.py --baseline     # the same graph with a relay instead: transport alone

Lab calibration, measured on Jazzy (load average 0.4-0.6, 10 s at 30 Hz; received / sent, latency to the labels'
publication median / p99, the node's and the core's time per frame). Before the compiled kernels (numba) the
core took 26-27 ms a 1080p frame and the node dropped frames; with them:

==========================  ================================  =====================================
graph                       640x480                           1920x1080
==========================  ================================  =====================================
relay, best-effort camera*  300/300, 4.7 / 7.9 ms             300/300, 21.2 / 29.1 ms
node, reliable camera       300/300, 4.7 / 8.6-12.0 ms, 3 ms  300/300, 18.8-19.7 / 28.0-30.1 ms, 12 ms
node, best-effort camera    300/300, 4.7 / 7.1 ms, 3 ms       300/300, 21.6 / 39.1 ms, 15 ms
==========================  ================================  =====================================

Most of the 1080p latency is the transport of a 6 MB image (publish() alone takes 4-5 ms; the labels' DDS
receipt comes 1-2 ms after their publication and the callback here 1-2 ms later). * The relay (``--baseline``)
was measured before, to the callback here: transport alone. The scene calibration's figures are in the README
(Benchmarks, "DDS throughput").

The node's ``qos: best_available`` default stays (best effort for a best-effort camera, reliable
for a reliable one; both measured), and so does ``ImageSubscription``'s best-effort start: a plain
``best_available`` subscription made before a best-effort camera appears resolves to reliable and never receives
("incompatible QoS ... RELIABILITY"; the relay here uses ``ImageSubscription`` for that reason).
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
try:
    import noise_shadow_ros  # noqa: F401
except ModuleNotFoundError:  # run from a checkout without the package installed
    sys.path.insert(0, str(ROOT))

from noise_shadow_ros.ros.local_dds import apply_local_dds, local_dds_environment

RATE_HZ = 30.0
NODE = "detection_node"
HIGHWAY = ROOT.parent / "shared" / "data" / "cdnet2014" / "highway"
#: the first highway frame used (the labelled part starts at 470: cars in view)
HIGHWAY_FIRST = 470
#: frame_stats keys, in the order of a frame's way through the node
TIMES = ("wait_ms", "input_ms", "session_ms", "time_total_ms", "outputs_ms", "node_ms")


def target_for(label: str, args) -> dict | None:
    """Issue 16's (scene) and issue 6's (lab) target for this size and set-up: p99 bound (ms, or None), whether
    drops are allowed, and its wording."""
    if args.baseline:
        return None
    if args.cameras > 1:
        return {"p99_ms": 50.0, "drops": 0} if label == "640x480" else None
    if args.input == "jpeg":
        return {"p99_ms": None, "drops": 0} if label == "1920x1080" else None
    return {"640x480": {"p99_ms": 15.0, "drops": None},
            "1920x1080": {"p99_ms": 50.0, "drops": 0}}.get(label)


# ------------------------------------------------------------------------------------------ frames
def _lab_frames(size: tuple[int, int], count: int, seed: int = 0):
    """``count`` frames of a simulated shadows scene and its empty background (the mean of 10 frames)."""
    from noise_shadow_ros.sim.shadows import shadows_scene

    scene = shadows_scene("i400_ccd", "indoor", frames=count, size=size, seed=seed)
    frames = [scene.frame(k, with_truth=False).image for k in range(count)]
    background = scene.background(10).astype(np.float64).mean(axis=0)
    return frames, background


def _scene_frames(size: tuple[int, int], count: int, source: str) -> tuple[list[np.ndarray], str]:
    """``count`` consecutive 8-bit sRGB frames at ``size`` and what they are: CDnet highway (upscaled) or a
    simulated street video."""
    import cv2

    if source in ("auto", "highway") and HIGHWAY.is_dir():
        from noise_shadow_ros.core.image_io import read_image
        from noise_shadow_ros.core.scene.cdnet import CDnetSequence

        sequence = CDnetSequence(HIGHWAY)
        indices = [i for i in sequence.indices if i >= HIGHWAY_FIRST][:count]
        frames = []
        for i in indices:
            image = read_image(sequence._inputs[i])
            if (image.shape[1], image.shape[0]) != tuple(size):
                image = cv2.resize(image, tuple(size), interpolation=cv2.INTER_LINEAR)
            frames.append(np.ascontiguousarray(image))
        return frames, f"CDnet highway frames {indices[0]}-{indices[-1]}, bilinear to {size[0]}x{size[1]}"
    if source == "highway":
        raise SystemExit(f"bench_throughput: --source highway, but {HIGHWAY} is missing")
    from noise_shadow_ros.sim.street import street_scene

    scene = street_scene(size=size, frames=count, seed=3, response="srgb", jpeg_quality=None)
    return [scene.frame(k)[0] for k in range(count)], f"simulated street video (sRGB), {size[0]}x{size[1]}"


# ------------------------------------------------------------------------------------------ helper processes
def relay_main(qos: str = "best_available", depth: int = 1) -> None:
    """The transport baseline: a node called ``detection_node`` that only answers each image with a mono8 image
    of its size on ``~/labels`` (same header), no detection; the bench's ``--baseline`` runs it."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import Image

    from noise_shadow_ros.ros.image_conversion import image_to_numpy, numpy_to_image
    from noise_shadow_ros.ros.qos import qos_from_name

    rclpy.init()
    node = rclpy.create_node(NODE)
    publisher = node.create_publisher(Image, "~/labels", qos_from_name("reliable", 5))

    def on_image(msg):
        publisher.publish(numpy_to_image(image_to_numpy(msg)[:, :, 1], "mono8", msg.header))

    # as the nodes subscribe (a plain best_available subscription made before a best-effort camera appears
    # resolves to reliable here and never matches it: "incompatible QoS ... RELIABILITY")
    from noise_shadow_ros.ros.parameters import ImageSubscription

    subscription = ImageSubscription(node, Image, "image_raw", on_image, qos, depth)  # noqa: F841 (kept alive)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def host_main(count: int, executor_kind: str, ros_args: list[str]) -> int:
    """``--layout executor``: ``count`` detection nodes (namespaces ``/cam0`` ...) in this one process, spun by a
    multi-threaded executor with a thread per node (each node's callbacks are mutually exclusive: one frame at a
    time per camera) or by a single-threaded one; the ``-p`` parameters apply to all of them."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from noise_shadow_ros.ros.detection_node import DetectionNode, steady_heap

    steady_heap()  # as detection_node's main()
    rclpy.init(args=[sys.argv[0], "--ros-args", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    nodes = [DetectionNode(namespace=f"/cam{k}") for k in range(count)]
    executor = MultiThreadedExecutor(num_threads=count) if executor_kind == "multi" else SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        for node in nodes:
            try:
                node.finish()
            finally:
                node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _node_parameters(args, reference: Path | None) -> list[str]:
    params = {"autostart": "true", "qos": args.qos, "qos_depth": str(args.qos_depth)}
    if args.calibration == "scene":
        params.update({"calibration_source": "scene", "transfer": "srgb", "warmup_frames": str(args.warmup_frames)})
    else:
        params.update({"profile": args.profile, "reference_image": str(reference), "reference_frames": "10"})
    if args.input == "jpeg":
        params["compressed"] = "true"
    if args.method:
        params["method"] = args.method
    out: list[str] = []
    for key, value in params.items():
        out += ["-p", f"{key}:={value}"]
    return out


def _node_commands(args, reference: Path | None) -> list[list[str]]:
    """One command per process: the relay, one detection_node per camera, or one host of all cameras' nodes."""
    if args.baseline:
        return [[sys.executable, str(Path(__file__).resolve()), "--relay", "--qos", args.qos,
                 "--qos-depth", str(args.qos_depth)]]
    parameters = _node_parameters(args, reference)
    if args.layout == "executor":
        return [[sys.executable, str(Path(__file__).resolve()), "--host", str(args.cameras), "--executor",
                 args.executor, "--ros-args", *parameters]]
    exe = Path(sys.prefix) / "bin" / NODE
    base = [str(exe)] if exe.exists() else [sys.executable, "-m", "noise_shadow_ros.ros.detection_node"]
    if args.cameras == 1:
        return [base + ["--ros-args", *parameters]]
    return [base + ["--ros-args", "-r", f"__ns:=/cam{k}", *parameters] for k in range(args.cameras)]


def _cpu_seconds(pid: int) -> tuple[float, float]:
    """User + system CPU seconds of a process (all its threads) so far and its minor page faults, from /proc; nan
    if unreadable."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"), float(fields[7])
    except (OSError, IndexError, ValueError):
        return float("nan"), float("nan")


def _rss_mb(pid: int) -> float:
    """Resident memory of a process (MB), from /proc; nan if unreadable."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return float("nan")


def _percentile(values, q):
    return float(np.percentile(values, q)) if len(values) else float("nan")


# ------------------------------------------------------------------------------------------ one run
def run_size(label: str, args, domain_id: int) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CompressedImage, Image

    from noise_shadow_ros.ros.image_conversion import numpy_to_image, rgb_to_compressed
    from noise_shadow_ros.ros.qos import qos_from_name

    width, height = (int(v) for v in label.split("x"))
    workdir = Path(tempfile.mkdtemp(prefix="bench_throughput_"))
    reference = None
    if args.calibration == "lab":
        frames, background = _lab_frames((width, height), args.frames or 12)
        reference = workdir / "reference.npy"
        np.save(reference, background)
        frames_from = "simulated shadows scene (i400 CCD, indoor)"
    else:
        frames, frames_from = _scene_frames((width, height), args.frames or 90, args.source)
    if args.input == "jpeg":
        messages = [rgb_to_compressed(frame, quality=args.jpeg_quality) for frame in frames]
        message_type, topic = CompressedImage, "image_raw/compressed"
        message_bytes = float(np.mean([len(m.data) for m in messages]))
    else:
        messages = [numpy_to_image(frame, "rgb8") for frame in frames]
        message_type, topic = Image, "image_raw"
        message_bytes = float(frames[0].nbytes)
    del frames
    for msg in messages:
        msg.header.frame_id = "camera"
    cameras = [""] if args.cameras == 1 and args.layout == "processes" else [f"/cam{k}" for k in range(args.cameras)]

    logs, processes = [], []
    for k, command in enumerate(_node_commands(args, reference)):
        log = open(workdir / f"node{k}.log", "w")
        logs.append(log)
        processes.append(subprocess.Popen(command, env=local_dds_environment(domain_id=domain_id), stdout=log,
                                          stderr=subprocess.STDOUT, start_new_session=True))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("bench_throughput", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    # per camera, by stamp: the labels' arrival here, their DDS source (publication) and receipt timestamps, and
    # the node's frame_stats times
    arrivals = [dict() for _ in cameras]
    published = [dict() for _ in cameras]
    delivered = [dict() for _ in cameras]
    times = [dict() for _ in cameras]
    diagnostics: dict[str, dict] = {}

    def on_labels(k):
        def callback(msg, info):
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            arrivals[k][stamp] = time.time_ns()
            published[k][stamp] = int(info["source_timestamp"])
            delivered[k][stamp] = int(info["received_timestamp"])
        return callback

    def on_frame_stats(k):
        def callback(msg):
            values = {kv.key: kv.value for kv in msg.values}
            sec, _, nsec = msg.message.partition(".")
            try:
                times[k][int(sec) * 1_000_000_000 + int(nsec)] = {key: float(values[key]) for key in TIMES
                                                                   if key in values}
            except ValueError:
                pass
        return callback

    def on_diagnostics(msg):
        for status in msg.status:
            if NODE in status.name:
                diagnostics[status.hardware_id + status.name] = {kv.key: kv.value for kv in status.values}

    publishers = []
    for k, ns in enumerate(cameras):
        publishers.append(node.create_publisher(message_type, f"{ns}/{topic}", qos_from_name(args.publisher_qos)))
        node.create_subscription(Image, f"{ns}/{NODE}/labels", on_labels(k), qos_from_name("reliable", 10))
        node.create_subscription(DiagnosticStatus, f"{ns}/{NODE}/frame_stats", on_frame_stats(k), 50)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    sent: list[list[int]] = [[] for _ in cameras]
    stop = threading.Event()
    window = {"start": float("inf"), "end": float("inf")}

    def publish_loop():
        period = 1.0 / RATE_HZ
        next_time = time.monotonic()
        k = 0
        while not stop.is_set() and time.monotonic() < window["end"]:
            msg = messages[k % len(messages)]
            recording = time.monotonic() >= window["start"]
            for c, publisher in enumerate(publishers):
                stamp = time.time_ns()
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                publisher.publish(msg)
                if recording:
                    sent[c].append(stamp)
            k += 1
            next_time += period
            delay = next_time - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_time = time.monotonic()  # fell behind: do not burst

    def log_hint() -> str:
        return ", ".join(str(workdir / f"node{k}.log") for k in range(len(processes)))

    def check_alive():
        for p in processes:
            if p.poll() is not None:
                raise RuntimeError(f"a node process exited with {p.returncode}; see {log_hint()}")

    result = {"size": label, "calibration": args.calibration, "input": args.input, "cameras": args.cameras,
              "layout": args.layout + (f" ({args.executor})" if args.layout == "executor" else ""),
              "method": "relay" if args.baseline else (args.method or (args.profile if args.calibration == "lab"
                                                                          else "scene")),
              "frames_from": frames_from, "message_bytes": message_bytes}
    thread = threading.Thread(target=publish_loop, daemon=True)
    try:
        deadline = time.monotonic() + args.startup_timeout
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() > 0 and node.count_publishers(f"{ns}/{NODE}/labels") > 0
                for p, ns in zip(publishers, cameras)):
            executor.spin_once(timeout_sec=0.05)
            check_alive()
        if not all(p.get_subscription_count() for p in publishers):
            raise RuntimeError(f"the node(s) did not subscribe within {args.startup_timeout} s; see {log_hint()}")
        first_frame = time.monotonic()
        if args.calibration == "lab":
            window["start"] = first_frame + args.warmup
            window["end"] = window["start"] + args.seconds
        thread.start()
        if args.calibration == "scene":  # the warm-up is not measured: wait for every camera's first labels
            deadline = time.monotonic() + args.warmup_timeout
            while not all(arrivals) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
                check_alive()
            if not all(arrivals):
                raise RuntimeError(f"no labels from {sum(not a for a in arrivals)} camera(s) within "
                                   f"{args.warmup_timeout} s of the first frame (warm-up); see {log_hint()}")
            result["warmup_seconds"] = time.monotonic() - first_frame
            window["end"] = time.monotonic() + args.warmup + args.seconds
            window["start"] = window["end"] - args.seconds
        while time.monotonic() < window["start"]:
            executor.spin_once(timeout_sec=0.01)
        load_start = os.getloadavg()[0]
        cpu_start = [_cpu_seconds(p.pid) for p in processes]
        window_start = time.monotonic()
        while time.monotonic() < window["end"]:
            executor.spin_once(timeout_sec=0.01)
        cpu_end = [_cpu_seconds(p.pid) for p in processes]
        cpu = sum(e[0] - b[0] for e, b in zip(cpu_end, cpu_start)) / (time.monotonic() - window_start)
        faults = sum(e[1] - b[1] for e, b in zip(cpu_end, cpu_start))
        rss = sum(_rss_mb(p.pid) for p in processes)
        load_end = os.getloadavg()[0]
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # one more second for the last answers
            executor.spin_once(timeout_sec=0.01)
        stop.set()
        thread.join()
        latencies, to_receipt, to_callback, per_camera = [], [], [], []
        node_times: dict[str, list[float]] = {key: [] for key in TIMES}
        for c in range(len(cameras)):
            answered = [s for s in sent[c] if s in arrivals[c]]
            per_camera.append(len(sent[c]) - len(answered))
            latencies += [(published[c][s] - s) / 1e6 for s in answered]
            to_receipt += [(delivered[c][s] - published[c][s]) / 1e6 for s in answered]
            to_callback += [(arrivals[c][s] - s) / 1e6 for s in answered]
            for s in answered:
                for key, value in times[c].get(s, {}).items():
                    node_times[key].append(value)
        n_sent = sum(len(s) for s in sent)
        n_received = n_sent - sum(per_camera)
        result.update({
            "sent": n_sent,
            "received": n_received,
            "received_hz": n_received / args.seconds / len(cameras),
            "dropped": n_sent - n_received,
            "dropped_per_camera": per_camera,
            "latency_median_ms": _percentile(latencies, 50),
            "latency_p99_ms": _percentile(latencies, 99),
            "receipt_median_ms": _percentile(to_receipt, 50),
            "receipt_p99_ms": _percentile(to_receipt, 99),
            "callback_median_ms": _percentile(to_callback, 50),
            "callback_p99_ms": _percentile(to_callback, 99),
            "times_median_ms": {key: _percentile(v, 50) for key, v in node_times.items()},
            "times_p99_ms": {key: _percentile(v, 99) for key, v in node_times.items()},
            "node_processing_median_ms": _percentile(node_times["node_ms"], 50),
            "core_median_ms": _percentile(node_times["time_total_ms"], 50),
            "core_p99_ms": _percentile(node_times["time_total_ms"], 99),
            "node_cpu_percent": 100.0 * cpu,
            "node_page_faults_per_frame": faults / max(n_received, 1),
            "node_rss_mb": rss,
            "load_average": [round(load_start, 2), round(load_end, 2)],
            "node_frames": [{k[len("frames_"):]: int(v) for k, v in d.items() if k.startswith("frames_")}
                            for d in diagnostics.values()],
        })
        target = target_for(label, args)
        if target:
            ok = target["p99_ms"] is None or result["latency_p99_ms"] < target["p99_ms"]
            if target["drops"] is not None:
                ok = ok and result["dropped"] <= target["drops"]
            ok = ok and result["received_hz"] >= 0.98 * RATE_HZ
            result["target"] = ("30 Hz" + (f", p99 < {target['p99_ms']:g} ms" if target["p99_ms"] else "")
                                + (", no drops" if target["drops"] == 0 else ""))
            result["meets_target"] = bool(ok)
    finally:
        stop.set()
        if thread.is_alive():
            thread.join()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        for p in processes:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in processes:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        for log in logs:
            log.close()
    if "received" in result:  # kept on failure: the node logs say why
        import shutil

        shutil.rmtree(workdir, ignore_errors=True)
    return result


def _fmt_times(r: dict) -> str:
    med, p99 = r["times_median_ms"], r["times_p99_ms"]
    names = {"wait_ms": "wait", "input_ms": "input", "session_ms": "session", "time_total_ms": "core",
             "outputs_ms": "outputs"}
    cells = [f"{short} {med[key]:.1f}/{p99[key]:.1f}" for key, short in names.items()]
    return ("  ".join(cells) + f"  rcpt {r['receipt_median_ms']:.1f}/{r['receipt_p99_ms']:.1f}"
            + f"  faults/frame {r['node_page_faults_per_frame']:.0f}  RSS {r['node_rss_mb']:.0f} MB")


def main(argv=None) -> dict:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--host" in argv:  # a helper process of --layout executor: its own arguments, then --ros-args
        ros_args = argv[argv.index("--ros-args") + 1:] if "--ros-args" in argv else []
        own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
        count = int(own[own.index("--host") + 1])
        kind = own[own.index("--executor") + 1] if "--executor" in own else "multi"
        sys.exit(host_main(count, kind, ros_args))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    parser.add_argument("--sizes", default="640x480,1920x1080")
    parser.add_argument("--calibration", choices=("scene", "lab"), default="scene",
                        help="the node's calibration_source (default scene)")
    parser.add_argument("--input", choices=("raw", "jpeg"), default="raw",
                        help="rgb8 Image, or JPEG CompressedImage encoded once before the run")
    parser.add_argument("--cameras", type=int, default=1, help="cameras at 30 Hz each")
    parser.add_argument("--layout", choices=("processes", "executor"), default="processes",
                        help="one detection_node process per camera, or all nodes in one process")
    parser.add_argument("--executor", choices=("multi", "single"), default="multi",
                        help="--layout executor: a thread per node, or one thread")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured window per size")
    parser.add_argument("--warmup", type=float, default=2.0,
                        help="seconds before measuring (scene: after every camera's first labels)")
    parser.add_argument("--warmup-frames", type=int, default=100, help="scene: the node's warmup_frames")
    parser.add_argument("--warmup-timeout", type=float, default=600.0,
                        help="scene: seconds to wait for the first labels")
    parser.add_argument("--frames", type=int, default=0, help="distinct frames (looped; default lab 12, scene 90)")
    parser.add_argument("--source", choices=("auto", "highway", "sim"), default="auto",
                        help="scene frames: CDnet highway if present, else a simulated street")
    parser.add_argument("--jpeg-quality", type=int, default=90)
    parser.add_argument("--profile", default="indoor_halogen", help="lab: the node's parameter set")
    parser.add_argument("--method", default="", help="lab: override the set's method")
    parser.add_argument("--qos", default="best_available", help="the node's image subscription QoS")
    parser.add_argument("--qos-depth", type=int, default=1, help="the node's image subscription depth")
    parser.add_argument("--publisher-qos", default="reliable", help="the camera publisher's QoS")
    parser.add_argument("--startup-timeout", type=float, default=60.0)
    parser.add_argument("--baseline", action="store_true",
                        help="transport baseline: a relay that answers each image with a mono8 image, no detection")
    parser.add_argument("--relay", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--all", action="store_true",
                        help="issue 16's set-ups one after the other: scene calibration, rgb8 640x480 + 1920x1080, "
                             "JPEG 1920x1080, four cameras at 640x480 as four processes and in one process")
    args = parser.parse_args(argv)
    if args.relay:
        relay_main(args.qos, args.qos_depth)
        return {}
    if args.cameras < 1:
        parser.error("--cameras must be >= 1")
    if args.baseline and (args.cameras > 1 or args.input != "raw" or args.all):
        parser.error("--baseline relays one raw camera")
    domain_id = random.SystemRandom().randint(101, 200)
    apply_local_dds(domain_id)
    set_ups = SUITE if args.all else [("", {})]
    runs = []
    for name, overrides in set_ups:
        variant = argparse.Namespace(**{**vars(args), **overrides})
        rows = [run_size(label.strip(), variant, domain_id) for label in variant.sizes.split(",") if label.strip()]
        _print_rows(name, variant, rows)
        runs.append({"set_up": name, "calibration": variant.calibration, "input": variant.input,
                     "cameras": variant.cameras, "layout": variant.layout, "executor": variant.executor,
                     "results": rows})
    print("lat: image stamp to the node's publication of its labels (their DDS source timestamp; the target). "
          "wait: stamp to the node's callback (transport, queue); input: decoding / conversion; session: the core's "
          "session, core: the detection in it; outputs: building and publishing the output messages; node ms: "
          "callback to publication (median); rcpt: the labels' publication to their arrival here. cpu: the node "
          "process(es), % of one core over the window (200 = both cores), faults/frame their minor page faults per "
          "answered frame, RSS their resident memory at the window's end (summed); load: 1-minute load average at the window's start and end (2 cores)")
    summary = {"benchmark": "throughput", "baseline": bool(args.baseline), "rate_hz": RATE_HZ,
               "profile": args.profile, "qos": args.qos, "publisher_qos": args.publisher_qos,
               "qos_depth": args.qos_depth, "warmup_frames": args.warmup_frames, "runs": runs,
               "results": [r for run in runs for r in run["results"]]}
    if args.all:
        summary["all_targets_met"] = all(r.get("meets_target", True) for r in summary["results"])
        print(f"issue 16's node targets: {'all met' if summary['all_targets_met'] else 'NOT all met'}")
    if args.json:
        print(json.dumps(summary))
    return summary


#: ``--all``: issue 16's node-side set-ups, one after the other (scene calibration)
SUITE = (
    ("rgb8, one camera", {"calibration": "scene", "input": "raw", "cameras": 1, "sizes": "640x480,1920x1080"}),
    ("JPEG, one camera", {"calibration": "scene", "input": "jpeg", "cameras": 1, "sizes": "1920x1080"}),
    ("rgb8, four cameras, four processes", {"calibration": "scene", "input": "raw", "cameras": 4,
                                            "layout": "processes", "sizes": "640x480"}),
    ("rgb8, four cameras, one process (multi-threaded executor)",
     {"calibration": "scene", "input": "raw", "cameras": 4, "layout": "executor", "executor": "multi",
      "sizes": "640x480"}),
)


def _print_rows(name: str, args, rows: list[dict]) -> None:
    if args.baseline:
        what = "BASELINE relay (no detection)"
    elif args.calibration == "scene":
        what = (f"detection_node, scene calibration (warm-up {args.warmup_frames} frames, not measured; the window "
                f"starts {args.warmup:g} s after the first labels)")
    else:
        what = f"detection_node, lab calibration {args.profile}"
    print(("== " + name + "\n" if name else "") + f"{what}: {args.input} input, {args.cameras} camera(s)"
          + (f", layout {rows[0]['layout']}" if args.cameras > 1 else "")
          + f", qos {args.qos} depth {args.qos_depth}, {RATE_HZ:g} Hz {args.publisher_qos} publisher, shared-memory "
          f"DDS; frames: {rows[0]['frames_from'].split(', bilinear')[0]}")
    print(f"{'size':>10} {'sent':>5} {'recv':>5} {'Hz/cam':>6} {'drop':>5} {'lat med':>7} {'lat p99':>7} "
          f"{'node ms':>7} {'core ms':>7} {'cpu %':>5} {'load':>9}  target")
    for r in rows:
        verdict = "" if "meets_target" not in r else ("met" if r["meets_target"] else "NOT met") + f" ({r['target']})"
        print(f"{r['size']:>10} {r['sent']:>5} {r['received']:>5} {r['received_hz']:>6.1f} {r['dropped']:>5} "
              f"{r['latency_median_ms']:>7.1f} {r['latency_p99_ms']:>7.1f} {r['node_processing_median_ms']:>7.1f} "
              f"{r['core_median_ms']:>7.1f} {r['node_cpu_percent']:>5.0f} "
              f"{r['load_average'][0]:>4.1f}-{r['load_average'][1]:<4.1f}  {verdict}")
    print("where the time goes, median/p99 ms:")
    for r in rows:
        print(f"{r['size']:>10}  {_fmt_times(r)}")


if __name__ == "__main__":
    main()
