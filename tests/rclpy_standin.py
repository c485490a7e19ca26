"""A stand-in for the parts of rclpy that ros_bridge.node uses, so the node runs in tests without ROS.

Message classes are built from rosbags' ROS 2 Humble definitions (plus our .srv files and
control_msgs' FollowJointTrajectory, which the typestore lacks). The behaviour follows rclpy
(Humble, Jazzy) where the node depends on it — as read from rclpy's sources, not verified against a
running rclpy here:

* ``MultiThreadedExecutor(num_threads=None)`` runs callbacks on a pool of ``num_threads`` workers,
  by default the machine's CPU count (``WORLD.cpus``, 1 unless a test says otherwise).
* Callback groups: a mutually exclusive group runs one of its callbacks at a time, a reentrant
  group any number. An entity created without a group is in the node's default group, which is
  mutually exclusive.
* A timer that comes due while its callback cannot start (group busy, no free worker) runs once
  when it can: missed periods are not queued (rcl_timer_call). In a reentrant group a timer can
  start again while its previous call still runs.
* ActionServer: a goal request runs ``goal_callback`` in the server's group; on ACCEPT rclpy creates
  the goal handle (rcl_action_accept_new_goal, which may fail: ``WORLD.fail_next_accept``), answers,
  then calls ``handle_accepted_callback``, whose default is ``goal_handle.execute()``: the execute
  callback then runs as an executor task — in no callback group — and holds a worker until it
  returns. A goal still active when it returns is aborted ("Goal state not set, assuming aborted");
  an exception in it is logged with its traceback (``WORLD.tracebacks``). A cancel request runs
  ``cancel_callback`` for a goal that has not ended; ACCEPT moves the goal to CANCELING.
* ServerGoalHandle: succeed/abort/canceled follow rcl_action's state machine (canceled only from
  CANCELING); they, and publish_feedback, raise once the context is shut down.
* Time is simulated: ``Executor.spin_once`` starts what is ready, waits for the short callbacks it
  started (not execute tasks), then advances the clock by ``WORLD.dt`` (and calls ``WORLD.tick``,
  which advances the emulator), so timers fire at their periods of simulated time.
* SIGINT: at ``WORLD.interrupt_at`` (simulated s) the context is shut down and ``spin()`` raises
  KeyboardInterrupt, as rclpy's signal handler does.
"""

from __future__ import annotations

import array
import collections
import enum
import threading
import time
import traceback
import types
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

SRV_DIR = Path(__file__).resolve().parents[1] / "ros_bridge" / "libiiwa_msgs" / "srv"
STORE = get_typestore(Stores.ROS2_HUMBLE)
WALL_LIMIT = 20.0        # s of wall time any wait may take before the stand-in calls it a hang

# control_msgs (Humble) FollowJointTrajectory, which the typestore lacks.
CONTROL_MSGS = {
    "control_msgs/msg/JointTolerance": "string name\nfloat64 position\nfloat64 velocity\nfloat64 acceleration\n",
    "control_msgs/msg/JointComponentTolerance":
        "string joint_name\nuint16 component\nfloat64 position\nfloat64 velocity\nfloat64 acceleration\n",
    "control_msgs/msg/FollowJointTrajectoryGoal":
        "trajectory_msgs/JointTrajectory trajectory\ntrajectory_msgs/MultiDOFJointTrajectory multi_dof_trajectory\n"
        "control_msgs/JointTolerance[] path_tolerance\ncontrol_msgs/JointComponentTolerance[] component_path_tolerance\n"
        "control_msgs/JointTolerance[] goal_tolerance\ncontrol_msgs/JointComponentTolerance[] component_goal_tolerance\n"
        "builtin_interfaces/Duration goal_time_tolerance\n",
    "control_msgs/msg/FollowJointTrajectoryResult": "int32 error_code\nstring error_string\n",
    "control_msgs/msg/FollowJointTrajectoryFeedback":
        "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint desired\n"
        "trajectory_msgs/JointTrajectoryPoint actual\ntrajectory_msgs/JointTrajectoryPoint error\n"
        "string[] multi_dof_joint_names\ntrajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_desired\n"
        "trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_actual\n"
        "trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error\n",
}
EXTRA = {}
for _name, _text in CONTROL_MSGS.items():
    EXTRA.update({_name: fields for fields in (v[1] for v in get_types_from_msg(_text, _name).values())})
