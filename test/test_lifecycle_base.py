"""LifecycleBase: driven from another node through ~/change_state, ~/get_state and ~/set_parameters.

Each test has its own rclpy.Context (so tests cannot disturb each other) and a MultiThreadedExecutor that
spins the node under test and a test client node in a background thread.
"""
from __future__ import annotations

import threading
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from noise_shadow_ros.ros.lifecycle_base import OK, WARN, LifecycleBase


class RosHarness:
    """A context, an executor spinning in a thread, a client node, and helpers to call services."""

    def __init__(self, single_threaded: bool = True):
        self.context = Context()
        rclpy.init(context=self.context)
        # single_threaded (the default): the executor the console scripts run (runner.py). rclpy's
        # MultiThreadedExecutor spins its wait loop busily (ros2/rclpy#1452), which starves other Python threads
        # of the GIL: the bag player's thread woke up to 0.3 s late under it on a quiet machine
        self.executor = (SingleThreadedExecutor(context=self.context) if single_threaded
                         else MultiThreadedExecutor(num_threads=3, context=self.context))
        self.nodes: list = []
        self.client = self.add(Node("test_client", context=self.context))
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # context shut down at teardown
            pass

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def call(self, service_type, name, request, timeout=10.0):
        client = self.client.create_client(service_type, name)
        try:
            assert client.wait_for_service(timeout_sec=timeout), f"service {name} did not appear"
            future = client.call_async(request)
            deadline = time.monotonic() + timeout
            while not future.done():
                assert time.monotonic() < deadline, f"service {name} did not answer in {timeout} s"
                time.sleep(0.005)
            return future.result()
        finally:
            self.client.destroy_client(client)

    def change_state(self, node_name, transition_id) -> bool:
        request = ChangeState.Request()
        request.transition.id = transition_id
        return self.call(ChangeState, f"/{node_name}/change_state", request).success

    def get_state(self, node_name) -> str:
        return self.call(GetState, f"/{node_name}/get_state", GetState.Request()).current_state.label

    def set_parameters(self, node_name, *parameters):
        request = SetParameters.Request()
        request.parameters = [p.to_parameter_msg() for p in parameters]
        return self.call(SetParameters, f"/{node_name}/set_parameters", request).results

    def wait_for(self, predicate, timeout=5.0, what="condition"):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            time.sleep(0.01)

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        for node in self.nodes:
            finish = getattr(node, "finish", None)
            if callable(finish):
                finish()
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5.0)


@pytest.fixture
def ros():
    harness = RosHarness()
    yield harness
    harness.close()


class DemoNode(LifecycleBase):
    """A small node on the base: a lifecycle publisher and a timer that publishes only when active."""

    def __init__(self, **kwargs):
        self.ticks_while_inactive: int = 0
        self.released: int = 0
        self._publisher = None
        self._timer = None
        super().__init__("demo", task="testing", hardware_id="camera-123", diagnostics_period=0.1, **kwargs)
        self.declare("gain", 1.5, "a gain", float_range=(0.0, 10.0))
        self.declare("count", 3, "a count", integer_range=(1, 5))
        self.declare("mode", "fast", "a mode", choices=("fast", "slow"))
        self.declare("topics", [], "topics to use", dynamic=False)
        self.declare("label", "ok", "a label without spaces")

    def validate_parameter(self, name, value):
        if name == "label" and " " in value:
            return "must not contain spaces"
        return None

    def on_configure(self, state):
        """Create the publisher and timer.

        :return: SUCCESS -> "inactive"; FAILURE -> "unconfigured"; ERROR -> "errorprocessing".
        """
        self._publisher = self.create_lifecycle_publisher(String, "demo_out", 10)
        self._timer = self.create_timer(0.02, self._tick)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        return super().on_activate(state)

    def on_deactivate(self, state):
        return super().on_deactivate(state)

    def _tick(self):
        if not self.is_active:
            self.ticks_while_inactive += 1
            return
        self._publisher.publish(String(data=f"gain {self.value('gain')}"))

    def on_cleanup(self, state):
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def release(self):
        self.released += 1
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        if self._publisher is not None:
            self.destroy_lifecycle_publisher(self._publisher)
            self._publisher = None

    def diagnostics_values(self):
        return {"gain": f"{self.value('gain'):.2f}"}


def test_transitions_through_services_gate_the_publisher(ros):
    node = ros.add(DemoNode(context=ros.context))
    received = []
    ros.client.create_subscription(String, "demo_out", lambda m: received.append(m.data), 10)
    assert ros.get_state("demo") == "unconfigured"
    assert ros.change_state("demo", Transition.TRANSITION_CONFIGURE)
    assert ros.get_state("demo") == "inactive" and not node.is_active and node.is_configured
    ros.wait_for(lambda: node.ticks_while_inactive >= 3, what="timer ticks while inactive")
    assert received == []
    assert ros.change_state("demo", Transition.TRANSITION_ACTIVATE)
    assert ros.get_state("demo") == "active" and node.is_active
    ros.wait_for(lambda: len(received) >= 3, what="messages while active")
    assert received[0] == "gain 1.5"
    assert ros.change_state("demo", Transition.TRANSITION_DEACTIVATE)
    assert ros.get_state("demo") == "inactive"
    time.sleep(0.1)
    count = len(received)
    time.sleep(0.2)
    assert len(received) == count  # nothing while inactive
    assert not ros.change_state("demo", Transition.TRANSITION_DEACTIVATE)  # not a valid transition now
    assert ros.change_state("demo", Transition.TRANSITION_CLEANUP)
    assert ros.get_state("demo") == "unconfigured" and node.released == 1


