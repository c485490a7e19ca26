"""How closely and how punctually the ROS bridge follows a MoveIt-like FollowJointTrajectory goal.

    python benchmarks/trajectory_tracking.py      # about ten seconds

Everything runs on an in-process emulator with the manual clock, so the figures are simulated time
and do not depend on the machine. The goal is what MoveIt sends (``moveit_like``): a curved 7-joint
path from rest to rest, points every 0.1 s with positions, velocities and accelerations. It goes
through the bridge's core as the node drives it: ``check_goal``, ``start_goal``, then
``step_trajectory`` at 100 Hz. Printed:

* the servo's own lag: the joint servo, streamed the trajectory's positions with no lookahead,
  trails them by this much (position error over planned speed, while cruising);
* per trajectory duration and relative joint limits: whether the goal is accepted (else why), its
  peak speed as a fraction of the robot's, how long after its last time_from_start it succeeded,
  and its largest path deviation (|planned − measured| over the joints and the whole goal).
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from cabinet_emulator import Emulator                      # noqa: E402
from libiiwa import ControlInterface                       # noqa: E402
from ros_bridge import Bridge, BridgeConfig                # noqa: E402
from ros_bridge.interpolation import JointSpline           # noqa: E402
from ros_bridge.messages import joint_names, time_msg      # noqa: E402
from ros_bridge.trajectory import MAX_JOINT_VELOCITY       # noqa: E402

NAMES = joint_names()
TRAVEL = (0.6, 0.4, -0.5, 0.5, 0.7, -0.6, 0.8)             # rad
BEND = (0.1, -0.15, 0.1, 0.0, -0.1, 0.1, 0.0)              # rad, the path's sideways sweep
T0 = 100.0                                                 # s, the clock when a goal starts


def point(t, positions, velocities=(), accelerations=()) -> dict:
    return {"positions": [float(v) for v in positions], "velocities": [float(v) for v in velocities],
            "accelerations": [float(v) for v in accelerations], "effort": [], "time_from_start": time_msg(t)}


def goal(names, points, stamp=0.0, path=(), tolerance=(), goal_time=0.0) -> dict:
    return {"trajectory": {"header": {"stamp": time_msg(stamp), "frame_id": ""}, "joint_names": list(names),
                           "points": list(points)},
            "path_tolerance": list(path), "goal_tolerance": list(tolerance), "goal_time_tolerance": time_msg(goal_time)}


def moveit_like(start, duration=2.0, travel=TRAVEL, bend=BEND, dt=0.1, names=NAMES, derivatives=2) -> dict:
    """A curved joint path q(s) = start + travel·s + bend·sin(πs), timed by a trapezoidal s(t) with
    ramps of a quarter of the duration, sampled every ``dt`` with positions and (``derivatives``
    2, 1, 0) velocities and accelerations, from rest to rest: the shape of MoveIt's output."""
    start, travel, bend = (np.asarray(v, dtype=float) for v in (start, travel, bend))
    ramp, scale = duration / 4, 1.0 / (duration - duration / 4)
    points = []
    for t in np.linspace(0.0, duration, int(round(duration / dt)) + 1):
        if t < ramp:
            s, sd, sdd = 0.5 * t * t / ramp, t / ramp, 1 / ramp
        elif t < duration - ramp:
            s, sd, sdd = 0.5 * ramp + (t - ramp), 1.0, 0.0
        else:
            r = duration - t
            s, sd, sdd = duration - ramp - 0.5 * r * r / ramp, r / ramp, -1 / ramp
        s, sd, sdd = s * scale, sd * scale, sdd * scale
        tangent = travel + bend * math.pi * math.cos(math.pi * s)
        q = start + travel * s + bend * math.sin(math.pi * s)
        qd = tangent * sd
        qdd = tangent * sdd - bend * math.pi ** 2 * math.sin(math.pi * s) * sd ** 2
        points.append(point(t, q, *([qd, qdd][:derivatives])))
    return goal(names, points)