for _path in SRV_DIR.glob("*.srv"):
    _request, _response = _path.read_text().split("---")
    for _part, _text in (("Request", _request), ("Response", _response)):
        _name = f"libiiwa_msgs/msg/{_path.stem}_{_part}"
        EXTRA.update({_name: v[1] for v in get_types_from_msg(_text, _name).values()})
EXTRA.update({"std_srvs/msg/Empty_Request": [], "std_srvs/msg/Empty_Response": [],
              "std_srvs/msg/Trigger_Request": [], "std_msgs/msg/Empty": [],
              "std_srvs/msg/SetBool_Request": [("data", (Nodetype.BASE, ("bool", 0)))]})
EXTRA["std_srvs/msg/SetBool_Response"] = EXTRA["std_srvs/msg/Trigger_Response"] = [
    ("success", (Nodetype.BASE, ("bool", 0))), ("message", (Nodetype.BASE, ("string", 0)))]

_CLASSES = {}


def message_class(typename):
    """A class shaped like rclpy's generated messages: defaults, get_fields_and_field_types()."""
    if typename in _CLASSES:
        return _CLASSES[typename]
    fields = EXTRA[typename] if typename in EXTRA else STORE.fielddefs[typename][1]

    def __init__(self):
        for name, (nodetype, detail) in fields:
            if nodetype == Nodetype.BASE:
                value = {"string": "", "bool": False, "float64": 0.0, "float32": 0.0}.get(detail[0], 0)
            elif nodetype == Nodetype.NAME:
                value = message_class(detail)()
            elif detail[0][0] == Nodetype.BASE and detail[0][1][0] == "float64":
                value = array.array("d")
            else:
                value = []
            setattr(self, name, value)

    cls = type(typename.rsplit("/", 1)[-1], (), {
        "__init__": __init__, "__repr__": lambda self: f"{typename}({vars(self)})",
        "get_fields_and_field_types": classmethod(lambda c: {name: "?" for name, _ in fields})})
    _CLASSES[typename] = cls
    return cls


def service_class(package, name):
    return type(name, (), {"Request": message_class(f"{package}/msg/{name}_Request"),
                           "Response": message_class(f"{package}/msg/{name}_Response")})


# -- the simulated world ----------------------------------------------------------------------------------

class World:
    def __init__(self):
        self.cpus = 1
        self.time_ns = 1_000_000_000_000       # the clock starts at 1000 s
        self.dt = 0.01
        self.tick = None                      # called with dt before the clock moves
        self.interrupt_at = None              # simulated s
        self.scheduled = []                   # (simulated s, function): run by spin_once when due
        self.fail_next_accept = False
        self.context_ok = False
        self.tracebacks = []                  # exceptions that escaped a callback

    @property
    def now(self) -> float:
        return self.time_ns * 1e-9

    def shutdown_context(self):
        self.context_ok = False


WORLD = World()


class Time:
    def __init__(self, nanoseconds):
        self.nanoseconds = nanoseconds

    def seconds_nanoseconds(self):
        return divmod(self.nanoseconds, 1_000_000_000)


class Clock:
    def now(self):
        return Time(WORLD.time_ns)


class Logger:
    def __init__(self):
        self.lines = []

    def _log(self, level):
        return lambda text, **options: self.lines.append((level, text))

    def __getattr__(self, level):
        if level in ("info", "warning", "error", "debug"):
            return self._log(level)
        raise AttributeError(level)


# -- callback groups, timers, the executor ------------------------------------------------------------------

class CallbackGroup:
    exclusive = False

    def __init__(self):
        self.running = 0

    def can_run(self):
        return not (self.exclusive and self.running)


class MutuallyExclusiveCallbackGroup(CallbackGroup):
    exclusive = True


class ReentrantCallbackGroup(CallbackGroup):
    pass


class Timer:
    def __init__(self, period, callback, group):
        self.period_ns = int(round(period * 1e9))
        self.callback, self.group = callback, group
        self.next_ns = WORLD.time_ns + self.period_ns
        self.pending = False
        self.calls = 0


class _Work:
    def __init__(self, function, group, short=True, timer=None):
        self.function, self.group, self.short, self.timer = function, group, short, timer


