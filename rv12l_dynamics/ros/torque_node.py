"""torque_node: the ROS 2 shell around TorquePipeline (messages in, calls, messages out)."""

from __future__ import annotations

import array
from collections import deque
import gc
import math
import os
import signal
import sys
import threading
import time
import traceback

import numpy as np
import rclpy
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from rv12l_dynamics.engine import diagnostics
from rv12l_dynamics.engine import preview as preview_module
from rv12l_dynamics.engine.annotate import controller_message
from rv12l_dynamics.errors import InputError, Rv12lError
from rv12l_dynamics.heap import keep_heap
from rv12l_dynamics.ros import capped_subscription
from rv12l_dynamics.engine.encoder import OutputEncoder, diagnostic_array
from rv12l_dynamics.engine.messages import (
    TORQUE_TERMS, JointStateDecoder, stamp_s, wrench_parts)
from rv12l_dynamics.engine.node_config import (
    contact_from_params,
    JUMPS_PREFIX, command_joints, config_from_params, full_parameter_table, payload_from_params,
    refuse_fixed_ros_parameters, robot_from_params, robot_parameters, thresholds_from_params, undeclared_parameters)
from rv12l_dynamics.engine.params import NODE_PARAMETERS, validate_updates
from rv12l_dynamics.engine.pipeline import (DiagnosticsSchedule, PreparedTrajectory, StateSchedule, TorquePipeline,
                                            TrajectoryRequest, fault_level)
from rv12l_dynamics.engine.trajectory import JointTrajectoryData
from rv12l_dynamics.engine.supervision import ClockWatch, ReportLimiter, command_publishers_status
from rv12l_dynamics.engine.trajectory_transfer import (
    PackedTrajectory, Refused, Unread, byte_cap_reason, read_trajectory)
from rv12l_dynamics.ros.trajectory_receiver import RECEIVER_SUFFIX, TrajectoryReceiver, trajectory_qos
from rv12l_dynamics.robot.dynamics import InverseDynamics

def _numeric(spec) -> bool:
    """A double or double-array parameter (typed by the table, not by rclpy)."""
    return isinstance(spec.default, float) or (
        isinstance(spec.default, list) and bool(spec.default) and isinstance(spec.default[0], float))


LISTENERS_PER_S = 10.0
"""How often (1/s) the node looks whether anybody subscribes to ~/feedforward and
~/torque_terms: a new subscriber gets them at most 1/LISTENERS_PER_S s after it is matched."""


STOP_CHECK_PERIOD_S = 0.1
"""How often (s) the spin loop looks whether SIGINT/SIGTERM came: the node stops within it."""

EVENTS_SPIN_TIMEOUT_S = 60.0
"""The EventsExecutor's spin_until_future_complete timeout, s: each call leaves an object behind."""


SUPERVISE_PERIOD_S = 0.5
"""How often (s, steady clock) the node looks whether its ROS clock advances; while it does
not, the diagnostics go out on this timer (the cycles that send them have stopped)."""

GRAPH_CHECK_PERIOD_S = 1.0
"""How often (s, steady clock) the node looks for another publisher of its effort commands
and another node of its name: two graph queries, off the control cycle."""


WATCHDOG_PERIOD_S = 0.01
"""With cycle_trigger "joint_states", how often (s) the node checks that they still come:
stale joint_states are noticed at most this long after joint_state_timeout_s."""


PREPARE_SWITCH_INTERVAL_S = 0.0005
"""The interpreter's GIL switch interval (s) while a trajectory is prepared in its thread.
The control loop, woken for a cycle, waits up to this long for the GIL the preparing thread
holds (the default 5 ms, two or three times a cycle, made gaps of 10-15 ms at 500 Hz)."""


RECEIVER_POLL_PERIOD_S = 0.1
"""How often (s, steady clock) the node looks whether its trajectory receiver still runs (a
process whose pipe has ended may linger: TrajectoryReceiver.poll) and takes what it sent. An
outcome does not wait for this: its reading thread wakes the loop's thread at once
(_wake_for_receiver); polled every 10 ms instead, a trajectory waited ~5 ms more on average."""


RECEIVER_READY_TIMEOUT_S = 10.0
"""How long (s) the node's start waits for its trajectory receiver to subscribe: once it
commands, a trajectory published is taken (a start ~0.5-1 s longer)."""

CONTROLLER_TOPIC = 'joint_trajectory_controller/joint_trajectory'
"""Where the accepted trajectory goes with its feedforward efforts (outputs.joint_trajectory_controller)."""


LOG_PREPARED_POINTS = 10_000
"""A trajectory of at least this many points is logged when made active, with the time its
preparation took and the control cycles that ran meanwhile."""

LOG_THROTTLE_S = 1.0
"""At most one log line a second for each throttled kind of refused input, s (steady time)."""

REFUSAL_REPORT_MIN_S = 0.05
"""A refused trajectory's statuses go out at once, but at most one such array per this many s
(steady time); refusals within it go out together at its end. One array per refusal (and a
log line each, refused at install) held the 500 Hz loop at 361-367 cycles/s, longest gaps 45-50
ms, under a 3 s flood of refused trajectories from another process; 451-475 cycles/s, 9.5-10.0
ms with this (quiet machine, two interleaved pairs, a scratch flood)."""


WORKER_THREAD_NAME = 'rv12l_worker'
"""The trajectory worker's thread name for the kernel (top -H, /proc/PID/task/TID/comm)."""


def _name_os_thread(name: str) -> None:
    """Name the calling thread for the kernel (15 bytes at most); Python's names stay in Python."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass  # not Linux: unnamed


class TrajectoryWorker:
    """One thread that decodes, validates and turns into splines the trajectories the node
    receives, so that the control loop goes on meanwhile (a 100 000-point trajectory takes
    ~0.2 s). Jobs go in with submit(); results come out of `done`, which the control loop
    empties between cycles: all the pipeline's state changes stay in the loop's thread.
    """

    def __init__(self, prepare) -> None:
        self._prepare = prepare
        self._jobs: deque = deque()
        self._background: deque = deque()  # (function, args): run when no job waits, no result
        self._wake = threading.Condition()
        self.done: deque = deque()
        self.busy = False  # a job submitted whose result is not yet taken (loop thread only)
        self.submitted_s = 0.0  # when (perf_counter, s)
        self.cycles_while_busy = 0  # control cycles run since (counted by the loop)
        self._thread = threading.Thread(target=self._run, name='trajectory_worker', daemon=True)
        self._thread.start()

    def submit(self, *job) -> None:
        self.busy = True
        self.submitted_s = time.perf_counter()
        self.cycles_while_busy = 0
        with self._wake:
            self._jobs.append(job)
            self._wake.notify()

    def submit_background(self, function, *args) -> None:
        """Run function(*args) in this thread once no trajectory waits to be prepared; it
        delivers what it makes itself (from here), nothing goes to `done`."""
        with self._wake:
            self._background.append((function, args))
            self._wake.notify()

    @property
    def native_id(self) -> int:
        """The thread's id for the kernel (a tid: its scheduling is set by configure_sched_fifo)."""
        return self._thread.native_id

    def _run(self) -> None:
        _name_os_thread(WORKER_THREAD_NAME)
        while True:
            with self._wake:
                while not self._jobs and not self._background:
                    self._wake.wait()
                background = None if self._jobs else self._background.popleft()
            interval = sys.getswitchinterval()
            sys.setswitchinterval(PREPARE_SWITCH_INTERVAL_S)
            try:
                if background is None:
                    self.prepare_waiting()
                else:
                    function, args = background
                    function(*args)
            except Exception:  # noqa: BLE001 - a background job's bug: said, the worker goes on
                traceback.print_exc()
            finally:
                sys.setswitchinterval(interval)

    def prepare_waiting(self) -> None:
        """Prepare the trajectories submitted so far, into `done`. In this thread only: a long
        background job calls it now and then, so that it holds back no trajectory to make active."""
        while self._jobs:
            with self._wake:
                job = self._jobs.popleft()
            try:
                result = self._prepare(*job)
            except Exception as err:  # noqa: BLE001 - a MemoryError, a bug: refused, the worker goes on
                result = f'cannot be prepared ({type(err).__name__}: {err})'
            self.done.append(result)


