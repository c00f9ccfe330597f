"""The bar-then-button task of the paper's section VI.D: a second predetermined trajectory that
starts once the controller's own forward kinematics says the wrist is above the bar.

Paper (VI.D): "move upwards towards a horizontal bar, sense the contact, activate VIC to
negotiate the obstacle, and once the wrist has moved to a Cartesian position above the bar,
activate a new trajectory to move the wrist towards an emergency button"; "the exact same,
predetermined, link-position trajectories are employed, and these are not modified at any
phase". Here:

* trajectory 1 is the ``trajectory`` section (control/trajectory.py), unchanged;
* the switch rule is ``bar_passed`` of the world (umvic_ros/sim/worlds.py, ``World.bar_passed``)
  evaluated on the CONTROLLER side: p = ``ArmModel.frame_pose(q_measured, frame)`` (default
  ``left_wrist``), switch at the first control step with ``(p - bar_center) . bar_normal >
  bar_radius`` ("beyond the bar along the hand's direction of motion", which is "above" for a
  forward-and-up path). The bar's numbers are parameters (what the robot is told about its
  workspace), never MuJoCo state;
* trajectory 2 (``then``): rest-to-rest waypoints (control/trajectory.py ``WaypointTrajectory``)
  from the reference q_d1(t_s) at the switch time t_s, reaching ``then.waypoints[k]`` at
  t_s + ``then.waypoint_times[k]``. Trajectory 1 keeps running underneath and is blended out
  with the 9th-order smoothstep b(s), s = (t - t_s) / ``then.blend_time``:
  q_d = q_d1 + b (q_d2 - q_d1), derivatives by Leibniz' rule; since b's derivatives 1..4 vanish
  at s = 0 and q_d2(t_s) = q_d1(t_s), q_d stays C4 across the switch (no reference jump);
  after the blend q_d = q_d2 exactly. Both trajectories and the switch rule are fixed before
  the run; only the switch TIME depends on the measured motion, as in the paper.

Configuration (the ``task`` section; off unless ``enabled``)::

    task:
      enabled: true
      frame: left_wrist                  # model frame whose origin is tested
      bar_center: [x, y, z]              # m, base frame (world bar_button's resolved bar)
      bar_normal: [nx, ny, nz]           # unit (normalised on load), the hand's motion direction
      bar_radius: 0.02                   # m
      then:
        waypoints: [...]                 # rows of n values (``joints`` order), flattened
        waypoint_times: [...]            # s after the switch, increasing
        blend_time: 0.5                  # s

Pure numpy + the model (no rclpy, no MuJoCo).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umvic_ros.control.interface import Reference
from umvic_ros.control.trajectory import Trajectory, WaypointTrajectory, h9, check_limits

_BINOM = ((1,), (1, 1), (1, 2, 1), (1, 3, 3, 1), (1, 4, 6, 4, 1))


@dataclass(frozen=True)
class TaskConfig:
    """The validated ``task`` section (built by ``umvic_ros.params``).

    enabled: switch rule on/off; frame: model frame whose origin is tested; bar_center: (3,) m,
    base frame; bar_normal: (3,) unit vector; bar_radius: m; waypoints: (m, n) rad, model order;
    waypoint_times: (m,) s after the switch, increasing; blend_time: s (> 0).
    """

    enabled: bool
    frame: str
    bar_center: np.ndarray
    bar_normal: np.ndarray
    bar_radius: float
    waypoints: np.ndarray  # (m, n) model order
    waypoint_times: np.ndarray
    blend_time: float

    def bar_passed(self, p: np.ndarray) -> bool:
        """``World.bar_passed`` with the configured bar: (p - c) . n > r."""
        return bool((np.asarray(p, float) - self.bar_center) @ self.bar_normal > self.bar_radius)


class SwitchedTrajectory:
    """Trajectory 1 until :meth:`observe` sees the wrist beyond the bar, then the blend into
    trajectory 2 (module docstring). ``sample(t)`` has the ``Trajectory`` contract (the same
    Reference object every call)."""

    def __init__(self, first: Trajectory, task: TaskConfig, model):
        self.first = first
        self.task = task
        self.model = model
        self.n = first.n
        self.t0 = first.t0
        self.second: WaypointTrajectory | None = None
        self.t_switch: float | None = None
        self._D = np.zeros((5, self.n))
        self.ref = Reference(*self._D)
        self._frame_id = model.frame_id(task.frame)  # a name lookup per step otherwise

    @property
    def switched(self) -> bool:
        """Whether trajectory 2 has started (``t_switch`` is then its start time, s)."""
        return self.second is not None

    @property
    def revision(self) -> int:
        """0 before the switch, 1 after: a sample for some t taken before the switch is not the
        sample for that t after it (``runtime.reference.LastSample``)."""
        return 0 if self.second is None else 1

    def observe(self, t: float, q: np.ndarray) -> bool:
        """Test the rule on the measured q (n,) rad, model order, at time t (s); start trajectory
        2 the first time it holds. Returns True at the switching step only.

        Raises:
            TrajectoryError: trajectory 2 from q_d1(t) leaves the joint or velocity limits.
        """
        if self.second is not None:
            return False
        p, _ = self.model.frame_pose(q, self._frame_id)
        if not self.task.bar_passed(p):
            return False
        q_start = np.array(self.first.sample(t).q, dtype=float)
        second = WaypointTrajectory(q_start, t, times=self.task.waypoint_times, waypoints=self.task.waypoints,
                                    joint_names=list(self.model.joint_names))
        check_limits(second, self.model)
        self.second, self.t_switch = second, float(t)
        return True

    def sample(self, t: float) -> Reference:
        """q_d and its derivatives 1..4 at time t (s), model order: trajectory 1, the blend, then
        trajectory 2 (module docstring). Returns the same object every call."""
        r1 = self.first.sample(t)
        D = self._D
        if self.second is None:
            for k, a in enumerate((r1.q, r1.dq, r1.ddq, r1.d3q, r1.d4q)):
                D[k] = a
            return self.ref
        A = np.array([r1.q, r1.dq, r1.ddq, r1.d3q, r1.d4q])
        r2 = self.second.sample(t)
        X = np.array([r2.q, r2.dq, r2.ddq, r2.d3q, r2.d4q]) - A
        T = self.task.blend_time
        s = (float(t) - self.t_switch) / T
        if s >= 1.0:
            D[:] = A + X
            return self.ref
        h = h9(s)
        b = [h[j] / T**j for j in range(5)]
        for k in range(5):
            D[k] = A[k] + sum(_BINOM[k][j] * b[j] * X[k - j] for j in range(k + 1))
        return self.ref


def with_task(task: "TaskConfig | None", model, traj):
    """``traj`` wrapped in a :class:`SwitchedTrajectory` when ``task`` is given and enabled."""
    if task is None or not task.enabled:
        return traj
    return SwitchedTrajectory(traj, task, model)
