"""``detection_node``: shadow-aware, noise-limited scene-change detection on a live image topic (thesis ch. 4-5).

A lifecycle node (``rclpy.lifecycle``) around the core's detection session
(:mod:`noise_shadow_ros.core.detect.session`). A frame's way is ROS -> core -> ROS: the message becomes an array
(:func:`~noise_shadow_ros.ros.detection_outputs.input_to_rgb`), the session decides the labels (reference or
warm-up, skip causes, detection), and :mod:`noise_shadow_ros.ros.detection_outputs` builds the messages, the
very code offline replay (:func:`noise_shadow_ros.ros.replay.replay_bag`) runs, so the outputs are bit-identical to
the replay's and to calling the core on the same frames.

Calibration sources (parameter ``calibration_source``)
-----------------------------------------------------
``lab`` (default)
    a noise profile and an illuminant profile (a parameter set ``profile``, or ``noise_profile`` +
    ``illuminant_profile``); the reference is ``reference_image`` or the mean of the first ``reference_frames``
    frames.
``scene``
    no chart, no lab: the camera's ``transfer`` (``linear``, ``srgb``, ``gamma:G``, ``lut:FILE``), a warm-up on
    the first ``warmup_frames`` frames (scene noise, the temporal-median reference, shadow lines learned from the
    scene), then detection that keeps learning (self-updating shadow-free background, shadow lines, noise
    curves). ``/diagnostics`` says where learning stands (``learning``: warming up n/N or learning;
    ``noise_bins_filled``, ``shadow_lines_learned``, ``last_noise_refresh``, ``gain``). ``~/save_calibration``
    writes the learned noise and illuminant profiles (``scene-estimated``) and the state into
    ``save_calibration_to``; ``calibration_state`` pointing at such a folder resumes without a warm-up.

Lifecycle
---------
``configure``
    lab: loads and validates the profiles (a parameter set ``profile``, or ``noise_profile`` + ``illuminant_profile``),
    checks that both belong to one camera, builds the detector, reads ``reference_image`` if given, creates
    the publishers; scene: reads ``roi_mask``, the transfer and ``calibration_state`` if given. Failure (a missing
    or invalid profile or state, a bad parameter) leaves the node unconfigured and logs the reason.
``activate``
    subscribes to the image topic, starts the recorder (``record``), and starts a reference from the first
    ``reference_frames`` frames unless ``reference_image`` gave one.
``deactivate``
    unsubscribes (nothing is processed while inactive) and closes the recording.
``cleanup`` / ``shutdown``
    drop the detector, the reference and the publishers.

Under nav2's ``lifecycle_manager`` list ``detection_node`` in ``node_names`` and set ``bond_timeout: 0.0``
(the node offers no bond: the bond library is not available to Python nodes here), for example::

    lifecycle_manager_detection:
      ros__parameters:
        node_names: [detection_node]
        autostart: true
        bond_timeout: 0.0

Without a manager, ``autostart:=true`` configures and activates the node at start-up.

Topics
------
subscribes ``image_raw`` (``sensor_msgs/Image``), or with ``compressed:=true`` ``image_raw/compressed``
(``sensor_msgs/CompressedImage``, JPEG or PNG as image_transport writes them, decoded with OpenCV; a frame that
does not decode is skipped with its cause) (parameter ``image_topic``; remappable; QoS ``qos``, default ``best_available``, which
matches reliable and best-effort publishers whichever starts first, and is reliable for a reliable camera: see
:class:`~noise_shadow_ros.ros.parameters.ImageSubscription`). Encodings: anything :func:`~noise_shadow_ros.ros.image_conversion.
image_to_rgb` turns into RGB (``rgb8``, ``bgr8``, ``rgb16``, ``bayer_*``, ...); monochrome images carry no band
ratios and are skipped. ``roi_mask`` (an image, non-zero = watched, CDnet's ``ROI.bmp``): outside it nothing is
labelled change or shadow, nothing is learned, and the statistics count only the pixels inside.

publishes, each with the input's header, only while someone subscribes (or the node records):

=========================  =================================================================================
``~/labels``               mono8: 0 unchanged, 50 shadow, 170 unknown (no decision possible), 255 scene change
``~/change_mask``          mono8: 255 where scene change
``~/shadow_mask``          mono8: 255 where shadow
``~/shadow_free``          the input's encoding: the reference pixel where shadow, the input elsewhere (4.20)
``~/overlay``              rgb8: the input with scene change tinted red and shadow blue (for rviz / Foxglove);
                           built only while someone subscribes
``~/frame_stats``          ``diagnostic_msgs/DiagnosticStatus``: ``name`` the node, ``message`` the input stamp
                           (``sec.nanosec``), ``hardware_id`` the frame id, ``values`` the detector's statistics
                           (``fraction_change``, ``fraction_shadow``, ``time_total_ms``, ...), ``latency_ms``
                           (input stamp to publication) and where the frame's time went (ms): ``wait_ms``
                           (stamp to callback: transport, queue), ``input_ms`` (decoding, conversion),
                           ``session_ms`` (the core), ``outputs_ms`` (output messages), ``node_ms`` (callback
                           to publication)
``/diagnostics``           ~1 Hz: state, received / processed / skipped / lost frames, rate, latency (median,
                           p99), the parameter set and profiles, the detection settings, errors per cause
=========================  =================================================================================

Services
--------
``~/set_reference`` (``std_srvs/Trigger``): take a new reference from the next ``reference_frames`` frames
(while collecting, frames are still processed against the old reference, if there is one; in the scene
calibration the shadow-free background is re-initialised from their median, the learned noise and lines kept).
``~/save_calibration`` (``std_srvs/Trigger``, scene calibration): write what has been learned (atomically).
The standard lifecycle services ``~/change_state``, ``~/get_state``, ``~/get_available_transitions``.

Parameters
----------
See :data:`PARAMETERS` (the ``config/detection.yaml`` file lists them with their defaults). ``method``,
``confidence``, ``change_confidence``, ``postfilter``, ``change_test``, ``change_min_area``, ``lines`` and
``reference_frames`` may be changed at run time (``ros2 param set``); a bad value is rejected with a reason.
The others are read at configure (change them while unconfigured). A parameter set's detection settings are the
defaults of these parameters; a value in a params file or on the command line wins over the set. A different
set chosen later (``profile`` changed while unconfigured) brings its detection settings at the next configure.

Bad input (a frame of another size than the reference, an unsupported encoding, a frame whose bit depth is not
the profiles' camera's) never stops the node: the frame is skipped, ``/diagnostics`` counts it per cause, and
the log says it once per cause.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Optional

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.publisher import Publisher
from sensor_msgs.msg import CompressedImage, Image
from std_srvs.srv import Trigger

from noise_shadow_ros.core import parameter_sets
from noise_shadow_ros.core.detect.parameters import RULES
from noise_shadow_ros.core.detect.session import DetectionConfig, FrameSkipped, detection_defaults, open_session
from noise_shadow_ros.ros.detection_outputs import (
    OUTPUTS,
    OVERLAY,
    frame_stats_status,
    input_to_rgb,
    output_images,
    overlay_image,
    stamp_ns,
)
from noise_shadow_ros.ros.lifecycle_base import LifecycleBase
from noise_shadow_ros.ros.parameters import ImageSubscription, RollingWindow, declare_image_input

__all__ = ["DetectionNode", "main", "PARAMETERS", "OUTPUTS"]

NODE_NAME = "detection_node"

#: Parameters that change the detector at run time (the others are read at configure).
RUNTIME_PARAMETERS = tuple(name for name, rule in RULES.items() if rule.runtime)

#: The detection parameters read at configure (the others of :data:`~noise_shadow_ros.core.detect.parameters.RULES`
#: are run-time), besides the ROS ones.
_CONFIGURE_PARAMETERS = ("calibration_source", "profile", "noise_profile", "illuminant_profile", "reference_image",
                         "transfer", "warmup_frames", "calibration_state", "save_calibration_to", "roi_mask",
                         "decision_steps")

#: name -> description for the README's node reference (the detection ones from the core's rules).
PARAMETERS = {
    "autostart": "configure and activate at start-up (for use without a lifecycle manager)",
    "image_topic": "input image topic (default image_raw, with compressed:=true image_raw/compressed)",
    "compressed": "subscribe to sensor_msgs/CompressedImage (JPEG / PNG) instead of sensor_msgs/Image",
    "qos": "image subscription QoS: best_available (default), best_effort, sensor_data, reliable",
    "qos_depth": "image subscription history depth",
    "output_qos": "QoS of the output publishers",
    "output_qos_depth": "history depth of the output publishers (1-1000): messages a slow reader may lag behind",
    **{name: rule.description for name, rule in RULES.items()},
    "record": "MCAP file that records the node's input and outputs while active; empty: off",
}


def _fmt(value: float, digits: int = 2) -> str:
    return "nan" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


class DetectionNode(LifecycleBase):
    """The detection lifecycle node (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        self._set: Optional[parameter_sets.ParameterSet] = None
        self._set_error: Optional[str] = None
        self._defaults_from: str = ""
        self._noise = None
        self._illuminant = None
        self._session = None
        self._noise_path: str = ""
        self._illuminant_path: str = ""
        self._reference_from_file: bool = False
        self._subscription: Optional[ImageSubscription] = None
        self._output_publishers: dict[str, Publisher] = {}
        self._overlay_publisher: Optional[Publisher] = None
        self._stats_publisher: Optional[Publisher] = None
        self._reference_service = None
        self._save_service = None
        self._saved_to: str = ""
        self._recorder = None
        self._record_index: int = 0
        self._input_topic: str = ""
        self._camera: dict = {}
        self._counts = {"received": 0, "processed": 0, "skipped": 0, "lost": 0, "reference": 0}
        self._processed_window = RollingWindow(5.0)
        self._latency_window = RollingWindow(5.0)
        self._process_window = RollingWindow(5.0)
        super().__init__(node_name, task="scene-change detection", **kwargs)
        self._declare_parameters()
        self._reference_service = self.create_service(Trigger, "~/set_reference", self._on_set_reference)
        self._save_service = self.create_service(Trigger, "~/save_calibration", self._on_save_calibration)

    # -- parameters ---------------------------------------------------------------------------------------
    def _declare_rule(self, name: str, default: Any, *, dynamic: bool) -> Any:
        """Declare a detection parameter from its rule in the core (description, range, choices)."""
        rule = RULES[name]
        ranges: dict = {}
        if rule.kind is float and (rule.low is not None or rule.high is not None):
            # the descriptor bounds from 0; the rule (validate_parameter) says what is allowed above it
            ranges["float_range"] = (0.0 if rule.low is not None and rule.low >= 0 else rule.low, rule.high)
        elif rule.kind is int and (rule.low is not None or rule.high is not None):
            ranges["integer_range"] = (rule.low, rule.high)
        if rule.choices is not None:
            ranges["choices"] = rule.choices
        return self.declare(name, default, rule.description, dynamic=dynamic, **ranges)

    def _declare_parameters(self) -> None:
        compressed = self.declare("compressed", False, PARAMETERS["compressed"], dynamic=False)
        declare_image_input(self, topic="image_raw/compressed" if compressed else "image_raw")
        self.declare("output_qos", "reliable", "QoS of the output publishers",
                     choices=("best_available", "sensor_data", "reliable", "best_effort"), dynamic=False)
        self.declare("output_qos_depth", 10, PARAMETERS["output_qos_depth"], integer_range=(1, 1000), dynamic=False)
        source = self._declare_rule("calibration_source", RULES["calibration_source"].default, dynamic=False)
        profile = self._declare_rule("profile", "", dynamic=False)
        for name in ("noise_profile", "illuminant_profile"):
            self._declare_rule(name, "", dynamic=False)
        # A parameter set's detection settings are these parameters' defaults (without a set: the calibration
        # source's own); params files and -p win.
        self._defaults_from = profile
        if profile:
            try:
                self._set = parameter_sets.load_parameter_set(profile, methods=self._methods())
            except Exception as exc:  # any bad set (ProfileError, OSError, ...): the node starts, configure fails
                self._set_error = str(exc)
                self.get_logger().error(f"parameter set {profile!r}: {exc} (configure will fail)")
        defaults = detection_defaults(source, self._set)
        defaults["change_confidence"] = defaults["change_confidence"] or 0.0
        for name in ("method", "confidence", "change_confidence", "lines", "postfilter", "change_test",
                     "change_min_area"):
            self._declare_rule(name, defaults[name], dynamic=True)
        self._declare_rule("reference_frames", RULES["reference_frames"].default, dynamic=True)
        for name in _CONFIGURE_PARAMETERS[4:]:
            self._declare_rule(name, RULES[name].default, dynamic=False)
        self.declare("record", "", PARAMETERS["record"], dynamic=False)

    @staticmethod
    def _methods():
        from noise_shadow_ros.core.detect import SHADOW_CLASSIFIERS

        return sorted(SHADOW_CLASSIFIERS)

    def validate_parameter(self, name: str, value: Any) -> Optional[str]:
        """The core's rule of each detection parameter (:mod:`noise_shadow_ros.core.detect.parameters`)."""
        rule = RULES.get(name)
        if rule is None:
            return None
        try:
            rule.check(value)
        except ValueError as exc:
            return str(exc).split(": ", 1)[-1]
        return None

    def _settings(self) -> dict:
        """The detector's settings now (without ``reference_frames``, which applies from the next reference)."""
        change = self.value("change_confidence")
        return {"method": self.value("method"), "confidence": self.value("confidence"),
                "change_confidence": change if change > 0 else None, "postfilter": self.value("postfilter"),
                "change_test": self.value("change_test"), "change_min_area": self.value("change_min_area"),
                "lines": self.value("lines")}

    @property
    def _scene(self) -> bool:
        return self.value("calibration_source") == "scene"

    # -- configure / cleanup ------------------------------------------------------------------------------
    def _load_profiles(self) -> None:
        name = self.value("profile")
        # Read the set again: the file may have been fixed since start-up.
        self._set = parameter_sets.load_parameter_set(name, methods=self._methods()) if name else None
        if name and name != self._defaults_from:
            # Another set than the one the parameters' defaults came from (changed while unconfigured): its
            # detection settings replace the current ones.
            self._apply_settings(self._set.detection)
            self._defaults_from = name
        if self._scene:
            self._camera = {}
            # the camera is known by its topic, resolved (/pole7/camera/image_raw: tells cameras in namespaces apart)
            try:
                self._hardware_id = self.resolve_topic_name(self.value("image_topic"))
            except Exception:  # an invalid name: the subscription will say so at activate
                self._hardware_id = self.value("image_topic")
            return
        config = self._config()
        self._noise, self._illuminant = config.load_profiles()
        self._camera = dict(self._noise.camera)
        self._noise_path, self._illuminant_path = str(config.noise_profile), str(config.illuminant_profile)
        self._hardware_id = str(self._camera.get("name", ""))

    def _apply_settings(self, settings: parameter_sets.DetectionSettings) -> None:
        from rclpy.parameter import Parameter

        values = settings.to_document()
        values["change_confidence"] = values["change_confidence"] or 0.0
        results = self.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        failed = [f"{k}: {r.reason}" for k, r in zip(values, results) if not r.successful]
        if failed:
            raise ValueError(f"parameter set {settings!r} has settings this node refuses: {failed}")
        self.get_logger().info(f"detection settings from parameter set {self.value('profile')!r}: {values}")

    def _config(self) -> DetectionConfig:
        """The node's parameters through the core's rules (the same as offline replay's params file)."""
        names = [n for n in RULES if n not in RUNTIME_PARAMETERS or n == "reference_frames"]
        parameters = {name: self.value(name) for name in names}
        parameters.update(self._settings())
        parameters["change_confidence"] = self.value("change_confidence")
        parameters["image_topic"] = self.value("image_topic")
        parameters["compressed"] = self.value("compressed")
        return DetectionConfig.from_parameters(parameters)

    def _new_session(self):
        """The frame path (:func:`~noise_shadow_ros.core.detect.session.open_session`) with the current settings;
        it reads ``reference_image``, ``roi_mask`` and ``calibration_state`` if given."""
        return open_session(self._config(), self._noise, self._illuminant, camera=self._camera)

    def _warm_up_kernels(self) -> None:
        """Compile (first run after an install, about 8 s) or load (about 0.4 s) the detector's compiled
        kernels once per process, and say so when it is slow enough to be noticed."""
        from noise_shadow_ros.core.detect import kernels

        cached, folder = kernels.cache_location()
        if cached is False and not kernels._WARM["done"]:
            self.get_logger().info(f"compiling the detection kernels (first start after an install or update: "
                                   f"15 s or more; cached in {folder} for later starts)")
        seconds = kernels.warm_up()
        if seconds is not None and seconds >= 2.0:
            self.get_logger().info(f"detection kernels compiled in {seconds:.1f} s (cached for later starts)")

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Lab: load and check the profiles, build the detector, read the reference image; scene: read the
        transfer, ``roi_mask`` and ``calibration_state``; both: create the publishers.

        :return: SUCCESS -> "inactive"; FAILURE (bad profile, state or parameter, logged) -> "unconfigured";
            an exception -> "errorprocessing".
        """
        from noise_shadow_ros.ros.qos import qos_from_name

        try:
            self._load_profiles()
            if not self._scene:
                self._warm_up_kernels()
            self._session = self._new_session()
            self._reference_from_file = bool(self.value("reference_image")) and not self._scene
        except Exception as exc:  # ProfileError, ValueError, OSError: say why and stay unconfigured
            self.get_logger().error(f"configure failed: {exc}")
            self._release_state()
            return TransitionCallbackReturn.FAILURE
        qos = qos_from_name(self.value("output_qos"), int(self.value("output_qos_depth")))
        self._output_publishers = {name: self.create_lifecycle_publisher(Image, f"~/{name}", qos) for name in OUTPUTS}
        self._overlay_publisher = self.create_lifecycle_publisher(Image, f"~/{OVERLAY}", qos)
        self._stats_publisher = self.create_lifecycle_publisher(DiagnosticStatus, "~/frame_stats", 10)
        method, confidence = self.value("method"), self.value("confidence")
        roi = f", roi_mask {self.value('roi_mask')}" if self.value("roi_mask") else ""
        if self._scene:
            session = self._session
            start = (session.reference_source if session.calibrated
                     else f"a warm-up on the first {self.value('warmup_frames')} frames after activation")
            self.get_logger().info(
                f"configured: scene calibration, transfer {session.transfer.name}, confidence {confidence:g}, "
                f"change confidence {self.value('change_confidence'):g}, {start}{roi}")
            return TransitionCallbackReturn.SUCCESS
        set_name = self._set.name if self._set else "(none)"
        if self._reference_from_file:
            reference = self._session.reference_source
        else:
            reference = f"the first {self.value('reference_frames')} frames after activation"
        self.get_logger().info(
            f"configured: parameter set {set_name}, noise profile {self._noise_path}, illuminant "
            f"'{self._illuminant.illumination}' ({self._illuminant_path}), method {method}, confidence "
            f"{confidence:g}, reference {reference}{roi}")
        return TransitionCallbackReturn.SUCCESS

    def _release_state(self) -> None:
        self._noise = None
        self._illuminant = None
        self._session = None
        self._reference_from_file = False

    def _destroy_publishers(self) -> None:
        extra = [p for p in (self._overlay_publisher, self._stats_publisher) if p is not None]
        for publisher in list(self._output_publishers.values()) + extra:
            try:
                self.destroy_publisher(publisher)
            except Exception:
                pass
        self._output_publishers = {}
        self._overlay_publisher = None
        self._stats_publisher = None

    def release(self) -> None:
        self._stop_processing()
        self._destroy_publishers()
        self._release_state()

    # -- activate / deactivate ----------------------------------------------------------------------------
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Subscribe to the images, open the recording, start a reference unless one was loaded.

        :return: SUCCESS -> "active"; FAILURE (the recording cannot be created, logged) -> "inactive".
        """
        try:
            self._open_recorder()
        except Exception as exc:
            self.get_logger().error(f"activate failed: cannot record to {self.value('record')!r}: {exc}")
            return TransitionCallbackReturn.FAILURE
        for key in self._counts:
            self._counts[key] = 0
        self._processed_window.clear()
        self._latency_window.clear()
        self._process_window.clear()
        if not self._reference_from_file and not self._scene:  # the scene calibration keeps what it learned
            self._start_reference()
        message_type = CompressedImage if self.value("compressed") else Image
        self._subscription = ImageSubscription(self, message_type, self.value("image_topic"), self._on_image,
                                               self.value("qos"), self.value("qos_depth"),
                                               event_callbacks=self._event_callbacks())
        self._input_topic = self._subscription.topic_name
        result = super().on_activate(state)
        self.get_logger().info(f"active: detecting on {self._input_topic}")
        return result

    def _event_callbacks(self):
        """Count messages lost in transport (the ``message_lost`` event) where this rclpy offers it."""
        try:
            from rclpy.event_handler import SubscriptionEventCallbacks  # Iron and later
        except ImportError:  # Humble
            from rclpy.qos_event import SubscriptionEventCallbacks
        try:
            return SubscriptionEventCallbacks(message_lost=self._on_message_lost)
        except TypeError:
            return None

    def _on_message_lost(self, info) -> None:
        lost = int(getattr(info, "total_count_change", 1))
        self._counts["lost"] += lost
        self.report_error("messages_lost", f"{lost} image(s) lost in transport (total {self._counts['lost']})")

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Unsubscribe (no frame is processed while inactive) and close the recording.

        :return: SUCCESS -> "inactive".
        """
        self._stop_processing()
        self.get_logger().info(
            f"inactive: {self._counts['processed']} frames processed, {self._counts['skipped']} skipped")
        return super().on_deactivate(state)

    def _stop_processing(self) -> None:
        if self._subscription is not None:
            self._subscription.destroy()
            self._subscription = None
        if self._recorder is not None:
            recorder, self._recorder = self._recorder, None
            try:
                recorder.close()
                self.get_logger().info(f"recording closed: {recorder.path} ({recorder.message_count} messages)")
            except Exception as exc:
                self.get_logger().error(f"closing the recording {recorder.path} failed: {exc}")

    def _open_recorder(self) -> None:
        path = self.value("record")
        if not path:
            return
        from noise_shadow_ros.ros.bag import BagWriter

        path = Path(path)
        if self._record_index > 0:  # a later activation does not overwrite the first recording
            path = path.with_name(f"{path.stem}.{self._record_index}{path.suffix or '.mcap'}")
        self._recorder = BagWriter(path, overwrite=True)
        self._record_index += 1
        self.get_logger().info(f"recording input and outputs to {path}")

    # -- reference ----------------------------------------------------------------------------------------
    def _start_reference(self) -> int:
        return self._session.start_reference(int(self.value("reference_frames")))

    def _on_set_reference(self, request, response):
        if self.is_active and self._scene and not self._session.calibrated:
            response.success = True
            response.message = (f"warming up: the reference comes from the warm-up "
                                f"({self._session.start_reference()} frames to go)")
        elif self.is_active:
            n = self._start_reference()
            response.success = True
            response.message = f"taking a new reference from the next {n} frames"
        elif self.is_configured:
            self._reference_from_file = False
            response.success = True
            response.message = (f"the node is inactive: the reference will be taken from the first "
                                f"{self.value('reference_frames')} frames after activation")
        else:
            response.success = False
            response.message = f"the node is {self.state_label}: configure and activate it first"
        return response

    def _on_save_calibration(self, request, response):
        """``~/save_calibration``: write the scene calibration's learned profiles and state (atomically)."""
        if self._session is None or not self._scene:
            response.success = False
            response.message = (f"nothing to save: the node is {self.state_label}" if self._session is None else
                                "nothing to save: calibration_source is lab (the profiles are the calibration)")
            return response
        folder = self.value("save_calibration_to") or self.value("calibration_state") or "scene_calibration"
        try:
            written = self._session.save(folder, camera=self._camera_identity())
        except (ValueError, OSError) as exc:
            response.success = False
            response.message = f"not saved: {exc}"
            return response
        self._saved_to = str(folder)
        response.success = True
        response.message = f"saved to {folder}: " + ", ".join(sorted(p.name for p in written.values()))
        self.get_logger().info(response.message)
        return response

    def _camera_identity(self) -> dict:
        from noise_shadow_ros.core.profile_io import camera_identity

        return camera_identity(self.get_fully_qualified_name() + ":" + str(self._input_topic or "camera"))

    def _sync_detector(self) -> None:
        """Apply run-time parameter changes (accepted by the parameter callback) before the next frame."""
        settings = self._settings()
        if not self._session.apply_settings(**settings):
            return
        change = settings["change_confidence"]
        self.get_logger().info(
            f"detection settings now: method {settings['method']}, confidence {settings['confidence']:g}, change "
            f"confidence {change if change is not None else settings['confidence']:g}, lines {settings['lines']}, "
            f"postfilter {settings['postfilter']}, change_test {settings['change_test']}, change_min_area "
            f"{settings['change_min_area']}")

    # -- frames -------------------------------------------------------------------------------------------
    def _on_image(self, msg) -> None:
        if not self.is_active or self._session is None:
            return
        try:
            self._handle(msg)
        except Exception as exc:  # never let one frame stop the node
            self._skip("internal_error", f"{type(exc).__name__}: {exc}")

    def _handle(self, msg) -> None:
        """One frame through the shared frame path (:meth:`DetectionSession.add`), then publish."""
        received = time.monotonic()
        # the input's stamp to this callback: transport and the wait in the subscription's queue and executor
        waited_ms = (self.get_clock().now().nanoseconds - stamp_ns(msg.header)) / 1e6
        self._counts["received"] += 1
        from noise_shadow_ros.ros.image_conversion import skip_cause

        try:
            rgb, encoding = input_to_rgb(msg)
        except ValueError as exc:
            self._skip(skip_cause(exc), str(exc))
            return
        converted = time.monotonic()
        session = self._session
        self._sync_detector()
        collecting = session.collecting_reference
        try:
            result = session.add(rgb, encoding)
        except FrameSkipped as exc:
            if exc.result is not None:  # processed against the old reference, refused by the new one
                self._publish(msg, rgb, encoding, exc.result, received, (waited_ms, converted, time.monotonic()))
            if exc.cause == "reference_failed":  # the frame went into a reference that could not be set
                self._counts["reference"] += 1
                if exc.result is None:
                    self._record_input(msg)
                self.report_error(exc.cause, str(exc))
            else:
                self._skip(exc.cause, str(exc))
            return
        if collecting:
            self._counts["reference"] += 1
            if not session.collecting_reference:
                reference = session.reference
                trim_heap()  # what the warm-up / reference frames held goes back to the system (steady_heap)
                self.get_logger().info(f"reference ready: {session.reference_source} "
                                       f"({reference.shape[1]}x{reference.shape[0]})")
        if result is None:
            if collecting:
                self._record_input(msg)
            return
        self._publish(msg, rgb, encoding, result, received, (waited_ms, converted, time.monotonic()))

    def _skip(self, cause: str, message: str) -> None:
        self._counts["skipped"] += 1
        self.report_error(cause, f"frame skipped: {message}")

    def _record_input(self, msg) -> None:
        if self._recorder is not None:
            self._recorder.write_message(self._input_topic, msg, time.time_ns())

    def _publish(self, msg, rgb, encoding: str, result, received: float, times: tuple) -> None:
        """Build and publish the outputs someone wants, then ``~/frame_stats`` with the frame's times:
        ``times`` is (ms from the input's stamp to the callback, monotonic time after the input's decoding /
        conversion, after the session)."""
        header = msg.header
        recorder = self._recorder
        publishers = self._output_publishers
        wanted = [name for name in OUTPUTS if recorder is not None or publishers[name].get_subscription_count()]
        outputs = output_images(msg, result, wanted, encoding=encoding)
        for name, out in outputs.items():
            try:
                publishers[name].publish(out)
            except Exception as exc:  # a reliable publisher whose readers fall behind, or a context going down
                self.report_error("publish_failed", f"{name}: {exc}")
        overlay = self._overlay_publisher
        if overlay is not None and overlay.get_subscription_count():  # built only for a viewer
            try:
                overlay.publish(overlay_image(msg, rgb, result))
            except Exception as exc:
                self.report_error("publish_failed", f"{OVERLAY}: {exc}")
        now_ns = self.get_clock().now().nanoseconds
        latency_ms = (now_ns - stamp_ns(header)) / 1e6
        done = time.monotonic()
        self._counts["processed"] += 1
        self._processed_window.add(now=done)
        self._latency_window.add(latency_ms, now=done)
        self._process_window.add(1e3 * (done - received), now=done)
        waited_ms, converted, detected = times
        node_times = {"wait_ms": waited_ms, "input_ms": 1e3 * (converted - received),
                      "session_ms": 1e3 * (detected - converted), "outputs_ms": 1e3 * (done - detected),
                      "node_ms": 1e3 * (done - received)}
        stats = frame_stats_status(self.get_fully_qualified_name(), msg, result, latency_ms, node_times)
        try:
            self._stats_publisher.publish(stats)
        except Exception as exc:
            self.report_error("publish_failed", f"frame_stats: {exc}")
        if recorder is not None:
            log_ns = time.time_ns()
            try:
                recorder.write_message(self._input_topic, msg, log_ns)
                for name, out in outputs.items():
                    recorder.write_message(publishers[name].topic_name, out, log_ns)
                recorder.write_message(self._stats_publisher.topic_name, stats, log_ns)
            except Exception as exc:
                self.report_error("record_failed", str(exc))

    # -- diagnostics ----------------------------------------------------------------------------------------
    def diagnostics_values(self) -> dict[str, str]:
        values = {
            "parameter_set": self._set.name if self._set else "(none)",
            "noise_profile": self._noise_path,
            "illuminant_profile": self._illuminant_path,
            "illumination": getattr(self._illuminant, "illumination", ""),
            "camera": str(self._camera.get("name", "")),
            "method": self.value("method"),
            "confidence": f"{self.value('confidence'):g}",
            "change_confidence": f"{self.value('change_confidence'):g}",
            "lines": self.value("lines"),
            "postfilter": str(self.value("postfilter")),
            "input_topic": self._input_topic,
            "reference": self._reference_state(),
            "rate_hz": _fmt(self._processed_window.rate()),
            "latency_median_ms": _fmt(self._latency_window.percentile(50)),
            "latency_p99_ms": _fmt(self._latency_window.percentile(99)),
            "processing_median_ms": _fmt(self._process_window.percentile(50)),
            "recording": str(self._recorder.path) if self._recorder is not None else "",
        }
        values.update({f"frames_{k}": str(v) for k, v in self._counts.items()})
        values["calibration_source"] = self.value("calibration_source")
        if self.value("roi_mask"):
            values["roi_mask"] = self.value("roi_mask")
        if self._session is not None:
            values.update(self._session.diagnostics())
        if self._saved_to:
            values["calibration_saved_to"] = self._saved_to
        if self._set_error:
            values["parameter_set_error"] = self._set_error
        return values


    def _reference_state(self) -> str:
        session = self._session
        if session is None:
            return "none"
        if getattr(session, "warming_up", False):
            return "from the warm-up"
        if session.collecting_reference:
            return f"collecting {session.reference_count}/{session.reference_target}"
        return session.reference_source


#: glibc heap settings of a detection process (bytes). glibc's adaptive mmap threshold stops at 32 MB, so a 1080p
#: frame's larger temporaries (float64 RGB: 50 MB; 4K float64 RGB: 200 MB) were each mapped afresh and faulted in
#: page by page: about 10,000 page faults a frame in the scene calibration at 1920x1080, and 10-17 % of its time.
#: Below this threshold they come from the heap and are reused by the next frame (40 faults a frame).
HEAP_MMAP_THRESHOLD = 256 * 1024 * 1024
#: free heap kept at its top before glibc returns it (twice the threshold, as glibc's own rule)
HEAP_TRIM_THRESHOLD = 2 * HEAP_MMAP_THRESHOLD


def _libc():
    import ctypes
    import ctypes.util

    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None


def steady_heap() -> bool:
    """Keep freed frame-sized buffers in this process's heap for the next frame (glibc ``mallopt``: see
    :data:`HEAP_MMAP_THRESHOLD`). ``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_`` in the environment, when
    set, win. Returns whether the settings were applied (False with those variables set, or off glibc).

    The heap then also keeps what a one-off peak freed (the scene calibration's warm-up: 6.7 GB at 1080p with 60
    frames, 2.5 GB of it still resident afterwards), so the node calls :func:`trim_heap` after each warm-up or
    reference (back to 0.75 GB, what it is without these settings)."""
    import os

    if os.environ.get("MALLOC_MMAP_THRESHOLD_") or os.environ.get("MALLOC_TRIM_THRESHOLD_"):
        return False
    mallopt = getattr(_libc(), "mallopt", None)
    if mallopt is None:  # not glibc
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
    return bool(mallopt(m_mmap_threshold, HEAP_MMAP_THRESHOLD)) and bool(
        mallopt(m_trim_threshold, HEAP_TRIM_THRESHOLD))


def trim_heap() -> bool:
    """Return the heap's free pages to the system (glibc ``malloc_trim(0)``, a few ms): after a one-off peak."""
    trim = getattr(_libc(), "malloc_trim", None)
    return bool(trim(0)) if trim is not None else False


def main(argv=None) -> int:
    from noise_shadow_ros.ros.runner import run_node

    steady_heap()
    return run_node(DetectionNode, argv)