class Executor:
    """MultiThreadedExecutor."""

    def __init__(self, num_threads=None):
        self.num_threads = WORLD.cpus if num_threads is None else num_threads
        self._pool = ThreadPoolExecutor(self.num_threads)
        self._changed = threading.Condition()
        self._queue = collections.deque()
        self.nodes = []
        self.busy = 0             # workers in use
        self._short_running = 0
        self._futures = []
        self._shut = False

    def add_node(self, node):
        node.executor = self
        self.nodes.append(node)

    def create_task(self, function, *args):
        with self._changed:
            self._queue.append(_Work(lambda: function(*args), None, short=False))

    def request(self, function, group):
        with self._changed:
            self._queue.append(_Work(function, group))

    def _run(self, work):
        try:
            work.function()
        except Exception:
            WORLD.tracebacks.append(traceback.format_exc())
        finally:
            with self._changed:
                self.busy -= 1
                if work.group is not None:
                    work.group.running -= 1
                if work.short:
                    self._short_running -= 1
                self._changed.notify_all()

    def _start_ready(self):
        """Start what can start, in order; True if anything started."""
        started = False
        with self._changed:
            for node in self.nodes:
                for timer in node.timers:
                    if WORLD.time_ns >= timer.next_ns and not timer.pending:
                        timer.pending = True
                        self._queue.append(_Work(timer.callback, timer.group, timer=timer))
            for work in list(self._queue):
                if self.busy >= self.num_threads or self._shut:
                    break
                if work.group is not None and not work.group.can_run():
                    continue
                self._queue.remove(work)
                if work.timer is not None:      # rcl_timer_call: the next call after now, missed ones dropped
                    timer = work.timer
                    timer.pending, timer.calls = False, timer.calls + 1
                    while timer.next_ns <= WORLD.time_ns:
                        timer.next_ns += timer.period_ns
                self.busy += 1
                if work.group is not None:
                    work.group.running += 1
                if work.short:
                    self._short_running += 1
                self._futures.append(self._pool.submit(self._run, work))
                started = True
        return started

    def spin_once(self):
        for entry in [e for e in WORLD.scheduled if WORLD.now >= e[0]]:
            WORLD.scheduled.remove(entry)
            entry[1]()
        if WORLD.interrupt_at is not None and WORLD.now >= WORLD.interrupt_at:
            WORLD.interrupt_at = None
            WORLD.shutdown_context()
            raise KeyboardInterrupt
        while True:                         # what finishes may let queued work start
            started = self._start_ready()
            with self._changed:
                done = self._changed.wait_for(lambda: self._short_running == 0, WALL_LIMIT)
            assert done, "a callback did not return: the stand-in calls it a hang"
            if not started:
                break
        if WORLD.tick is not None:
            WORLD.tick(WORLD.dt)
        WORLD.time_ns += int(round(WORLD.dt * 1e9))

    def spin(self):
        while WORLD.context_ok and not self._shut:
            self.spin_once()

    def spin_until(self, done, seconds):
        """Spin until done() or ``seconds`` of simulated time; done()'s last value."""
        end = WORLD.now + seconds
        while not done() and WORLD.now < end:
            self.spin_once()
        return done()

    def shutdown(self, timeout_sec=None):
        """Stop starting callbacks and wait for the running ones; False if they outlast the timeout."""
        self._shut = True
        deadline = time.monotonic() + (WALL_LIMIT if timeout_sec is None else timeout_sec)
        for future in self._futures:
            try:
                future.result(timeout=max(0.0, deadline - time.monotonic()))
            except Exception:
                return False
        self._pool.shutdown(wait=False)
        return True


class ExternalShutdownException(Exception):
    pass


# -- node, parameters, publishers ------------------------------------------------------------------------------

class ParameterType:
    PARAMETER_NOT_SET, PARAMETER_BOOL, PARAMETER_INTEGER, PARAMETER_DOUBLE, PARAMETER_STRING = range(5)


def _parameter_type(value):
    return {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
            float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}[type(value)]


class ParameterDescriptor:
    def __init__(self, name="", type=0, description="", read_only=False, dynamic_typing=False):
        self.name, self.type, self.description = name, type, description
        self.read_only, self.dynamic_typing = read_only, dynamic_typing


class Parameter:
    def __init__(self, value):
        self.value = value


class Publisher:
    def __init__(self, msg_type, topic):
        self.msg_type, self.topic, self.messages = msg_type, topic, []

    def publish(self, message):
        self.messages.append(message)