# rclpy releases whose Publisher.handle is the C++ publisher with publish_raw(bytes), as read in
# rclpy 7.1's publisher.py; any other release goes through Publisher.publish.
_RAW_PUBLISH_RCLPY = ('7.1.',)


def _raw_publish(pub):
    """A callable publishing a serialized message (bytes or a bytearray: an output template's
    buffer, copied by the call) on `pub`: straight to rclpy's C++ publisher where the installed
    rclpy is one this was read against (Publisher.publish() adds a context manager and two
    isinstance() checks, ~1 us a cycle; its pybind11 std::string argument takes a bytearray, no
    bytes() copy of our own; the node destroys its publishers only after its cycles have
    stopped), otherwise Publisher.publish of its bytes."""
    try:
        from importlib.metadata import version
        known = version('ros-jazzy-rclpy').startswith(_RAW_PUBLISH_RCLPY)
    except Exception:  # noqa: BLE001 - a source install of rclpy has no such distribution
        known = False
    raw = getattr(pub.handle, 'publish_raw', None) if known else None
    return raw if raw is not None else lambda message: pub.publish(bytes(message))


class TorqueNode(Node):
    """Feedforward joint torques for ros2_control's forward_command_controller, and each
    accepted trajectory with its feedforward efforts for a joint_trajectory_controller.

    Subscribes joint_states, joint_trajectory, tool_wrench; publishes
    effort_controller/commands, joint_trajectory_controller/joint_trajectory (each switched by
    outputs.*), ~/feedforward, ~/torque_terms and /diagnostics. Every input
    arrives as CDR bytes: one over its byte cap (inputs.*) or that cannot be decoded is
    refused, counted and reported; trajectories are decoded and prepared in a worker thread
    (TrajectoryWorker) and made active between two cycles.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('torque_node', **kwargs)
        self._log_next: dict[str, float] = {}  # a throttled log line's site: when it may go out next (monotonic, s)
        self._refusal_report_next = -math.inf  # when a refusal's statuses may go out at once next (monotonic, s)
        self._refusal_report_pending = False  # a refusal since then, not yet published
        # The robot's own parameters (per-joint maps keyed by joint name, thresholds derived
        # from its limits) can only be declared once the robot they describe is loaded.
        for spec in NODE_PARAMETERS:
            self._declare(spec)
        # A bad params file or override stops the node with the reason (exit 2).
        self.robot = robot_from_params({spec.name: spec.validate(self.get_parameter(spec.name).value)
                                        for spec in NODE_PARAMETERS})
        self.table = full_parameter_table(self.robot)
        for spec in robot_parameters(self.robot):
            self._declare(spec)
        values = {name: spec.validate(self.get_parameter(name).value) for name, spec in self.table.items()}
        self._set_values(values)
        # What the node started with: at run time limits may only be made stricter than this,
        # and use_sim_time not changed at all.
        self._start_up = dict(values, use_sim_time=self.get_parameter('use_sim_time').value)
        # rclpy drops overrides the node never declares. A typo in a per-joint name stops the
        # node (it would leave the default limit in force unseen); anything else is said once.
        ignored = undeclared_parameters(self._parameter_overrides, self.table, self.robot)
        if ignored:
            self.get_logger().warn(f'parameters not declared by torque_node (ignored): {", ".join(ignored)}')
        self.joints = command_joints(values, self.robot)
        self.pipeline = TorquePipeline(self.robot, self._pipeline_config(values),
                                       thresholds_from_params(values, self.robot))
        self._extending = False  # an extension job is with the worker
        order = [self.robot.joint_names.index(j) for j in self.joints]
        # (All the model's joints in model order, the default: a slice, a third of a fancy index's cost.)
        self._command_index = slice(None) if order == list(range(self.robot.nq)) else np.array(order)
        self.add_pre_set_parameters_callback(self._as_declared_types)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # An integer given at start-up for a double is stored as an integer by rclpy; stored
        # again as a double, `ros2 param get` and other nodes' as_double() see its type.
        # (Read-only parameters cannot be set again: they keep the type they were given.)
        self.set_parameters(self._as_declared_types(
            [self.get_parameter(name) for name, spec in self.table.items()
             if not spec.read_only and _numeric(spec) and self._is_int(self.get_parameter(name).value)]))

        depth = values['qos.depth']
        reliability = (ReliabilityPolicy.BEST_EFFORT if values['qos.reliability'] == 'best_effort'
                       else ReliabilityPolicy.RELIABLE)
        qos = QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=reliability)
        reliable = QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
        self._js_decoder = JointStateDecoder()
        self._subscribe_inputs(qos, depth)
        self._trajectory_topic = self.resolve_topic_name('joint_trajectory')
        self._controller_topic = (self.resolve_topic_name(CONTROLLER_TOPIC)
                                  if values['outputs.joint_trajectory_controller'] else '')
        if self._controller_topic == self._trajectory_topic:
            raise InputError(
                f'joint_trajectory and {CONTROLLER_TOPIC} are both {self._controller_topic}: the node would '
                'take its own output for a new trajectory, again and again. Remap one of them, or set '
                'outputs.joint_trajectory_controller:=false')
        self._receiver = None
        if values['inputs.trajectory_receiver'] == 'process':
            self._receiver = TrajectoryReceiver(
                node_name=self.get_name(), namespace=self.get_namespace(), topic=self._trajectory_topic,
                domain_id=self.context.get_domain_id(), max_bytes=values['inputs.max_trajectory_bytes'],
                max_names=len(self.pipeline.sampler.joint_names), max_points=self.pipeline.sampler.max_points,
                controller_topic=self._controller_topic, controller_depth=depth,
                on_outcome=self._wake_for_receiver)
            self._receiver.start()
            self.create_timer(RECEIVER_POLL_PERIOD_S, self._on_receiver, clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self._subscribe_trajectories()
        # Trajectories wait here (at most qos.depth) while the one before is being prepared.
        self._trajectories_waiting: deque = deque()
        self._worker = TrajectoryWorker(self._prepare_trajectory)
        # (None when its output is off: outputs.*)
        self.effort_pub = (self.create_publisher(Float64MultiArray, 'effort_controller/commands', qos)
                           if values['outputs.effort_commands'] else None)
        self._publish_effort = _raw_publish(self.effort_pub) if self.effort_pub is not None else None
        # The trajectory for a JTC: published by the receiver process when there is one (its
        # 20 MB publication held this process's GIL 34-44 ms), else by the node.
        self._reliable = reliable
        self.jtc_pub = None
        if self._controller_topic and self._receiver is None:
            self._publish_controller_here()
        self._accepted_seen = 0  # pipeline.trajectories_accepted when last looked at
        self._annotation_dynamics: InverseDynamics | None = None  # the worker thread's own
        self.feedforward_pub = self.create_publisher(JointState, '~/feedforward', reliable)
        self.terms_pub = self.create_publisher(Float64MultiArray, '~/torque_terms', reliable)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', reliable)
        # The torque-residual supervision (a torch crash, a fixture hit): its state, latched for a
        # safety bridge that joins late.
        self.contact = contact_from_params(values, self.robot)
        self._contact_index: tuple[tuple[str, ...], np.ndarray] | None = None
        self.contact_pub = self.create_publisher(
            Bool, '~/contact', QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                          durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.contact_pub.publish(Bool(data=False))

        # The three per-cycle messages go out as serialized templates patched in place (the
        # encoder replay writes its bags with): no message classes, no allocation per cycle.
        n = len(self.joints)
        self._effort_raw, self._ff_raw, self._terms_raw = OutputEncoder(self.joints).templates()
        self._effort_out, = self._effort_raw.arrays
        self._position_out, self._velocity_out, self._ff_effort_out = self._ff_raw.arrays
        self.terms_buf = self._terms_raw.arrays[0].reshape(len(TORQUE_TERMS), n)
        self._terms_rows = tuple(zip(TORQUE_TERMS, self.terms_buf))  # (term, its row's view)
        self._publish_ff = _raw_publish(self.feedforward_pub)
        self._publish_terms = _raw_publish(self.terms_pub)
        # (Published as they are: the templates' buffers, patched in place.)
        self._effort_buf, self._ff_buf, self._terms_buf = self._effort_raw.buf, self._ff_raw.buf, self._terms_raw.buf
        # All the model's joints in model order (the default): the cycle's arrays go out unindexed.
        self._command_all = isinstance(self._command_index, slice)
        self._name = self.get_name()
        self._clock_handle = self.get_clock().handle
        if not self._start_up['use_sim_time'] and self.get_clock().clock_type == ClockType.ROS_TIME:
            # ROS time without /clock is rcl's system time, CLOCK_REALTIME, as time.time_ns()
            # reads it; use_sim_time cannot change at run time (refuse_fixed_ros_parameters).
            # A twentieth of rclpy's read (its handle's lock and a time point object).
            self.now_ns = time.time_ns
        # ~/feedforward and ~/torque_terms are for people and recorders; forward_command_controller
        # takes only the commands. Unheard, they are not filled, and the eq. 2 breakdown (three
        # Pinocchio calls) is not computed. Who listens is looked up LISTENERS_PER_S times a
        # second of wall time (also under sim time): the lookup costs as much as a publication.
        self._listen_next = -math.inf  # perf_counter time of the next look, s
        self._ff_heard = self._terms_heard = True

        period = 1.0 / values['control_rate_hz']
        self._triggered = values['cycle_trigger'] == 'joint_states'
        self.timer_stats = diagnostics.LoopTimer(values['control_rate_hz'], paced=not self._triggered)
        self.schedule = DiagnosticsSchedule(values['diagnostics.period_s'])
        self.state_schedule = StateSchedule(values['state_publish_rate_hz'])
        if self._triggered:
            # The cycles come with joint_states. A slow check notices when they stop; only
            # then does a timer at the control rate hold gravity compensation and keep the
            # diagnostics going. (A 1 kHz timer that only checked the age of the state cost
            # a seventh of a core.)
            self._hold_timer = self.create_timer(period, self._on_hold, autostart=False)
            self.create_timer(max(period, WATCHDOG_PERIOD_S), self._on_watchdog)
        else:
            self.create_timer(period, self._on_cycle)
        # The steady clock runs whatever the ROS clock does: it sees the ROS clock stand still
        # (use_sim_time with no or a paused /clock), and looks at the graph off the cycle.
        self._reports = ReportLimiter()
        self._clock_watch = ClockWatch(self.now_ns(), time.monotonic(), self._start_up['use_sim_time'])
        self._graph_next = -math.inf  # monotonic time of the next graph check, s
        self._wall_diag_next = -math.inf  # monotonic time of the next set sent by _supervise, s
        self._clock_status = self._clock_watch.status(self._name, values['diagnostics.hardware_id'])
        self._check_graph(time.monotonic())
        self.create_timer(SUPERVISE_PERIOD_S, self._supervise, clock=Clock(clock_type=ClockType.STEADY_TIME))
        if self._receiver is not None and not self._receiver.wait_ready(RECEIVER_READY_TIMEOUT_S):
            self.get_logger().warn(f'the trajectory receiver did not subscribe {self._receiver.topic} within '
                                   f'{RECEIVER_READY_TIMEOUT_S:g} s: trajectories published until it does are lost')
        # Both outputs off is a monitor (a run beside another controller, to watch its torques
        # and jumps): said so, not refused; "commanding" would be false.
        commands = values['outputs.effort_commands'] or values['outputs.joint_trajectory_controller']
        what = 'commanding' if commands else 'monitoring (commanding nothing)'
        self.get_logger().info(
            f'{what} {", ".join(self.joints)} at {values["control_rate_hz"]:g} Hz '
            f'({self.robot.nq}-joint chain {self.robot.base_link} -> {self.robot.tool_link}, '
            f'payload {self.robot.payload.mass_kg:g} kg)')
        if not commands:
            self.get_logger().warn(
                'outputs.effort_commands and outputs.joint_trajectory_controller are both false: no effort command '
                'and no trajectory for joint_trajectory_controller is published; the torques go to ~/feedforward '
                'and ~/torque_terms, the checks to /diagnostics. Set one of them true to command the arm')
        # (Last: its thread takes from here on; what comes before the first cycle waits in the inbox.)
        if self._inputs is not None:
            self._inputs.start()

    # -- set-up ---------------------------------------------------------------------------

    @staticmethod
    def _is_int(value) -> bool:
        if isinstance(value, (list, tuple, array.array)):
            return any(isinstance(v, int) and not isinstance(v, bool) for v in value)
        return isinstance(value, int) and not isinstance(value, bool)

    def _as_declared_types(self, params: list[Parameter]) -> list[Parameter]:
        """Integers set for a double (or a double array) parameter, as doubles."""
        out = []
        for p in params:
            spec = self.table.get(p.name)
            # (An array longer than the table allows is refused there: no look at each item here.)
            if (spec is not None and _numeric(spec) and not _too_long(spec, p.value)
                    and self._is_int(p.value)):
                value = p.value
                value = [float(v) for v in value] if isinstance(value, (list, tuple, array.array)) else float(value)
                p = Parameter(p.name, value=value)
            out.append(p)
        return out

    def _set_values(self, values: dict) -> None:
        """The parameters in force, and the two the cycle reads, as attributes (a dict lookup
        each a cycle saved; the parameters change only here)."""
        self.values = values
        self._hardware_id = values['diagnostics.hardware_id']
        self._max_message_bytes = values['inputs.max_message_bytes']

    def _pipeline_config(self, values):
        config = config_from_params(values, self.robot)
        # A long trajectory's preview is evaluated on ahead by the worker (keep_previews_ahead),
        # never by a cycle.
        config.extend_previews = False
        config.activate_pending = False  # nor is one that waited for the first joint_states (_take_pending)
        return config

    def _declare(self, spec) -> None:
        # Numbers are typed by the table, not by rclpy: `control_rate_hz:=1000` (an integer) is
        # what people type for a double parameter, and rclpy's static typing would refuse it
        # with a traceback. The table's validate() converts it or gives the reason.
        descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                                         dynamic_typing=_numeric(spec))
        try:
            self.declare_parameter(spec.name, spec.default, descriptor)
        except InvalidParameterTypeException as err:
            raise InputError(f'parameter {spec.name}: wrong type ({err.args[0]})') from None

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate and apply run-time changes. Runs first of the node's callbacks (rclpy calls
        the last added first), so a refused use_sim_time never reaches rclpy's TimeSource.
        Only what a change touches is rebuilt: a storm of requests costs the loop little."""
        # (Arrays set over the parameter service arrive as array.array: the table takes them,
        # their length checked before their items.)
        updates = {p.name: p.value for p in params}
        try:
            refuse_fixed_ros_parameters(updates, self._start_up)
            checked = validate_updates(self.table, {k: v for k, v in updates.items() if k in self.table},
                                       self._start_up)
            merged = dict(self.values, **checked)
            # The jump thresholds take 0.6 ms to build: only when one of them changes.
            thresholds = (thresholds_from_params(merged, self.robot)
                          if any(k.startswith(JUMPS_PREFIX) for k in checked) else None)
            if 'contact.threshold_fraction' in checked and [float(x) for x in merged['contact.threshold_nm']] != [0.0]:
                raise InputError('contact.threshold_fraction does not apply: contact.threshold_nm gives the '
                                 'thresholds (read-only); restart with contact.threshold_nm:=[0.0] to use the fraction')
            config = self._pipeline_config(merged)
            payload = self.pipeline.robot.payload
            if any(k.startswith('payload.') for k in checked):
                if merged['payload_file']:
                    raise InputError(f'payload.* do not apply: payload_file {merged["payload_file"]} gives the '
                                     'payload (read-only, read at start-up); restart without it to set payload.*')
                payload = payload_from_params(merged)
        except Rv12lError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self._set_values(merged)
        schedule = getattr(self, 'schedule', None)  # (not yet made while __init__ retypes integers)
        if schedule is not None and merged['diagnostics.period_s'] != schedule.period_s:
            schedule.set_period(merged['diagnostics.period_s'], self.now_s())
        if thresholds is not None:
            self.pipeline.detector.set_thresholds(thresholds)
        self.pipeline.config = config
        if payload != self.pipeline.robot.payload:
            self.pipeline.set_payload(payload)
        contact = getattr(self, 'contact', None)  # (not yet made while __init__ retypes integers)
        if contact is not None and (contact.robot is not self.pipeline.robot
                                    or any(k.startswith('contact.') for k in checked)):
            fresh = contact_from_params(merged, self.pipeline.robot)
            contact.configure(self.pipeline.robot, fresh.threshold_nm, fresh.hold_s)
        return SetParametersResult(successful=True)

    def now_ns(self) -> int:
        """The node's ROS clock (sim time under use_sim_time), ns. Clock.now() builds a Time
        object with checks, three times the cost of this read twice a cycle."""
        handle = self._clock_handle
        with handle:
            return handle.get_now().nanoseconds

    def now_s(self) -> float:
        return self.now_ns() * 1e-9

    # -- inputs ---------------------------------------------------------------------------

    def _too_big(self, topic: str, raw: bytes, parameter: str) -> bool:
        """Refuse, unread, a message over its byte cap (reported at once)."""
        reason = byte_cap_reason(len(raw), parameter, self.values[parameter])
        if reason:
            self._rejected(topic, reason)
        return reason is not None

    def _rejected(self, topic: str, reason: str, undecoded: bool = True) -> None:
        """A message refused unread: counted, logged; a trajectory's refusal is published at
        once (as any trajectory's), the others' with the next periodic diagnostics."""
        reason = self.pipeline.input_rejected(topic, reason, self.now_s(), undecoded=undecoded)
        self._log_refusal(topic, reason, throttled=True)
        if topic == 'joint_trajectory':
            self._report_refusal()

    def _log_refusal(self, name: str, reason: str, throttled: bool = False) -> None:
        """A refused input's log line, at its level in input validation (an operator reading
        the log sees the severity /diagnostics gives); throttled: at most one a second for
        each input (_log_due)."""
        if throttled and not self._log_due(name):
            return
        # One call per severity: rclpy raises ValueError when one call site changes it.
        if fault_level(name) >= diagnostics.ERROR:
            self.get_logger().error(reason)
        else:
            self.get_logger().warn(reason)

    def _log_due(self, site: str) -> bool:
        """Whether a throttled log line of `site` goes out now: at most one every
        LOG_THROTTLE_S of steady time. Decided here, not by rclpy's throttle_duration_sec: that
        costs 0.40-0.44 ms a call even when it drops the line (measured, attack10), so refused
        messages stalled the loop's thread by that much each (a flood of 88 kB joint_states over
        inputs.max_message_bytes at 11 kHz: the 500 Hz loop at 38 cycles/s)."""
        now = time.monotonic()
        if now < self._log_next.get(site, -math.inf):
            return False
        self._log_next[site] = now + LOG_THROTTLE_S
        return True

    def _subscribe_inputs(self, qos: QoSProfile, depth: int) -> None:
        """joint_states and tool_wrench: taken by a thread of the node, each sized before Python
        holds it (capped_subscription.py: a message far over inputs.max_message_bytes stalled
        the loop while rclpy copied it); where that is not supported, by the executor."""
        cap = self._max_message_bytes
        self._input_handlers = {'joint_states': self._on_joint_state_raw, 'tool_wrench': self._on_wrench_raw}
        self._inputs = None
        self._wake_pending = False
        why = (capped_subscription.supported() if self.values['inputs.state_reader'] == 'thread'
               else 'inputs.state_reader "executor"')
        if why is None:
            self._inputs = capped_subscription.CappedReader(
                self, [('joint_states', JointState, qos, cap), ('tool_wrench', WrenchStamped, qos, cap)],
                depth=depth, wake=self._wake_for_inputs)
        else:
            if self.values['inputs.state_reader'] == 'thread':
                self.get_logger().warn(f'joint_states and tool_wrench are taken by the executor ({why}): a message '
                                       'far over inputs.max_message_bytes stalls the loop while rclpy copies it')
            self.create_subscription(JointState, 'joint_states', self._on_joint_state_raw, qos, raw=True)
            self.create_subscription(WrenchStamped, 'tool_wrench', self._on_wrench_raw, qos, raw=True)
        # With a timer the cycle empties the inbox before it reads the clock; with cycle_trigger
        # joint_states each message wakes the executor's thread (_wake_for_inputs).
        timer_driven = self.values['cycle_trigger'] != 'joint_states'
        inboxes = self._inputs.inboxes if self._inputs is not None and timer_driven else {}
        self._states_in = inboxes.get('joint_states', ())
        self._wrenches_in = inboxes.get('tool_wrench', ())
        self._refused_in = self._inputs.refused if self._inputs is not None and timer_driven else ()

    def _wake_for_inputs(self) -> None:
        """In the reader's thread, after each message: with cycle_trigger "joint_states", have
        the executor's thread run _drain_inputs (and so the cycle) now; one wake at a time."""
        if not self._triggered or self._wake_pending:
            return
        executor = self.executor
        if executor is not None:
            # The flag before the task: set after it, a drain run in between would clear it
            # first, and no message would wake the loop again.
            self._wake_pending = True
            try:
                executor.create_task(self._drain_inputs)
            except Exception:  # noqa: BLE001 - an executor shutting down refuses it
                self._wake_pending = False

    def _drain_inputs(self) -> None:
        """The messages the reader has taken, in order, through their callbacks (loop's thread)."""
        self._wake_pending = False  # (first: a message put in after this wakes again)
        inputs = self._inputs
        refused = inputs.refused
        while refused:
            item = refused.popleft()
            self._rejected(item.topic, byte_cap_reason(item.size_bytes, 'inputs.max_message_bytes',
                                                       self._max_message_bytes) + ' (refused unread)')
        for topic, inbox in inputs.inboxes.items():  # (joint_states first: the wrench is paired with them)
            handle = self._input_handlers[topic]
            while inbox:
                handle(inbox.popleft())

    def _on_joint_state_raw(self, raw: bytes) -> None:
        if len(raw) > self._max_message_bytes and self._too_big('joint_states', raw, 'inputs.max_message_bytes'):
            return
        decoded = self._js_decoder.decode(raw)
        if decoded is None:  # not little-endian plain CDR: rclpy's conversion
            try:
                msg = deserialize_message(raw, JointState)
            except Exception as err:  # noqa: BLE001 - reported, the loop goes on
                self._rejected('joint_states', f'cannot decode ({err})')
                return
            decoded = msg.name, msg.position, msg.velocity, stamp_s(msg.header.stamp)
            effort = msg.effort
        else:
            effort = self._js_decoder.effort(raw)
        pipeline = self.pipeline
        not_the_arm = pipeline.joint_states_not_the_arm
        now_ns = self.now_ns()  # the state's arrival, and the cycle it triggers (one clock read)
        reason = pipeline.joint_state(*decoded, now_ns * 1e-9)
        if reason and self._log_due('joint_states state'):  # (also on /diagnostics: input validation)
            self.get_logger().warn(reason)
        elif not reason and self.contact is not None and pipeline.joint_states_not_the_arm == not_the_arm:
            self._supervise_contact(decoded[0], effort)  # an accepted state of the arm
        if pipeline.pending_trajectory is not None:
            self._take_pending()  # the trajectory that waited for this first state, to the worker
        if self._triggered:
            self._on_cycle(now_ns)

    def _supervise_contact(self, names, effort) -> None:
        """Feed the accepted state and its efforts to the residual observer; a new contact is an
        ERROR at once (log, /diagnostics, ~/contact), its end a False on ~/contact."""
        contact = self.contact
        if len(effort) != len(names):
            contact.update(self.pipeline.state_stamp_s, self.pipeline.q_meas, self.pipeline.qd_meas, None)
            return
        if self._contact_index is None or self._contact_index[0] != tuple(names):
            self._contact_index = (tuple(names), self.robot.index_of(names))
        was_active = contact.contact_state.active is not None
        p = self.pipeline
        started = contact.update(np.array([p.state_stamp_s]), p.q_meas, p.qd_meas,
                                 np.asarray(effort, dtype=float)[self._contact_index[1]],
                                 *p.wrench_of_state())  # the welding force is no contact
        if started:
            status = self._contact_status()
            self.get_logger().error(f'{status.name}: {status.message}')
            self.contact_pub.publish(Bool(data=True))
            self._send([status])
        elif was_active and contact.contact_state.active is None:
            self.contact_pub.publish(Bool(data=False))
            self.get_logger().info(f'{self._name}: contact ended')

    def _contact_status(self) -> diagnostics.Status:
        level, message, values = self.contact.status_fields(self.pipeline.state_stamp_s)
        return diagnostics.Status(level, f'{self._name}: contact', message,
                                  self.values['diagnostics.hardware_id'], values)

    def _on_trajectory_raw(self, raw: bytes) -> None:
        """Queue the trajectory for the worker thread: rclpy's conversion of 100 000 points
        takes 1.4 s with the GIL held, a stall of the control loop. It is prepared from the
        pipeline's state when it is handed to the worker (at once, unless another one is
        being prepared): its time_from_start counts from then, the old trajectory or the
        gravity hold going on until it is made active.

        (rclpy's take of the bytes, before this callback, holds the GIL while it copies the
        message, whatever its size: measured on a loaded 2-core machine, 7-55 ms for 8.8 MB,
        0.1-0.3 s for 27.6 MB, 0.6-1.6 s for 160 MB, in a bare rclpy node as well.)"""
        if not self._too_big('joint_trajectory', raw, 'inputs.max_trajectory_bytes'):
            self._queue_trajectory(raw)

    def _queue_trajectory(self, received) -> None:
        """A trajectory's bytes, or the receiver's outcome (trajectory_transfer.Outcome).

        Over qos.depth waiting, the oldest is dropped, counted: a newer trajectory supersedes it
        (as with joint_trajectory_controller; refusing the newest refused the one good trajectory
        sent after a burst of bad ones)."""
        if len(self._trajectories_waiting) >= self.values['qos.depth']:
            self._trajectories_waiting.popleft()
            self._rejected('joint_trajectory', f'superseded while it waited to be prepared ({self.values["qos.depth"]} '
                           'newer ones came: qos.depth)', undecoded=False)
        self._trajectories_waiting.append(received)
        self._next_trajectory()

    def _subscribe_trajectories(self) -> None:
        self.create_subscription(JointTrajectory, 'joint_trajectory', self._on_trajectory_raw,
                                 trajectory_qos(), raw=True)

    def _wake_for_receiver(self) -> None:
        """In the receiver's reading thread: have the executor's thread run _on_receiver now.
        executor.create_task is thread-safe in both executors the node spins (it wakes the
        executor); a GuardCondition is not an option: rclpy's EventsExecutor refuses nodes that
        have one ("Guard conditions not supported"). Not spun yet, or being shut down: the poll
        (RECEIVER_POLL_PERIOD_S) takes it."""
        executor = self.executor
        if executor is not None:
            try:
                executor.create_task(self._on_receiver)
            except Exception:  # noqa: BLE001 - an executor shutting down refuses it: the poll or nobody takes it
                pass

    def _on_receiver(self) -> None:
        """What the trajectory receiver sent, into the queue; its end said and handled."""
        receiver = self._receiver
        while receiver.received:
            outcome = receiver.received.popleft()
            if isinstance(outcome, Unread):
                self._rejected('joint_trajectory', outcome.reason)
            else:
                self._queue_trajectory(outcome)
        line = receiver.poll()
        if line:
            self.get_logger().error(line)
            if receiver.fell_back:
                self._subscribe_trajectories()
                if self._controller_topic:
                    self._publish_controller_here()
            self._send([receiver.status(self._name, self.values['diagnostics.hardware_id'])])

    def _receiver_statuses(self) -> tuple:
        receiver = self._receiver
        return () if receiver is None else (receiver.status(self._name, self.values['diagnostics.hardware_id']),)

    @property
    def worker_thread_id(self) -> int:
        """The trajectory worker's tid: it runs below the loop under thread_priority."""
        return self._worker.native_id

    def destroy_node(self) -> None:
        if self._inputs is not None:
            self._inputs.stop()
        if self._receiver is not None:
            self._receiver.stop()
        super().destroy_node()

    def _take_pending(self) -> None:
        """A trajectory that waited for the first joint_states, once one is here: first in the
        worker's queue (it came before any waiting), prepared from when it came."""
        pending = self.pipeline.take_pending()
        if pending is not None:
            self._trajectories_waiting.appendleft(pending)
            self._next_trajectory()

    def _next_trajectory(self) -> None:
        if self._trajectories_waiting and not self._worker.busy:
            received = self._trajectories_waiting.popleft()
            if isinstance(received, tuple):  # (JointTrajectoryData, when it came): _take_pending
                received, received_s = received
                request = self.pipeline.trajectory_request(self.now_s(), received_s)
            else:
                request = self.pipeline.trajectory_request(self.now_s())
            self._worker.submit(request, received)

    def _prepare_trajectory(self, request: TrajectoryRequest, received) -> PreparedTrajectory | str:
        """In the worker thread: the prepared trajectory, or why the bytes cannot be read.
        (received: the message's bytes, the receiver's outcome of reading them, or a trajectory
        that waited for the first joint_states, read.)"""
        pipeline = self.pipeline
        if isinstance(received, JointTrajectoryData):
            outcome = received
        elif isinstance(received, bytes):
            outcome = read_trajectory(received, max_names=len(pipeline.sampler.joint_names),
                                      max_points=pipeline.sampler.max_points)
        else:
            outcome = received.unpack() if isinstance(received, PackedTrajectory) else received
        if isinstance(outcome, Unread):
            return outcome.reason
        if isinstance(outcome, Refused):
            return PreparedTrajectory(request, None, None, outcome.reason)
        prepared = pipeline.prepare_trajectory(request, outcome)
        if prepared.preview is not None:
            # From here, as soon as it is judged: handed to the loop first, it waited for the
            # loop's next cycle and the install (2-11 ms more, bench_preview.py --dds).
            self._publish_preview(prepared.preview)
        return prepared

    def _install_trajectories(self) -> None:
        """Between two cycles: make what the worker prepared active, report a refusal."""
        done = self._worker.done
        while done:
            prepared = done.popleft()
            self._worker.busy = False
            now_s = self.now_s()
            if isinstance(prepared, str):
                self._rejected('joint_trajectory', prepared)
                continue
            reason = self.pipeline.install_trajectory(prepared, now_s)  # (its preview is out: _prepare_trajectory)
            if reason:
                self._log_refusal('joint_trajectory', reason, throttled=True)
                self._report_refusal()
                continue
            if self.pipeline.trajectories_accepted != self._accepted_seen:
                self._accepted(prepared.traj, prepared.request.now_s)
            if self.pipeline.late_start:  # (one that waited for the first joint_states)
                self.get_logger().warn(self.pipeline.late_start)
                self.pipeline.late_start = None
            if prepared.traj.time_from_start_s.shape[0] >= LOG_PREPARED_POINTS:
                self.get_logger().info(
                    f'trajectory of {prepared.traj.time_from_start_s.shape[0]} points prepared in '
                    f'{time.perf_counter() - self._worker.submitted_s:.3f} s, '
                    f'{self._worker.cycles_while_busy} control cycles meanwhile')
        if self.pipeline.pending_trajectory is not None:  # the first joint state came while it was prepared
            self._take_pending()
        self._next_trajectory()

    def _accepted(self, traj, received_s: float) -> None:
        """A trajectory made active: its annotated copy for joint_trajectory_controller is made
        and sent from the worker thread (after any trajectory waiting to be prepared)."""
        self._accepted_seen = self.pipeline.trajectories_accepted
        if self._controller_topic:
            self._worker.submit_background(self._send_to_controller, traj, received_s,
                                           self.pipeline.sampler.generation)

    def _publish_controller_here(self) -> None:
        """The node's own publisher of the trajectory for a JTC (no receiver, or it fell back)."""
        self.jtc_pub = self.create_publisher(JointTrajectory, CONTROLLER_TOPIC, self._reliable)

    def _send_to_controller(self, traj, received_s: float, generation: int) -> None:
        """In the worker thread: annotate, encode and publish (rclpy's publish is thread-safe)."""
        pipeline = self.pipeline
        if pipeline.sampler.generation != generation:
            return  # another trajectory came in force meanwhile: the controller gets that one
        dyn = self._annotation_dynamics
        if dyn is None or dyn.robot is not pipeline.robot:  # (a payload changed at run time)
            dyn = self._annotation_dynamics = InverseDynamics(pipeline.robot)
        cfg = pipeline.config

        def superseded() -> bool:  # between chunks of a long one
            self._worker.prepare_waiting()
            return self.pipeline.sampler.generation != generation
        try:
            made = controller_message(dyn, traj, received_s, self.values['outputs.trajectory_rate_hz'],
                                      joints=self.joints, max_points=pipeline.sampler.max_points,
                                      effort_limits_nm=cfg.effort_limits_nm if cfg.clamp_efforts else None,
                                      between_chunks=superseded, friction=cfg.friction_feedforward)
        except Exception as err:  # noqa: BLE001 - said, the node goes on (a MemoryError, a bug)
            self.get_logger().error(f'the trajectory in force could not be sent to joint_trajectory_controller '
                                    f'({type(err).__name__}: {err})')
            return
        if made is None or superseded():
            return
        ann, raw = made
        receiver, jtc_pub = self._receiver, self.jtc_pub
        if receiver is not None and not receiver.fell_back:
            why_not = receiver.publish_to_controller(raw)
            if why_not:
                self.get_logger().error(f'the trajectory in force was not sent to {self._controller_topic}: '
                                        f'{why_not}; the next accepted trajectory is')
                return
        elif jtc_pub is not None:
            jtc_pub.publish(bytes(raw))  # (rclpy takes bytes: a copy, holding the GIL)
        else:  # (the receiver fell back, its publisher not yet made in the loop's thread)
            self.get_logger().error(f'the trajectory in force was not sent to {self._controller_topic}: the node '
                                    'is taking over from its trajectory receiver; the next accepted trajectory is')
            return
        line = (f'sent to {self._controller_topic}: {len(ann.time_from_start_ns)} points '
                f'({ann.rate_hz:g} Hz and the received ones) with feedforward efforts')
        if ann.clamped_points:
            self.get_logger().warn(f'{line}, clamped to the effort limits at {ann.clamped_points} points')
        else:
            self.get_logger().info(line)

    def _on_wrench_raw(self, raw: bytes) -> None:
        if self._too_big('tool_wrench', raw, 'inputs.max_message_bytes'):
            return
        try:
            msg = deserialize_message(raw, WrenchStamped)
        except Exception as err:  # noqa: BLE001 - reported, the loop goes on
            self._rejected('tool_wrench', f'cannot decode ({err})')
            return
        frame_id, force, torque, stamp = wrench_parts(msg)
        reason = self.pipeline.tool_wrench(frame_id, force, torque, stamp, self.now_s())
        if reason and self._log_due('tool_wrench value'):
            self.get_logger().warn(reason)

    # -- the cycle ------------------------------------------------------------------------

    def _on_cycle(self, now_ns: int | None = None) -> None:
        """One control cycle at now_ns (the node clock, ns; None: read now)."""
        start = time.perf_counter()
        if self._states_in or self._wrenches_in or self._refused_in:  # (timer: taken since the last cycle)
            self._drain_inputs()
        if now_ns is None:
            now_ns = self.now_ns()
        now_s = now_ns * 1e-9
        pipeline = self.pipeline
        result = pipeline.command(now_s)
        idx = self._command_index
        if result.publish:
            # (Not np.take(out=): into the message's unaligned floats it costs five times more.)
            self._effort_out[:] = result.tau_nm if self._command_all else result.tau_nm[idx]
            if self._publish_effort is not None:
                self._publish_effort(self._effort_buf)
        if result.unchecked:  # (served by the preview: checked already)
            pipeline.check(result, now_s)  # after the command is out: it changes no torque
        if start >= self._listen_next:
            self._listen_next = start + 1.0 / LISTENERS_PER_S
            self._ff_heard = self.feedforward_pub.get_subscription_count() > 0
            self._terms_heard = self.terms_pub.get_subscription_count() > 0
        if result.publish and self.state_schedule.due(now_s):
            if self._ff_heard:
                self._ff_raw.set_stamp_ns(now_ns)
                if self._command_all:
                    self._position_out[:] = result.q_rad
                    self._velocity_out[:] = result.qd_rad_s
                else:
                    self._position_out[:] = result.q_rad[idx]
                    self._velocity_out[:] = result.qd_rad_s[idx]
                self._ff_effort_out[:] = self._effort_out
                self._publish_ff(self._ff_buf)
            if self._terms_heard:
                terms = result.terms
                for name, row in self._terms_rows:
                    row[:] = getattr(terms, name)[idx]
                self._publish_terms(self._terms_buf)
        due = self.schedule.due(pipeline, result, now_s, self._name, self._hardware_id)
        if due is not None:
            statuses, periodic = due
            if periodic:
                statuses.append(self.timer_stats.status(self._name, start, self._hardware_id))
                statuses += (self._clock_status, self._publishers_status, *self._receiver_statuses())
                if self.contact is not None:
                    statuses.append(self._contact_status())
            self._send(statuses)
        for status in self.schedule.new_incidents:
            self._log_incident(status)
        if self._refusal_report_pending and time.monotonic() >= self._refusal_report_next:
            self._refusal_report_pending = False
            self._report_refusal()
        worker = self._worker
        if worker.busy:
            worker.cycles_while_busy += 1
            if worker.done:  # after the command is out: a trajectory prepared meanwhile
                self._install_trajectories()
        self.timer_stats.cycle(start, time.perf_counter())

    def _on_watchdog(self) -> None:
        """With cycle_trigger "joint_states": once they have gone stale, cycle now and start
        the control-rate timer. (Also a backstop for the reader's wake: a message taken before
        the executor spun, with none after it, waits for no one else.)"""
        if self._inputs is not None and (self._inputs.refused or any(self._inputs.inboxes.values())):
            self._drain_inputs()
        if self._hold_timer.is_canceled() and self.pipeline.joint_state_stale(self.now_s()):
            self._on_cycle()
            self._hold_timer.reset()

    def _on_hold(self) -> None:
        """Cycles at the control rate while joint_states are stale; stops when they are back."""
        if self.pipeline.joint_state_stale(self.now_s()):
            self._on_cycle()
        else:
            self._hold_timer.cancel()

    def _log_incident(self, status) -> None:
        """An incident into the log, once when it starts (a jump seen by the log reader as well
        as by a diagnostics monitor)."""
        # Each incident once, when it starts (no throttle: a second incident within a second is
        # another incident; the grouping of findings into incidents bounds the rate).
        if status.level >= diagnostics.ERROR:
            self.get_logger().error(f'{status.name}: {status.message}')
        elif status.level == diagnostics.WARN:
            self.get_logger().warn(f'{status.name}: {status.message}')

    def _supervise(self) -> None:
        """On the steady clock: is the ROS clock advancing, is the effort topic ours alone?
        A new finding goes out at once. While the clock stands the cycles, and the status
        sets they send, have stopped: the full set goes out from here, on the wall clock."""
        now = time.monotonic()
        watch = self._clock_watch
        line = watch.update(self.now_ns(), now)
        # (One call site per severity: rclpy refuses a log call whose severity changes.)
        if watch.stopped and self._reports.due('clock', 'stopped', now):
            self.get_logger().error(line or watch.message())
        elif line and not watch.stopped:
            self._reports.due('clock', None, now)
            self.get_logger().info(line)
        self.keep_previews_ahead()
        hardware_id = self.values['diagnostics.hardware_id']
        self._clock_status = watch.status(self._name, hardware_id)
        before = self._publishers_status.message
        if now >= self._graph_next:
            self._check_graph(now)
        if line or self._publishers_status.message != before or (watch.stopped and now >= self._wall_diag_next):
            self._wall_diag_next = now + self.values['diagnostics.period_s']
            self._send([*self.pipeline.statuses(self._name, self.now_s(), hardware_id),
                        self._clock_status, self._publishers_status, *self._receiver_statuses()])

    def keep_previews_ahead(self) -> None:
        """(Every SUPERVISE_PERIOD_S.) A trajectory longer than its preview at receipt
        (preview.HORIZON_S) has the rest evaluated by the worker, HORIZON_S at a time, once the
        cycles are within half of it of its end: its cycles are served, not checked live."""
        if self._extending:
            return
        now_s = self.now_s()
        horizon = preview_module.HORIZON_S
        if any(not tl.complete and tl.end_s - now_s < horizon / 2 for tl in list(self.pipeline.evaluations.values())):
            self._extending = True
            self._worker.submit_background(self._extend_previews, now_s + horizon)

    def _extend_previews(self, until_s: float) -> None:
        """In the worker thread; a trajectory waiting to be prepared goes first."""
        def between_chunks() -> bool:
            self._worker.prepare_waiting()
            return False
        try:
            self.pipeline.extend_previews(until_s, between_chunks)
        finally:
            self._extending = False

    def _check_graph(self, now: float) -> None:
        """Another publisher on the effort topic, or another node of this name: ERROR, logged."""
        self._graph_next = now + GRAPH_CHECK_PERIOD_S
        # The command output in use: the effort stream, else the trajectory for a JTC.
        own = self.get_fully_qualified_name()
        if self.effort_pub is not None:
            topic, ours = self.effort_pub.topic_name, own
        else:  # the trajectory for a JTC, from this node or its receiver process
            topic = self._controller_topic or '(no command output)'
            ours = (_qualified(self.get_namespace(), self.get_name() + RECEIVER_SUFFIX)
                    if self._receiver is not None and not self._receiver.fell_back else own)
        publishers = ([own if name == ours else name for name in
                       (_qualified(p.node_namespace, p.node_name) for p in self.get_publishers_info_by_topic(topic))]
                      if self._controller_topic or self.effort_pub is not None else [])
        nodes = [_qualified(ns, name) for name, ns in self.get_node_names_and_namespaces()]
        status = command_publishers_status(self._name, own, topic, publishers, nodes,
                                           self.values['diagnostics.hardware_id'])
        problem = status.message if status.level != diagnostics.OK else None
        if self._reports.due('publishers', problem, now):
            if problem:
                self.get_logger().error(problem)
            else:
                self.get_logger().info(status.message + ' again')
        self._publishers_status = status

    def _publish_preview(self, preview) -> None:
        """The trajectory's preview on /diagnostics at once (before it starts), logged unless OK.
        (In the worker thread: rclpy's publish and logging are thread-safe.)"""
        status = preview.status(self._name, self.pipeline.robot.joint_names, self.values['diagnostics.hardware_id'])
        self._send([status])
        if status.level >= diagnostics.ERROR:
            self.get_logger().error(f'{status.name}: {status.message}')
        elif status.level == diagnostics.WARN:
            self.get_logger().warn(f'{status.name}: {status.message}')

    def _report_refusal(self) -> None:
        """A trajectory refused: its statuses out now, or with those of the refusals that
        follow at the end of REFUSAL_REPORT_MIN_S (_on_cycle) if an array went out within it."""
        now = time.monotonic()
        if now < self._refusal_report_next:
            self._refusal_report_pending = True
            return
        self._refusal_report_next = now + REFUSAL_REPORT_MIN_S
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        """Publish the statuses that are not OK now (a refused trajectory: _report_refusal)."""
        statuses = self.pipeline.statuses(self.get_name(), self.now_s(), self.values['diagnostics.hardware_id'])
        self._send([s for s in statuses if s.level != diagnostics.OK])

    def _send(self, statuses) -> None:
        self.diag_pub.publish(diagnostic_array(statuses, self.get_clock().now().nanoseconds))