def test_parameters_are_validated_with_reasons(ros):
    ros.add(DemoNode(context=ros.context))
    ok = ros.set_parameters("demo", Parameter("gain", value=2.5))
    assert ok[0].successful
    out_of_range = ros.set_parameters("demo", Parameter("gain", value=11.0))
    assert not out_of_range[0].successful
    bad_type = ros.set_parameters("demo", Parameter("count", value="three"))
    assert not bad_type[0].successful
    bad_choice = ros.set_parameters("demo", Parameter("mode", value="medium"))
    assert not bad_choice[0].successful and "fast, slow" in bad_choice[0].reason
    hook = ros.set_parameters("demo", Parameter("label", value="has space"))
    assert not hook[0].successful and "spaces" in hook[0].reason
    read_only = ros.set_parameters("demo", Parameter("autostart", value=True))
    assert not read_only[0].successful
    # dynamic=False: accepted while unconfigured, refused once configured
    assert ros.set_parameters("demo", Parameter("topics", value=["/a"]))[0].successful
    assert ros.change_state("demo", Transition.TRANSITION_CONFIGURE)
    refused = ros.set_parameters("demo", Parameter("topics", value=["/b"]))
    assert not refused[0].successful and "configure" in refused[0].reason


def test_declared_values_overrides_and_empty_arrays(ros):
    node = ros.add(DemoNode(context=ros.context, parameter_overrides=[
        Parameter("gain", value=2), Parameter("topics", value=["/x", "/y"])]))
    assert node.value("gain") == 2.0 and isinstance(node.value("gain"), float)  # integer for a float
    assert node.value("topics") == ["/x", "/y"]
    plain = DemoNode(context=ros.context, namespace="other")
    try:
        assert plain.value("topics") == [] and plain.value("count") == 3 and plain.value("mode") == "fast"
    finally:
        plain.destroy_node()
    with pytest.raises(Exception, match="medium"):
        DemoNode(context=ros.context, namespace="bad", parameter_overrides=[Parameter("mode", value="medium")])


def test_diagnostics_and_report_error(ros):
    node = ros.add(DemoNode(context=ros.context))
    statuses = []
    ros.client.create_subscription(DiagnosticArray, "/diagnostics",
                                   lambda m: statuses.extend(s for s in m.status if s.name == "demo: testing"), 10)
    time.sleep(0.4)
    assert statuses == []  # unconfigured: silent
    assert ros.change_state("demo", Transition.TRANSITION_CONFIGURE)
    ros.wait_for(lambda: len(statuses) >= 1, what="a diagnostics status")
    first = statuses[-1]
    assert first.hardware_id == "camera-123" and first.level == OK
    values = {kv.key: kv.value for kv in first.values}
    assert values["state"] == "inactive" and values["gain"] == "1.50"
    assert node.report_error("dropped_frame", "frame 7 arrived late") == 1
    assert node.report_error("dropped_frame", "frame 8 arrived late") == 2
    n = len(statuses)
    ros.wait_for(lambda: len(statuses) > n, what="the next status")
    warned = statuses[n]
    assert warned.level == WARN and "frame 8" in warned.message
    assert {kv.key: kv.value for kv in warned.values}["errors.dropped_frame"] == "2"
    n = len(statuses)
    ros.wait_for(lambda: len(statuses) > n, what="the status after")
    assert statuses[n].level == OK  # no new errors since the last report


def test_report_error_logs_once_per_cause(ros):
    node = ros.add(DemoNode(context=ros.context))
    logged = []

    class Logger:
        def warning(self, text):
            logged.append(text)

        error = warning

    node.get_logger = lambda: Logger()
    for i in range(5):
        node.report_error("a", f"first kind {i}")
    node.report_error("b", "second kind")
    assert len(logged) == 2 and "first kind 0" in logged[0] and "second kind" in logged[1]
    assert node.error_counts == {"a": 5, "b": 1}


def test_autostart_configures_and_activates(ros):
    node = ros.add(DemoNode(context=ros.context, parameter_overrides=[Parameter("autostart", value=True)]))
    ros.wait_for(lambda: node.is_active, what="autostart")
    assert ros.get_state("demo") == "active"


def test_finish_deactivates_and_shuts_down(ros):
    node = ros.add(DemoNode(context=ros.context))
    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    node.finish()
    assert node.state_label == "finalized" and node.released >= 1
    node.finish()  # idempotent


def test_finish_releases_even_after_the_context_is_gone():
    context = Context()
    rclpy.init(context=context)
    node = DemoNode(context=context)
    node.trigger_configure()
    node.trigger_activate()
    rclpy.shutdown(context=context)  # what Ctrl-C does before run_node calls finish()
    node.finish()
    assert node.released >= 1
    node.destroy_node()


def test_report_error_at_warning_then_error_severity_with_the_real_logger(ros):
    """rclpy refuses to log from one call site at two severities; report_error must cope with both."""
    from noise_shadow_ros.ros.lifecycle_base import ERROR, WARN

    node = ros.add(DemoNode(context=ros.context))
    assert node.report_error("late", "a warning", level=WARN) == 1
    assert node.report_error("broken", "an error", level=ERROR) == 1
    assert node.error_counts == {"late": 1, "broken": 1}