class Node:
    overrides = {}            # parameter overrides, as --ros-args -p or a parameters file give them

    def __init__(self, name):
        self.name = name
        self.logger = Logger()
        self.parameters, self.descriptors = {}, {}
        self.publishers, self.subscriptions, self.services = {}, {}, {}
        self.timers, self.action_servers = [], []
        self.default_callback_group = MutuallyExclusiveCallbackGroup()
        self.executor = None
        self.destroyed = False

    def declare_parameter(self, name, value, descriptor=None):
        descriptor = descriptor or ParameterDescriptor()
        value = self.overrides.get(name, value)
        # rclpy writes into the descriptor it is given (Node._apply_descriptor)
        descriptor.name = name
        if descriptor.dynamic_typing:
            descriptor.type = _parameter_type(value)
        elif descriptor.type == ParameterType.PARAMETER_NOT_SET:
            descriptor.type = _parameter_type(value)
        elif descriptor.type != _parameter_type(value):
            raise TypeError(f"InvalidParameterTypeException: {name}")
        self.parameters[name], self.descriptors[name] = Parameter(value), descriptor
        return self.parameters[name]

    def describe_parameter(self, name):
        return self.descriptors[name]

    def get_parameter(self, name):
        return self.parameters[name]

    def get_logger(self):
        return self.logger

    def get_clock(self):
        return Clock()

    def create_publisher(self, msg_type, topic, qos):
        self.publishers[topic] = Publisher(msg_type, topic)
        return self.publishers[topic]

    def create_subscription(self, msg_type, topic, callback, qos, callback_group=None):
        self.subscriptions[topic] = (msg_type, callback, callback_group or self.default_callback_group)

    def create_service(self, srv_type, name, callback, callback_group=None):
        self.services[name] = (srv_type, callback, callback_group or self.default_callback_group)

    def create_timer(self, period, callback, callback_group=None):
        timer = Timer(period, callback, callback_group or self.default_callback_group)
        self.timers.append(timer)
        return timer

    def destroy_node(self):
        self.destroyed = True


# -- actions -------------------------------------------------------------------------------------------------

class GoalResponse(enum.Enum):
    REJECT = 1
    ACCEPT = 2


class CancelResponse(enum.Enum):
    REJECT = 1
    ACCEPT = 2


_TRANSITIONS = {("ACCEPTED", "execute"): "EXECUTING", ("ACCEPTED", "cancel"): "CANCELING",
                ("EXECUTING", "cancel"): "CANCELING", ("EXECUTING", "succeed"): "SUCCEEDED",
                ("EXECUTING", "abort"): "ABORTED", ("CANCELING", "succeed"): "SUCCEEDED",
                ("CANCELING", "abort"): "ABORTED", ("CANCELING", "canceled"): "CANCELED"}


class ServerGoalHandle:
    def __init__(self, server, request, client):
        self._server, self.request, self.client = server, request, client
        self.status = "ACCEPTED"
        self.feedback = []

    @property
    def is_active(self):
        return self.status in ("ACCEPTED", "EXECUTING", "CANCELING")

    @property
    def is_cancel_requested(self):
        return self.status == "CANCELING"

    def _update(self, event):
        # rclpy updates the state, then publishes the goal status, which fails on a shut-down context
        key = (self.status, event)
        if key not in _TRANSITIONS:
            raise RuntimeError(f"goal handle: invalid transition {event} from {self.status}")
        self.status = _TRANSITIONS[key]
        if not WORLD.context_ok:
            raise RuntimeError("Failed to publish the goal status: the context is not valid")

    def execute(self, execute_callback=None):
        self._update("execute")
        self._server.node.executor.create_task(self._server._execute_goal, self)

    def publish_feedback(self, feedback):
        if not WORLD.context_ok:
            raise RuntimeError("publish_feedback: the context is not valid")
        self.feedback.append(feedback)

    def succeed(self):
        self._update("succeed")

    def abort(self):
        self._update("abort")

    def canceled(self):
        self._update("canceled")


class ClientGoal:
    """What an action client sees of one goal."""

    def __init__(self, request):
        self.request = request
        self.accepted = None              # None until answered
        self.handle = None
        self.result = None
        self.status = None
        self.cancel_response = None
        self.done = threading.Event()