def _too_long(spec, value) -> bool:
    return (spec.max_len is not None and isinstance(value, (list, tuple, array.array))
            and len(value) > spec.max_len)


def _qualified(namespace: str, name: str) -> str:
    if name == '_NODE_NAME_UNKNOWN_':  # rmw's placeholder while discovery is under way (or a non-ROS writer)
        return '(a node not yet identified)'
    return f'{namespace.rstrip("/")}/{name}'


class StopOnSignal:
    """SIGINT and SIGTERM end the spin loop (and the node) between two callbacks.

    rclpy's own handlers shut the context down from the signal, under a callback that may be
    publishing at that instant: the executor then logged a FATAL "Exception in 'timers'
    callback" on about one stop in three under load. A second signal ends the process at once.
    """

    def __init__(self) -> None:
        self.signal: int | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame) -> None:
        self.signal = signum
        # A second signal takes the default action at once (ends the process), not a
        # KeyboardInterrupt inside whatever callback runs.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)

    def __call__(self) -> bool:
        return self.signal is not None


def spin(node: Node, executor_name: str, stop=lambda: False) -> None:
    """Spin until stop() or shutdown.

    rclpy 7.1.6's EventsExecutor busy-waits at 100 % CPU and ignores signals in spin() and in
    spin_until_future_complete() without a timeout. With a timeout the latter works, and it
    dispatches every event inside the executor: a 1 kHz timer node costs 13.6 % of a core this
    way against 17.2 % looping on spin_once(timeout) (measured here). But each call leaves about
    one Python object behind (measured: ~660 blocks/min, 22-26 kB/min of RSS, for a call every
    0.1 s, with or without traffic; ~135 blocks/min for one every 1 s). So it is called with a
    long timeout, and a STOP_CHECK_PERIOD_S timer ends it when stop() says so (a signal
    handler may not complete the future itself: it could interrupt the future's own locked
    code). The classic executor, looping on spin_once(0.1), showed no such growth.
    """
    if executor_name == 'events':
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
        stopped = Future()

        def check_stop() -> None:
            if stop() and not stopped.done():
                stopped.set_result(True)

        # On the steady clock: under use_sim_time a paused /clock must not keep the node up.
        stop_timer = node.create_timer(STOP_CHECK_PERIOD_S, check_stop, clock=Clock(clock_type=ClockType.STEADY_TIME))

        def step() -> None:
            executor.spin_until_future_complete(stopped, timeout_sec=EVENTS_SPIN_TIMEOUT_S)
    else:
        executor = SingleThreadedExecutor()
        stop_timer = None

        def step() -> None:
            executor.spin_once(timeout_sec=STOP_CHECK_PERIOD_S)
    executor.add_node(node)
    try:
        while rclpy.ok() and not stop():
            try:
                step()
            except ExternalShutdownException:
                break
            except Exception:
                if not rclpy.ok():
                    break  # a callback raced SIGINT/SIGTERM: its publish found the context gone
                raise
    finally:
        if stop_timer is not None:
            node.destroy_timer(stop_timer)
        executor.remove_node(node)
        executor.shutdown()


