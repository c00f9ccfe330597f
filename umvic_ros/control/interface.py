"""The one interface every controller implements (UMVIC and the comparison baselines).

A controller is a plain object, callable in a unit test with numpy arrays:

    ctrl = factory.make_controller("umvic", model, cfg) # cfg: a loaded parameter set (umvic_ros.params)
    ctrl.reset(t0, state)                               # start from the measured pose
    out = ctrl.step(t, state, ref)                      # ref = trajectory.sample(t)
    out.tau                                             # motor torque, as computed (no clamp)
    out.record                                          # every intermediate signal, by name

Nothing here imports rclpy or mujoco. A node converts messages into ``MeasuredState`` and
``Reference``, keeps time and calls ``step``; clamping to the actuator limits, rate limiting
and the safe behaviour on bad input live outside the law (so that "the law's output before
any clamp" can be logged and compared).

Array conventions: 1-D float64 arrays of length n in the model's joint order
(``ArmModel.joint_names``). ``step`` may return views of preallocated buffers that the next
call overwrites: copy what you keep.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np


@dataclass
class MeasuredState:
    """What the robot measures at one instant.

    q, dq:          link position and velocity (rad, rad/s)
    theta, dtheta:  motor position and velocity, referred to the link side through the gear
                    (the paper's th, th'); on Baxter th is reconstructed as q + tau_s / K
    wrench:         optional (6,) external force (N) and torque (Nm) at the hand, in ``base``
                    axes, as sensed (estimate); None when not available
    """

    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    wrench: np.ndarray | None = None


@dataclass
class Reference:
    """The link reference q_d(t) and its time derivatives up to order 4.

    UMVIC uses q, dq, ddq (and the trajectory's smoothness for th_d''); ESP needs d3q and
    d4q. Derivatives a trajectory does not provide are zeros, never missing.
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    d3q: np.ndarray
    d4q: np.ndarray


@dataclass
class ControlOutput:
    """Result of one ``step``.

    tau:    motor torque command (Nm) exactly as the law computed it, before any clamp (the
            controller's buffer: copy it; ``step`` and ``applied`` may overwrite it).
    record: name -> value for every intermediate signal (arrays of length n or floats),
            e.g. ``theta_d``, ``dtheta_d``, ``ddtheta_d``, ``theta_E``, ``q_E``, ``q_ES``,
            ``tau_md``, ``tau_pss``, ``p_ss``, ``p_sse``, ``p_sl``, ``E_psi``, ``V``,
            the gains ``K_PM``, ``K_DM``, ``K_PJ``, ``K_DJ`` and flags / counters.
            Keys are stable for a given controller and mode, so a logger can preallocate.
    """

    tau: np.ndarray
    record: dict[str, np.ndarray | float] = field(default_factory=dict)


class Controller(abc.ABC):
    """Base class of all controllers (``factory.CONTROLLERS`` names them)."""

    #: the controller's name in ``factory.CONTROLLERS``, e.g. "umvic", "motor_pd", "umvic_full_model", "esp"
    name: str = ""

    @classmethod
    @abc.abstractmethod
    def from_config(cls, model, cfg) -> "Controller":
        """Build from the model and a loaded parameter set (``umvic_ros.params.Config``: its
        sections ``umvic``, ``gains``, ``esp``, as the controller needs them)."""

    @abc.abstractmethod
    def reset(self, t: float, state: MeasuredState) -> None:
        """Start (or restart) at time t from the measured state: internal states (E_psi,
        filters, gain ramps) are initialised and gains ramp in from the measured pose."""

    @abc.abstractmethod
    def step(self, t: float, state: MeasuredState, ref: Reference) -> ControlOutput:
        """One control step at time t (s) on the measured state and the reference (model order).
        Returns the unclamped motor torque tau_m (n,) Nm and the record. Implementations raise
        ValueError for inputs of the wrong shape or non-finite inputs or torque."""

    def applied(self, tau: np.ndarray) -> None:
        """The command actually sent for the last step (n,) Nm, model order, after the runtime's
        scale, clamp and rate limit (runtime/loop.py calls it on every step it sends). A
        controller whose state depends on it (UMVIC's energy tank charges what was sent)
        overrides this; the default does nothing."""

    def set_gain_targets(self, targets: Mapping[str, np.ndarray], t: float | None = None) -> None:
        """Ask for new gains (e.g. ``{"K_PJ": array}`` from the contact trigger). Decreases may
        apply at once; increases ramp, per the controller's gain rules. Controllers without
        such gains raise ``KeyError`` naming the gain."""
        raise KeyError(f"{self.name} has no adjustable gains {sorted(targets)}")