class ActionServer:
    def __init__(self, node, action_type, name, execute_callback, callback_group=None, goal_callback=None,
                 handle_accepted_callback=None, cancel_callback=None, **qos):
        node.action_servers.append(self)
        self.node, self.action_type, self.name = node, action_type, name
        self.execute_callback = execute_callback
        self.group = callback_group or node.default_callback_group
        self.goal_callback = goal_callback or (lambda request: GoalResponse.ACCEPT)
        self.handle_accepted_callback = handle_accepted_callback or (lambda handle: handle.execute())
        self.cancel_callback = cancel_callback or (lambda handle: CancelResponse.REJECT)

    def send_goal(self, request):
        """A client's send_goal_async: the request goes through the executor."""
        client = ClientGoal(request)

        def goal_request():
            if self.goal_callback(request) != GoalResponse.ACCEPT:
                client.accepted = False
                client.done.set()
                return
            if WORLD.fail_next_accept:     # rcl_action_accept_new_goal failed: no handle, no execution
                WORLD.fail_next_accept = False
                client.accepted = False
                client.done.set()
                raise RuntimeError("Failed to accept new goal")
            client.handle = ServerGoalHandle(self, request, client)
            client.accepted = True
            self.handle_accepted_callback(client.handle)

        self.node.executor.request(goal_request, self.group)
        return client

    def cancel(self, client):
        """A client's cancel_goal_async."""
        def cancel_request():
            handle = client.handle
            if handle is None or not handle.is_active:
                client.cancel_response = CancelResponse.REJECT
                return
            client.cancel_response = self.cancel_callback(handle)
            if client.cancel_response == CancelResponse.ACCEPT:
                handle._update("cancel")

        self.node.executor.request(cancel_request, self.group)

    def _execute_goal(self, handle):
        try:
            result = self.execute_callback(handle)
        except Exception:
            WORLD.tracebacks.append(traceback.format_exc())
            result = self.action_type.Result()
        if handle.is_active:
            self.node.logger.warning("Goal state not set, assuming aborted")
            handle.abort()
        handle.client.result, handle.client.status = result, handle.status
        handle.client.done.set()


# -- the modules ----------------------------------------------------------------------------------------------

def fake_modules():
    """{module name: module} to put in sys.modules; WORLD is reset."""
    WORLD.__init__()

    def init(args=None):
        WORLD.context_ok = True

    def shutdown():
        if not WORLD.context_ok:
            raise RuntimeError("rcl_shutdown already called")
        WORLD.shutdown_context()

    rclpy = types.ModuleType("rclpy")
    rclpy.init, rclpy.ok, rclpy.shutdown = init, lambda: WORLD.context_ok, shutdown
    executors = types.SimpleNamespace(MultiThreadedExecutor=Executor, ExternalShutdownException=ExternalShutdownException)
    rclpy.executors = executors
    follow = type("FollowJointTrajectory", (), {
        "Goal": message_class("control_msgs/msg/FollowJointTrajectoryGoal"),
        "Result": message_class("control_msgs/msg/FollowJointTrajectoryResult"),
        "Feedback": message_class("control_msgs/msg/FollowJointTrajectoryFeedback")})
    return {
        "rclpy": rclpy,
        "rclpy.node": types.SimpleNamespace(Node=Node),
        "rclpy.action": types.SimpleNamespace(ActionServer=ActionServer, GoalResponse=GoalResponse,
                                              CancelResponse=CancelResponse),
        "rclpy.callback_groups": types.SimpleNamespace(MutuallyExclusiveCallbackGroup=MutuallyExclusiveCallbackGroup,
                                                       ReentrantCallbackGroup=ReentrantCallbackGroup),
        "rclpy.executors": executors,
        "rclpy.qos": types.SimpleNamespace(QoSProfile=lambda depth: ("reliable", depth),
                                           qos_profile_sensor_data=("best_effort", 5)),
        "rcl_interfaces": types.ModuleType("rcl_interfaces"),
        "rcl_interfaces.msg": types.SimpleNamespace(ParameterDescriptor=ParameterDescriptor, ParameterType=ParameterType),
        "control_msgs": types.ModuleType("control_msgs"),
        "control_msgs.action": types.SimpleNamespace(FollowJointTrajectory=follow),
        "geometry_msgs": types.ModuleType("geometry_msgs"),
        "geometry_msgs.msg": types.SimpleNamespace(**{n: message_class(f"geometry_msgs/msg/{n}")
                                                      for n in ("Pose", "PoseStamped", "WrenchStamped", "Point")}),
        "sensor_msgs": types.ModuleType("sensor_msgs"),
        "sensor_msgs.msg": types.SimpleNamespace(JointState=message_class("sensor_msgs/msg/JointState")),
        "std_msgs": types.ModuleType("std_msgs"),
        "std_msgs.msg": types.SimpleNamespace(Empty=message_class("std_msgs/msg/Empty")),
        "std_srvs": types.ModuleType("std_srvs"),
        "std_srvs.srv": types.SimpleNamespace(**{n: service_class("std_srvs", n) for n in ("Empty", "SetBool", "Trigger")}),
        "libiiwa_msgs": types.ModuleType("libiiwa_msgs"),
        "libiiwa_msgs.srv": types.SimpleNamespace(**{p.stem: service_class("libiiwa_msgs", p.stem)
                                                     for p in SRV_DIR.glob("*.srv")}),
    }