def configure_sched_fifo(priority: int, below: tuple[int, ...] = ()) -> str | None:
    """Put every thread of the process under SCHED_FIFO at `priority` (threads started later
    inherit it), as realtime_tools::configure_sched_fifo does for ros2_control's loop, but the
    threads `below` (tids) one step lower (SCHED_OTHER at priority 1); the reason if it could
    not be done.

    A timer cycle that waits for a core behind ordinary processes is a late or a skipped
    cycle. All threads, not only the one that runs the callbacks: the DDS threads that
    deliver joint_states and take the commands out hold locks the cycle waits for, and left
    at normal priority they made the latency worse (priority inversion, measured). The
    trajectory worker goes below them: at the loop's priority it kept its core for a whole
    preparation (FIFO threads of one priority do not take turns); at normal priority, while
    it held the GIL the loop waited for, ordinary processes kept it off the cores.
    """
    if priority <= 0:
        return None
    try:
        param = os.sched_param(priority)

        def apply(tid: int) -> None:
            if tid in below and priority == 1:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            else:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority - 1) if tid in below else param)
        _all_threads(apply)
    except (OSError, AttributeError) as err:
        return (f'could not enable SCHED_FIFO at priority {priority} ({err}): the control loop runs at '
                'normal priority. Give the user rtprio (e.g. "@realtime - rtprio 99" in '
                '/etc/security/limits.d/ and the user in group realtime), or set thread_priority:=0 '
                'to silence this.')
    return None


