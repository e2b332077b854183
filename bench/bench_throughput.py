"""Benchmark: detection_node throughput and latency over DDS, two processes on this machine.

This process publishes simulated ``shadows`` frames (rgb8, objects moving and casting shadows) on ``/image_raw``
at 30 Hz with the stamp set at publication, and subscribes to ``/detection_node/labels``; the detection node
runs as a second process (the ``detection_node`` console script of this venv) with the project's
shared-memory DDS profile (``local_dds_environment``: localhost only, nothing leaves the machine), the
``indoor_halogen`` parameter set and the scene's empty background as ``reference_image``.

For 640x480 and 1920x1080 it reports, over a measured window after a warm-up: frames sent, label images
received, received rate, dropped frames (sent in the window, never answered), and latency from the image
stamp to the arrival of its labels (median, p99), plus the node's own time per frame (median, from its
``/diagnostics``), the core's (``Detector.process``, from ``~/frame_stats``) and the machine's load average.
The camera publisher is reliable (ROS's default QoS; ``--publisher-qos sensor_data`` for a best-effort one),
the node subscribes with its default ``best_available`` and depth 1 (always the newest frame). Targets (issue 6): 1920x1080 at 30 Hz with no drops and p99 under 50 ms; 640x480 at 30 Hz with
p99 under 15 ms. The machine is shared (2 cores): numbers vary with its load.

    source scripts/dev-env.sh && python bench/bench_throughput.py [--json] [--seconds 10] [--sizes 640x480,1920x1080]
    python bench/bench_throughput.py --baseline     # the same graph with a relay instead: transport alone

Measured on Jazzy (load average 0.4-0.6, 10 s at 30 Hz; received / sent, latency to the labels' publication
median / p99, the node's and the core's time per frame). Before the compiled kernels (numba) the core took
26-27 ms a 1080p frame and the node dropped frames; with them:

==========================  ================================  =====================================
graph                       640x480                           1920x1080
==========================  ================================  =====================================
relay, best-effort camera*  300/300, 4.7 / 7.9 ms             300/300, 21.2 / 29.1 ms             
node, reliable camera       300/300, 4.7 / 8.6-12.0 ms, 3 ms  300/300, 18.8-19.7 / 28.0-30.1 ms, 12 ms
node, best-effort camera    300/300, 4.7 / 7.1 ms, 3 ms       300/300, 21.6 / 39.1 ms, 15 ms
==========================  ================================  =====================================

Most of the 1080p latency is the transport of a 6 MB image (publish() alone takes 4-5 ms; the labels' DDS
receipt comes 1-2 ms after their publication and the callback here 1-2 ms later). * The relay (``--baseline``)
was measured before, to the callback here: transport alone.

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

try:
    import noise_shadow_ros  # noqa: F401
except ModuleNotFoundError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from noise_shadow_ros.ros.local_dds import apply_local_dds, local_dds_environment

RATE_HZ = 30.0
TARGETS = {"640x480": {"p99_ms": 15.0, "drops": None}, "1920x1080": {"p99_ms": 50.0, "drops": 0}}
NODE = "detection_node"


def _scene_frames(size: tuple[int, int], count: int, seed: int = 0):
    """``count`` frames of a simulated shadows scene and its empty background (the mean of 10 frames)."""
    from noise_shadow_ros.sim.shadows import shadows_scene

    scene = shadows_scene("i400_ccd", "indoor", frames=count, size=size, seed=seed)
    frames = [scene.frame(k, with_truth=False).image for k in range(count)]
    background = scene.background(10).astype(np.float64).mean(axis=0)
    return frames, background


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


def _node_command(reference: Path, args) -> list[str]:
    if args.baseline:
        return [sys.executable, str(Path(__file__).resolve()), "--relay", "--qos", args.qos,
                "--qos-depth", str(args.qos_depth)]
    exe = Path(sys.prefix) / "bin" / NODE
    command = [str(exe)] if exe.exists() else [sys.executable, "-m", "noise_shadow_ros.ros.detection_node"]
    command += ["--ros-args", "-p", "autostart:=true", "-p", f"profile:={args.profile}",
                "-p", f"reference_image:={reference}", "-p", "reference_frames:=10",
                "-p", f"qos:={args.qos}", "-p", f"qos_depth:={args.qos_depth}"]
    if args.method:
        command += ["-p", f"method:={args.method}"]
    return command


def _percentile(values, q):
    return float(np.percentile(values, q)) if len(values) else float("nan")


def run_size(label: str, args, domain_id: int) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from noise_shadow_ros.ros.image_conversion import numpy_to_image
    from noise_shadow_ros.ros.qos import qos_from_name

    width, height = (int(v) for v in label.split("x"))
    frames, background = _scene_frames((width, height), args.frames)
    messages = [numpy_to_image(frame, "rgb8") for frame in frames]
    for msg in messages:
        msg.header.frame_id = "camera"
    workdir = Path(tempfile.mkdtemp(prefix="bench_throughput_"))
    reference = workdir / "reference.npy"
    np.save(reference, background)
    log = open(workdir / "node.log", "w")
    node_process = subprocess.Popen(_node_command(reference, args), env=local_dds_environment(domain_id=domain_id),
                                    stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("bench_throughput", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    arrivals: dict[int, float] = {}
    diagnostics: list[dict] = []

    published: dict[int, int] = {}
    delivered: dict[int, int] = {}

    def on_labels(msg, info):
        # three clocks, all this machine's system clock: the node's publication of the labels (the DDS source
        # timestamp, which the target is about), their arrival in this process's DDS reader, and the
        # callback here (which also waits for this process's GIL and executor, shared with the camera thread)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        arrivals[stamp] = time.time_ns()
        published[stamp] = int(info["source_timestamp"])
        delivered[stamp] = int(info["received_timestamp"])

    core_ms: dict[int, float] = {}

    def on_frame_stats(msg):
        values = {kv.key: kv.value for kv in msg.values}
        sec, _, nsec = msg.message.partition(".")
        try:
            core_ms[int(sec) * 1_000_000_000 + int(nsec)] = float(values["time_total_ms"])
        except (KeyError, ValueError):
            pass

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.startswith(NODE):
                diagnostics.append({kv.key: kv.value for kv in status.values})

    publisher = node.create_publisher(Image, "/image_raw", qos_from_name(args.publisher_qos))
    node.create_subscription(Image, f"/{NODE}/labels", on_labels, qos_from_name("reliable", 10))
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    node.create_subscription(DiagnosticStatus, f"/{NODE}/frame_stats", on_frame_stats, 50)
    sent: list[int] = []
    stop = threading.Event()

    def publish_loop(record_after: float, until: float):
        period = 1.0 / RATE_HZ
        next_time = time.monotonic()
        k = 0
        while not stop.is_set() and time.monotonic() < until:
            msg = messages[k % len(messages)]
            stamp = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            publisher.publish(msg)
            if time.monotonic() >= record_after:
                sent.append(stamp)
            k += 1
            next_time += period
            delay = next_time - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_time = time.monotonic()  # fell behind: do not burst

    result = {"size": label, "method": "relay" if args.baseline else (args.method or f"({args.profile})")}
    try:
        deadline = time.monotonic() + args.startup_timeout
        while time.monotonic() < deadline and not (publisher.get_subscription_count() > 0
                                                  and node.count_publishers(f"/{NODE}/labels") > 0):
            executor.spin_once(timeout_sec=0.05)
            if node_process.poll() is not None:
                raise RuntimeError(f"detection_node exited with {node_process.returncode}; see {workdir / 'node.log'}")
        if publisher.get_subscription_count() == 0:
            raise RuntimeError(f"detection_node did not subscribe within {args.startup_timeout} s; "
                               f"see {workdir / 'node.log'}")
        start = time.monotonic()
        record_after = start + args.warmup
        until = record_after + args.seconds
        thread = threading.Thread(target=publish_loop, args=(record_after, until), daemon=True)
        thread.start()
        while time.monotonic() < until + 1.0:  # one more second for the last answers
            executor.spin_once(timeout_sec=0.01)
        stop.set()
        thread.join()
        answered = [s for s in sent if s in arrivals]
        latencies = [(published[s] - s) / 1e6 for s in answered]
        to_receipt = [(delivered[s] - s) / 1e6 for s in answered]
        to_callback = [(arrivals[s] - s) / 1e6 for s in answered]
        window = args.seconds
        core = [core_ms[s] for s in answered if s in core_ms]
        result.update({
            "sent": len(sent),
            "received": len(answered),
            "received_hz": len(answered) / window,
            "dropped": len(sent) - len(answered),
            "latency_median_ms": _percentile(latencies, 50),
            "latency_p99_ms": _percentile(latencies, 99),
            "receipt_median_ms": _percentile(to_receipt, 50),
            "receipt_p99_ms": _percentile(to_receipt, 99),
            "callback_median_ms": _percentile(to_callback, 50),
            "callback_p99_ms": _percentile(to_callback, 99),
            "node_processing_median_ms": float(diagnostics[-1].get("processing_median_ms", "nan"))
            if diagnostics else float("nan"),
            "core_median_ms": _percentile(core, 50),
            "core_p99_ms": _percentile(core, 99),
            "load_average": round(os.getloadavg()[0], 2),
            "node_frames": {k[len("frames_"):]: int(v) for k, v in (diagnostics[-1] if diagnostics else {}).items()
                            if k.startswith("frames_")},
        })
        target = TARGETS.get(label)
        if target:
            ok = result["latency_p99_ms"] < target["p99_ms"]
            if target["drops"] is not None:
                ok = ok and result["dropped"] <= target["drops"]
            ok = ok and result["received_hz"] >= 0.98 * RATE_HZ
            result["target"] = (f"30 Hz, p99 < {target['p99_ms']:g} ms"
                                + (", no drops" if target["drops"] == 0 else ""))
            result["meets_target"] = bool(ok)
    finally:
        stop.set()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        if node_process.poll() is None:
            os.killpg(node_process.pid, signal.SIGINT)
            try:
                node_process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(node_process.pid, signal.SIGKILL)
                node_process.wait()
        log.close()
    if "received" in result:  # kept on failure: node.log says why
        import shutil

        shutil.rmtree(workdir, ignore_errors=True)
    return result


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    parser.add_argument("--sizes", default="640x480,1920x1080")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured window per size")
    parser.add_argument("--warmup", type=float, default=2.0, help="seconds published before measuring")
    parser.add_argument("--frames", type=int, default=12, help="distinct scene frames (looped)")
    parser.add_argument("--profile", default="indoor_halogen", help="the node's parameter set")
    parser.add_argument("--method", default="", help="override the set's method")
    parser.add_argument("--qos", default="best_available", help="the node's image subscription QoS")
    parser.add_argument("--qos-depth", type=int, default=1, help="the node's image subscription depth")
    parser.add_argument("--publisher-qos", default="reliable", help="the camera publisher's QoS")
    parser.add_argument("--startup-timeout", type=float, default=60.0)
    parser.add_argument("--baseline", action="store_true",
                        help="transport baseline: a relay that answers each image with a mono8 image, no detection")
    parser.add_argument("--relay", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.relay:
        relay_main(args.qos, args.qos_depth)
        return {}
    domain_id = random.SystemRandom().randint(101, 200)
    apply_local_dds(domain_id)
    rows = [run_size(label.strip(), args, domain_id) for label in args.sizes.split(",") if label.strip()]
    header = (f"{'size':>10} {'sent':>5} {'recv':>5} {'rate Hz':>8} {'dropped':>7} {'lat med ms':>10} "
              f"{'lat p99 ms':>10} {'rcpt med/p99':>13} {'cb med/p99':>12} {'node ms':>8} {'core ms':>8} "
              f"{'load':>5}  target")
    what = "BASELINE relay (no detection)" if args.baseline else f"detection_node, {args.profile}"
    print(f"{what}: qos {args.qos} depth {args.qos_depth}, {RATE_HZ:g} Hz {args.publisher_qos} publisher, "
          "shared-memory DDS")
    print(header)
    for r in rows:
        verdict = "" if "meets_target" not in r else ("met" if r["meets_target"] else "NOT met") + f" ({r['target']})"
        print(f"{r['size']:>10} {r['sent']:>5} {r['received']:>5} {r['received_hz']:>8.1f} {r['dropped']:>7} "
              f"{r['latency_median_ms']:>10.1f} {r['latency_p99_ms']:>10.1f} "
              f"{r['receipt_median_ms']:>6.1f}/{r['receipt_p99_ms']:<6.1f} {r['callback_median_ms']:>5.1f}/"
              f"{r['callback_p99_ms']:<6.1f} {r['node_processing_median_ms']:>8.1f} "
              f"{r['core_median_ms']:>8.1f} {r['load_average']:>5.1f}  {verdict}")
    print("lat: image stamp to the node's publication of its labels (their DDS source timestamp; the target); "
          "rcpt: to their arrival in this process's DDS reader; cb: to the callback here (also waits for this "
          "process's GIL and executor, shared with the 30 Hz camera thread)")
    print("node ms: the node's time per frame, receipt to publication (median, its /diagnostics); core ms: "
          "Detector.process alone (median, ~/frame_stats); load: the machine's 1-minute load average (2 cores)")
    summary = {"benchmark": "throughput", "baseline": bool(args.baseline), "rate_hz": RATE_HZ,
               "profile": args.profile, "qos": args.qos,
               "publisher_qos": args.publisher_qos,
               "qos_depth": args.qos_depth, "results": rows}
    if args.json:
        print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
