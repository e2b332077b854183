"""``bag_recorder_node``: record topics into a rosbag2-compatible MCAP file, as received (no deserialisation).

A lifecycle node (:class:`~noise_shadow_ros.ros.lifecycle_base.LifecycleBase`):

- configure: read the parameters (``topics``, ``output``, ``qos``, ...);
- activate: open the file, then find each topic's type in the ROS graph (retrying every
  ``discovery_period`` s until a publisher appears), record the publishers' offered QoS profiles and the type
  hash in the channel metadata, and subscribe with ``raw=True`` (the callback gets the CDR bytes);
- deactivate, shutdown, Ctrl-C or SIGTERM: close the file properly (summary, statistics, indexes).
  If the process is killed instead, the file is readable up to the last complete chunk; chunks are closed
  at least every ``flush_period`` seconds.

Parameters: ``topics`` (string array), ``output`` (a ``.mcap`` path or a directory; empty: an automatically
named file in the working directory; never overwritten — a numbered name is chosen), ``qos``
(``adaptive``: reliable when every publisher is reliable, else best effort, like rosbag2 — compatible with
reliable and best-effort publishers; or ``best_effort`` / ``reliable``), ``queue_depth``, ``compression``,
``chunk_size``, ``flush_period``, ``discovery_period``.

Run: ``ros2 run noise_shadow_ros bag_recorder_node --ros-args -p topics:="[/image_raw]" -p output:=run.mcap
-p autostart:=true``.
"""
from __future__ import annotations

import datetime as _dt
import sys
import threading
from pathlib import Path
from typing import Optional

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from noise_shadow_ros.ros.bag import COMPRESSIONS, BagError, BagWriter, message_class
from noise_shadow_ros.ros.bag.definitions import DefinitionNotFoundError
from noise_shadow_ros.ros.lifecycle_base import ERROR, LifecycleBase

__all__ = ["BagRecorderNode", "main", "resolve_output_path"]

QOS_CHOICES = ("adaptive", "best_effort", "reliable")


def resolve_output_path(output: str, now: Optional[_dt.datetime] = None) -> Path:
    """The file to record into: ``output`` (``.mcap`` added), or an automatic name inside a directory /
    the working directory; an existing file is never replaced (``name_1.mcap``, ``name_2.mcap``, ...)."""
    stamp = (now or _dt.datetime.now()).strftime("recording_%Y%m%d_%H%M%S")
    if not output:
        path = Path.cwd() / f"{stamp}.mcap"
    elif output.endswith("/") or Path(output).is_dir():
        path = Path(output) / f"{stamp}.mcap"
    else:
        path = Path(output)
        if path.suffix != ".mcap":
            path = path.with_name(path.name + ".mcap")
    candidate, n = path, 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f"{path.stem}_{n}{path.suffix}")
    return candidate