def _all_threads(apply) -> None:
    """apply(tid) for every thread of this process (threads started later inherit the setting)."""
    for tid in os.listdir('/proc/self/task'):
        try:
            apply(int(tid))
        except ProcessLookupError:
            pass  # a thread that has just ended


def configure_cpu_affinity(core: int) -> str | None:
    """Bind every thread of the process to one core, as ros2_control_node's cpu_affinity; the
    reason if it could not be done (-1: leave them be)."""
    if core < 0:
        return None
    try:
        _all_threads(lambda tid: os.sched_setaffinity(tid, {core}))
    except (OSError, AttributeError) as err:
        allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else []
        return (f'could not bind the node to CPU {core} ({err}); the cores it may use: '
                f'{", ".join(map(str, allowed)) or "unknown"}. It runs unbound.')
    return None


def _say_params_files_that_do_not_apply(node: Node, argv: list[str]) -> None:
    """rcl ignores a params file none of whose sections names this node (`torque_node:` under
    `-r __ns:=/cell_1`): the node would run on its defaults without a word."""
    from rv12l_dynamics.engine import params_file

    for path in params_file.params_files_of(argv):
        try:
            _, reason = params_file.values_for(path, node.get_fully_qualified_name())
        except params_file.ParamsFileError as err:
            reason = str(err)
        if reason:
            node.get_logger().warn(f'{reason} Its parameters are NOT applied: the defaults are in force.')