class GoalRun:
    """A goal started and stepped every ``dt`` of simulated time until it ends.

    ``outcome``, ``steps`` (each Step), ``duration`` (s from the start to the step that ended it)."""

    def __init__(self, emulator, bridge, goal, dt=0.01, limit=10.0, now=T0, during=None):
        decision = bridge.start_goal(goal, now)
        if not decision.accepted:
            raise ValueError(f"the goal did not start: {decision.error_string}")
        self.goal_id, self.steps = decision.goal_id, []
        for k in range(1, int(round(limit / dt)) + 1):
            emulator.advance(dt)
            if during is not None:
                during(k * dt)
            step = bridge.step_trajectory(now + k * dt)
            self.steps.append(step)
            if step.outcome is not None:
                self.outcome, self.duration = step.outcome, k * dt
                return
        raise TimeoutError(f"the goal did not end within {limit} s")

    @property
    def deviation(self) -> float:
        """The largest |planned − measured| position over the goal's joints [rad]."""
        return max(np.abs(s.feedback["error"]["positions"]).max() for s in self.steps if s.feedback)

    @property
    def targets(self) -> list:
        return [c.args[0] for s in self.steps for c in s.commands if c.method == "command_joint_position"]


def servo_lag(duration=4.0, rate=100.0) -> tuple:
    """(lag [s], speed [rad/s]): how far the joint servo trails a trajectory streamed to it as is,
    averaged over the joints and the cruise (the middle half of the trajectory)."""
    with Emulator() as emulator:
        client = emulator.client(timeout=20.0)
        for limit in (client.set_desired_joint_velocity_rel, client.set_desired_joint_acceleration_rel,
                      client.set_desired_joint_jerk_rel):
            limit(1.0)
        client.set_control_interface(ControlInterface.SERVO)
        start = client.state().joint_position
        points = moveit_like(start, duration, bend=np.zeros(7))["trajectory"]["points"]
        spline = JointSpline([p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] * 1e-9 for p in points],
                             [p["positions"] for p in points], [p["velocities"] for p in points],
                             [p["accelerations"] for p in points])
        lags, speeds = [], []
        for k in range(int(duration * rate)):
            t = k / rate
            q, v, _ = spline.sample(t)
            client.command_joint_position(q.tolist())
            if 0.3 * duration < t < 0.7 * duration:
                trailing = q - client.state(refresh=False).joint_position
                lags.append(np.mean(trailing / v))
                speeds.append(np.abs(v).mean())
            emulator.advance(1.0 / rate)
        return float(np.mean(lags)), float(np.mean(speeds))


def measure(duration: float, relative: float) -> dict:
    with Emulator() as emulator:
        client = emulator.client(timeout=20.0)
        bridge = Bridge(client, BridgeConfig(role="connect", joint_velocity_rel=relative,
                                             joint_acceleration_rel=relative))
        bridge.start()
        plan = moveit_like(client.state().joint_position, duration)
        peak = max(np.abs(np.array(p["velocities"]) / MAX_JOINT_VELOCITY["iiwa14"]).max()
                   for p in plan["trajectory"]["points"])
        row = {"duration": duration, "relative": relative, "peak": peak}
        decision = bridge.check_goal(plan, T0)
        if not decision.accepted:
            return {**row, "refused": decision.error_string}
        run = GoalRun(emulator, bridge, plan)
        return {**row, "status": run.outcome.status, "late": run.duration - duration, "deviation": run.deviation,
                "why": run.outcome.error_string}


def main() -> None:
    for duration in (4.0, 2.0):
        lag, speed = servo_lag(duration)
        print(f"joint servo lag, a {duration:g} s trajectory streamed as is at 100 Hz: {lag * 1000:.0f} ms "
              f"(mean over the joints, cruising at {speed:.2f} rad/s on average)")
    print()
    print("| duration | joint_*_rel | peak speed / robot's | outcome | ended after the last point | path deviation |")
    print("|---|---|---|---|---|---|")
    for relative in (0.5, 1.0):
        for duration in (1.0, 1.5, 2.0, 3.0, 4.0):
            r = measure(duration, relative)
            head = f"| {duration:g} s | {relative:g} | {r['peak']:.2f} |"
            if "refused" in r:
                print(f"{head} rejected: {r['refused'].split(': ', 1)[1].split(' (')[0]} | | |")
            else:
                print(f"{head} {r['status']} {r['why']} | {r['late'] * 1000:+.0f} ms | {r['deviation'] * 1000:.1f} mrad |")


if __name__ == "__main__":
    main()