class BagRecorderNode(LifecycleBase):
    """Record ``topics`` into an MCAP file while active."""

    def __init__(self, node_name: str = "bag_recorder", **kwargs):
        self._writer: Optional[BagWriter] = None
        self._subscriptions_by_topic: dict[str, Subscription] = {}
        self._pending: list[str] = []
        self._discovery_timer: Optional[Timer] = None
        self._flush_timer: Optional[Timer] = None
        self._lock = threading.Lock()
        self._topics: list[str] = []
        self._received: dict[str, int] = {}
        self.output_path: Optional[Path] = None
        self.last_output: Optional[Path] = None
        super().__init__(node_name, task="recording", **kwargs)
        self.declare("topics", [], "topics to record (absolute, or relative to the node's namespace)",
                     dynamic=False)
        self.declare("output", "", "the .mcap file (or a directory) to record into; empty: "
                     "recording_<date>_<time>.mcap in the working directory", dynamic=False)
        self.declare("qos", "adaptive", "subscription QoS: adaptive (as rosbag2: reliable if every "
                     "publisher is), best_effort or reliable", choices=QOS_CHOICES, dynamic=False)
        self.declare("queue_depth", 10, "subscription history depth", integer_range=(1, 10000), dynamic=False)
        self.declare("compression", "zstd", "chunk compression", choices=COMPRESSIONS, dynamic=False)
        self.declare("chunk_size", 1024 * 1024, "uncompressed bytes per chunk",
                     integer_range=(1024, 1 << 30), dynamic=False)
        self.declare("flush_period", 1.0, "close a chunk at least this often (s; 0: only when full)",
                     float_range=(0.0, 3600.0), dynamic=False)
        self.declare("discovery_period", 0.2, "seconds between looks at the ROS graph for topics not "
                     "found yet", float_range=(0.01, 60.0), dynamic=False)

    # -- helpers ------------------------------------------------------------------------------------------
    def _absolute(self, topic: str) -> str:
        if topic.startswith("/"):
            return topic
        if topic.startswith("~"):
            base = self.get_fully_qualified_name()
            return base + topic[1:] if topic[1:].startswith("/") else f"{base}/{topic[1:]}"
        namespace = self.get_namespace().rstrip("/")
        return f"{namespace}/{topic}"

    def _subscription_qos(self, endpoints) -> QoSProfile:
        mode = self.value("qos")
        reliable = all(e.qos_profile.reliability == ReliabilityPolicy.RELIABLE for e in endpoints)
        transient = all(e.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for e in endpoints)
        if mode == "reliable":
            reliability = ReliabilityPolicy.RELIABLE
        elif mode == "best_effort":
            reliability = ReliabilityPolicy.BEST_EFFORT
        else:
            reliability = ReliabilityPolicy.RELIABLE if (endpoints and reliable) else ReliabilityPolicy.BEST_EFFORT
        durability = (DurabilityPolicy.TRANSIENT_LOCAL if endpoints and transient
                      else DurabilityPolicy.VOLATILE)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(self.value("queue_depth")),
                          reliability=reliability, durability=durability)

    # -- transitions --------------------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read and check the parameters.

        :return: SUCCESS -> "inactive"; FAILURE (no topics, a bad name) -> "unconfigured";
            ERROR or an exception -> "errorprocessing".
        """
        topics = [self._absolute(t.strip()) for t in self.value("topics") if t.strip()]
        if not topics:
            self.get_logger().error("configure: the 'topics' parameter is empty: nothing to record")
            return TransitionCallbackReturn.FAILURE
        self._topics = list(dict.fromkeys(topics))
        self.get_logger().info(f"configured to record {', '.join(self._topics)}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the file and start looking for the topics.

        :return: SUCCESS -> "active"; FAILURE (the file cannot be created) -> "inactive";
            ERROR or an exception -> "errorprocessing".
        """
        path = resolve_output_path(self.value("output"))
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            writer = BagWriter(path, compression=self.value("compression"), chunk_size=self.value("chunk_size"))
        except (BagError, OSError) as exc:
            self.report_error("open_failed", str(exc), level=ERROR)
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self._writer = writer
            self.output_path = path
            self._hardware_id = str(path)
            self._received = {topic: 0 for topic in self._topics}
            self._pending = list(self._topics)
        self.get_logger().info(f"recording into {path}")
        self._discovery_timer = self.create_timer(float(self.value("discovery_period")), self._discover)
        if self.value("flush_period") > 0:
            self._flush_timer = self.create_timer(float(self.value("flush_period")), self._flush)
        result = super().on_activate(state)
        self._discover()
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Unsubscribe and close the file (summary, statistics, indexes).

        :return: SUCCESS -> "inactive"; FAILURE -> "active"; ERROR or an exception -> "errorprocessing".
        """
        self._stop_recording()
        return super().on_deactivate(state)

    def release(self) -> None:
        """Close the file, drop subscriptions and timers and forget the configuration (idempotent)."""
        self._stop_recording()
        self._topics = []

    # -- recording ----------------------------------------------------------------------------------------
    def _discover(self) -> None:
        if not self.is_active and self.state_label != "activating":
            return
        with self._lock:
            pending = list(self._pending)
        if not pending:
            return
        types = dict(self.get_topic_names_and_types())
        for topic in pending:
            if topic not in types:
                continue
            endpoints = self.get_publishers_info_by_topic(topic)
            if not endpoints:
                continue  # known only from subscribers: wait for a publisher's QoS
            type_names = types[topic]
            if len(type_names) > 1:
                self.report_error("several_types", f"{topic} has types {type_names}; recording {type_names[0]}")
            type_name = type_names[0]
            try:
                msg_type = message_class(type_name)
            except DefinitionNotFoundError as exc:
                self.report_error("unknown_type", str(exc), level=ERROR)
                continue
            qos = self._subscription_qos(endpoints)
            with self._lock:
                if self._writer is None:
                    return
                try:
                    self._writer.add_topic(topic, type_name, [e.qos_profile for e in endpoints])
                except BagError as exc:
                    self.report_error("add_topic_failed", str(exc), level=ERROR)
                    continue
            # subscribed before it leaves 'pending': whoever sees waiting_for empty finds every subscription
            self._subscriptions_by_topic[topic] = self.create_subscription(
                msg_type, topic, self._make_callback(topic), qos, raw=True)
            with self._lock:
                self._pending.remove(topic)
            self.get_logger().info(
                f"recording {topic} [{type_name}] ({len(endpoints)} publisher(s), "
                f"{qos.reliability.name.lower()})")
        with self._lock:
            done = not self._pending
        if done and self._discovery_timer is not None:
            self._discovery_timer.cancel()

    def _make_callback(self, topic: str):
        def callback(data: bytes, info) -> None:  # two arguments: rclpy passes the message info
            if not self.is_active:
                return
            log_time = self.get_clock().now().nanoseconds
            # publish time = the publisher's source timestamp (as rosbag2 stores it), when the middleware gives one
            try:
                publish_time = int(info["source_timestamp"])
            except (KeyError, TypeError, ValueError):
                publish_time = 0
            with self._lock:
                if self._writer is None:
                    return
                try:
                    self._writer.write(topic, data, log_time, publish_time if publish_time > 0 else None)
                except (BagError, OSError) as exc:
                    self.report_error("write_failed", f"{topic}: {exc}", level=ERROR)
                    return
                self._received[topic] += 1

        return callback

    def _flush(self) -> None:
        with self._lock:
            if self._writer is not None:
                try:
                    self._writer.flush()
                except OSError as exc:
                    self.report_error("write_failed", str(exc), level=ERROR)

    def _stop_recording(self) -> None:
        for timer_name in ("_discovery_timer", "_flush_timer"):
            timer = getattr(self, timer_name)
            setattr(self, timer_name, None)
            if timer is not None:
                try:
                    self.destroy_timer(timer)
                except Exception:
                    pass
        subscriptions, self._subscriptions_by_topic = self._subscriptions_by_topic, {}
        for subscription in subscriptions.values():
            try:
                self.destroy_subscription(subscription)
            except Exception:
                pass
        with self._lock:
            writer, self._writer = self._writer, None
            if writer is not None:
                try:
                    writer.close()
                except Exception as exc:
                    self.report_error("close_failed", f"{writer.path}: {exc}", level=ERROR)
                self.last_output = writer.path
                counts = ", ".join(f"{t}: {n}" for t, n in writer.counts.items()) or "no topics found"
                try:
                    self.get_logger().info(f"closed {writer.path}: {writer.message_count} messages ({counts})")
                except Exception:
                    pass
            self.output_path = None

    def diagnostics_values(self) -> dict[str, str]:
        with self._lock:
            values = {"output": str(self.output_path or self.last_output or "")}
            values.update({f"messages.{topic}": str(n) for topic, n in self._received.items()})
            values["waiting_for"] = ", ".join(self._pending)
        return values


def main(argv=None) -> int:
    from noise_shadow_ros.ros.runner import run_node

    return run_node(BagRecorderNode, argv)


if __name__ == "__main__":
    sys.exit(main())