def _refuse_keys_given_twice(argv: list[str]) -> None:
    """rcl takes a params file giving a key twice and applies the last one: a value pasted twice
    (control_rate_hz 500.0, then 5.0) ran the node on whichever came last. Stopped before the
    node starts (params_file.KeyGivenTwice, one line, exit 2); any other trouble with the file is
    rcl's to report, or _say_params_files_that_do_not_apply's."""
    from rv12l_dynamics.engine import params_file

    for path in params_file.params_files_of(argv):
        try:
            params_file.read(path)
        except params_file.KeyGivenTwice:
            raise
        except params_file.ParamsFileError:
            pass


def main(argv: list[str] | None = None) -> int:
    """`ros2 run rv12l_dynamics torque_node [--ros-args ...]`."""
    stop = StopOnSignal()
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as err:  # noqa: BLE001 - rcl refusing the command line (RCLError)
        print(f'torque_node: error: ROS 2 refused the arguments: {err}', file=sys.stderr)
        return 2
    node = None
    keep_heap()  # each trajectory's preview, evaluated in blocks, without page faults (heap.py)
    try:
        _refuse_keys_given_twice(sys.argv if argv is None else argv)
        node = TorqueNode()
        _say_params_files_that_do_not_apply(node, sys.argv if argv is None else argv)
        # Everything made so far (rclpy, Pinocchio, numpy: ~40 000 objects) lives as long as
        # the process. Frozen, the collector's full passes no longer walk it: such a pass took
        # 39 ms here (dozens of 1 kHz cycles); gaps of 105-123 ms were seen in the live loop.
        gc.collect()
        gc.freeze()
        # Before spin() makes the executor, whose timer thread inherits policy and affinity.
        for problem in (configure_sched_fifo(node.values['thread_priority'], below=(node.worker_thread_id,)),
                        configure_cpu_affinity(node.values['cpu_affinity'])):
            if problem:
                node.get_logger().warn(problem)
        spin(node, node.values['executor'], stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Rv12lError as err:
        print(f'torque_node: error: {err}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
