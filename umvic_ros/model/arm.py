"""The arm's rigid-body model from the URDF (pinocchio), plus its SEA parameters.

UMVIC needs only the gravity torque g(q) and its time derivatives along the reference,
paper eqs. (9), (32), (33):

    th_d   = q_d   + K^-1 g(q_d)
    th_d'  = q_d'  + K^-1 d/dt g(q_d)      d/dt g   = G q'
    th_d'' = q_d'' + K^-1 d2/dt2 g(q_d)    d2/dt2 g = G q'' + (d/dt G) q'

with G = dg/dq. M(q) and C(q, q') are here too, for baselines, for logging V (eq. 13) and for
tests; the UMVIC law itself must not call them.

Sign convention (pinocchio's): ``M q'' + C q' + g(q) = tau``, so g is the torque gravity
exerts *against* the joints, i.e. the torque needed to hold the arm still. At q = 0 (arm
stretched out horizontally) g_s1 = -52.88 Nm.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from umvic_ros.model.sea import DescriptionError, SeaParameters
from umvic_ros.paths import config_path, urdf_path

#: Step of the directional central difference used for (d/dt G) q' (rad along a unit vector).
#: Truncation error ~ h^2/6 |d^4 g| ~ 1e-9 relative; round-off ~ eps/h ~ 1e-12.
DG_STEP = 1e-4


class ArmModel:
    """Pinocchio model of the arm's actuated joints, with the matching SEA parameters.

    All methods take and return numpy float arrays in ``joint_names`` order (the URDF's
    tree order, which for the Baxter arm is left_s0 .. left_w2). Returned arrays are fresh
    copies unless stated otherwise.
    """

    def __init__(
        self,
        urdf: str | Path | None = None,
        sea: SeaParameters | str | Path | None = None,
        *,
        urdf_string: str | None = None,
        tip_frame: str = "left_hand",
        joints: Sequence[str] | None = None,
    ) -> None:
        """Args:
            urdf: URDF file (default ``urdf/baxter_left_arm.urdf``); ignored with ``urdf_string``.
            sea: ``SeaParameters`` (reordered to the URDF's joints) or a SEA file (default
                ``config/sea_arm.yaml``).
            urdf_string: the URDF as text instead of a file.
            tip_frame: the default frame of ``frame_pose`` / ``frame_jacobian`` ("" or None: none).
            joints: the arm's joints (any order); every other movable joint of the URDF (the
                other arm, head, grippers of a whole-robot description) is locked at its
                neutral position (0) and leaves the model. None: every joint of the URDF.
        Raises:
            DescriptionError: a requested joint that the URDF lacks, joints other than
                revolute/prismatic, SEA parameters missing for a joint, URDF effort limits that
                differ from the SEA tau_max, or no such tip frame.
        """
        if urdf_string is not None:
            self.model = pin.buildModelFromXML(urdf_string)
            self.urdf_path = None
        else:
            self.urdf_path = Path(urdf) if urdf is not None else urdf_path()
            self.model = pin.buildModelFromUrdf(str(self.urdf_path))
        if joints is not None:
            self.model = _reduced(self.model, tuple(joints))
        self.data = self.model.createData()
        self._dg_data = self.model.createData()
        self.n = self.model.nv
        if self.model.nq != self.n:
            raise DescriptionError("only revolute/prismatic (nq == nv) joints are supported")
        self.joint_names = tuple(self.model.names[i] for i in range(1, self.model.njoints))
        if not isinstance(sea, SeaParameters):
            sea = SeaParameters.from_yaml(sea if sea is not None else config_path("sea_arm.yaml"), self.joint_names)
        elif sea.joint_names != self.joint_names:
            sea = _reorder(sea, self.joint_names)
        self.sea = sea
        self.q_min = self.model.lowerPositionLimit.copy()
        self.q_max = self.model.upperPositionLimit.copy()
        self.dq_max = self.model.velocityLimit.copy()
        effort = self.model.effortLimit.copy()
        if not np.allclose(effort, sea.tau_max, rtol=0, atol=1e-12):
            raise DescriptionError(
                f"URDF effort limits {effort.tolist()} differ from SEA tau_max {sea.tau_max.tolist()}"
            )
        self.tip_frame = tip_frame
        self.tip_frame_id = self.frame_id(tip_frame) if tip_frame else None

    # ---------------------------------------------------------------- frames
    def frame_id(self, name: str) -> int:
        """Pinocchio id of the frame ``name``, the BODY frame when there is one (Baxter names a
        fixed joint and a link both ``left_hand``). Raises ``DescriptionError`` if none."""
        if self.model.existFrame(name, pin.FrameType.BODY):
            return self.model.getFrameId(name, pin.FrameType.BODY)
        if self.model.existFrame(name):
            return self.model.getFrameId(name)
        raise DescriptionError(f"no frame named {name!r} in the URDF")

    def frame_pose(self, q: np.ndarray, frame: str | int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) (m) and rotation (3, 3) of a frame (name, id, or None: the tip frame)
        at pose q (rad), in the URDF root frame (``base``)."""
        fid = self.tip_frame_id if frame is None else (frame if isinstance(frame, int) else self.frame_id(frame))
        pin.forwardKinematics(self.model, self.data, q)
        oMf = pin.updateFramePlacement(self.model, self.data, fid)
        return oMf.translation.copy(), oMf.rotation.copy()

    def frame_jacobian(self, q: np.ndarray, frame: str | int | None = None) -> np.ndarray:
        """6 x n Jacobian [linear (m/rad); angular (1)] of a frame's origin (name, id, or None:
        the tip frame) at pose q, in ``base``-aligned axes (LOCAL_WORLD_ALIGNED)."""
        fid = self.tip_frame_id if frame is None else (frame if isinstance(frame, int) else self.frame_id(frame))
        return pin.computeFrameJacobian(self.model, self.data, q, fid, pin.LOCAL_WORLD_ALIGNED).copy()

    # --------------------------------------------------------------- gravity
    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) (the paper's tau_g), (n,) Nm at the pose q (rad); sign as in the module docstring."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def gravity_jacobian(self, q: np.ndarray) -> np.ndarray:
        """G(q) = dg/dq, (n, n) Nm/rad (symmetric for a conservative field)."""
        return pin.computeGeneralizedGravityDerivatives(self.model, self.data, q).copy()

    def _dG_along(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """(d/dt G(q(t))) q' = sum_k dG/dq_k q'_k q', by a directional central difference of G."""
        s = float(np.linalg.norm(dq))
        if s == 0.0:
            return np.zeros(self.n)
        u = dq / s
        h = DG_STEP
        d = self._dg_data
        Gp = pin.computeGeneralizedGravityDerivatives(self.model, d, q + h * u).copy()
        Gm = pin.computeGeneralizedGravityDerivatives(self.model, d, q - h * u)
        return (s * s / (2.0 * h)) * ((Gp - Gm) @ u)

    def gravity_rates(
        self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(g, d/dt g, d2/dt2 g) (Nm, Nm/s, Nm/s^2) along a path given (q, q', q'') (n,).

        d/dt g = G q',  d2/dt2 g = G q'' + (d/dt G) q'  (paper eqs. 32, 33); (d/dt G) q' by a
        directional central difference of G with step ``DG_STEP``. Fresh arrays.
        """
        g = pin.computeGeneralizedGravity(self.model, self.data, q).copy()
        G = pin.computeGeneralizedGravityDerivatives(self.model, self.data, q)
        g_dot = G @ dq
        g_ddot = G @ ddq + self._dG_along(q, dq)
        return g, g_dot, g_ddot

    def potential_energy(self, q: np.ndarray) -> float:
        """Gravitational potential energy at q (J; its gradient is g(q))."""
        return float(pin.computePotentialEnergy(self.model, self.data, q))

    # ------------------------------------------ full model (not for UMVIC)
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), symmetric n x n. For baselines, V logging and tests only."""
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, q') from Christoffel symbols (M' - 2C skew-symmetric). Baselines/tests only."""
        return pin.computeCoriolisMatrix(self.model, self.data, q, dq).copy()

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """M(q) q'' + C(q, q') q' + g(q) (RNEA). Baselines/tests only."""
        return pin.rnea(self.model, self.data, q, dq, ddq).copy()

    def kinetic_energy(self, q: np.ndarray, dq: np.ndarray) -> float:
        """Kinetic energy 0.5 q'^T M(q) q' (J) of the links."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, dq))


def _reduced(model, joints: tuple[str, ...]):
    """``model`` with every joint but ``joints`` locked at the neutral configuration; raises
    ``DescriptionError`` for a joint the model lacks."""
    names = [model.names[i] for i in range(1, model.njoints)]
    missing = [j for j in joints if j not in names]
    if missing:
        raise DescriptionError(f"joints {missing} are not in the URDF (its movable joints: {names})")
    lock = [i for i in range(1, model.njoints) if model.names[i] not in joints]
    if not lock:
        return model
    return pin.buildReducedModel(model, lock, pin.neutral(model))


def _reorder(sea: SeaParameters, names: tuple[str, ...]) -> SeaParameters:
    missing = [j for j in names if j not in sea.joint_names]
    if missing:
        raise DescriptionError(f"SEA parameters lack joints {missing}")
    idx = [sea.joint_names.index(j) for j in names]
    return SeaParameters(
        joint_names=names,
        K=sea.K[idx],
        D=sea.D[idx],
        J=sea.J[idx],
        tau_max=sea.tau_max[idx],
        link_viscous=sea.link_viscous[idx],
        link_coulomb=sea.link_coulomb[idx],
    )


class GravityRates:
    """Preallocated ``ArmModel.gravity_rates`` for a control loop: the same operations (results
    bit-identical, test/test_umvic_fast.py) written into the caller's arrays, with its own
    pinocchio data (one instance per user).

        gr = GravityRates(arm)
        gr(q, dq, ddq, g, g_dot, g_ddot)      # fills g, d/dt g, d2/dt2 g (n-vectors)
    """

    def __init__(self, arm: ArmModel) -> None:
        """Args: arm: the ``ArmModel`` whose pinocchio model is used (own data, own buffers)."""
        self.pm = arm.model
        self._d = self.pm.createData()
        self._d_dg = self.pm.createData()
        n = arm.n
        self._u = np.zeros(n)
        self._hu = np.zeros(n)
        self._qx = np.zeros(n)
        self._Gp = np.zeros((n, n))
        self._v = np.zeros(n)

    def __call__(self, q, dq, ddq, g, g_dot, g_ddot) -> None:
        """Write g, d/dt g, d2/dt2 g at (q, q', q'') into the (n,) arrays g, g_dot, g_ddot."""
        pm = self.pm
        g[:] = pin.computeGeneralizedGravity(pm, self._d, q)
        G = pin.computeGeneralizedGravityDerivatives(pm, self._d, q)
        np.dot(G, dq, out=g_dot)
        np.dot(G, ddq, out=g_ddot)
        # (d/dt G) q' by the directional central difference of ArmModel._dG_along
        s = math.sqrt(dq.dot(dq))  # = np.linalg.norm(dq)
        if s == 0.0:
            g_ddot += 0.0
            return
        u = np.divide(dq, s, out=self._u)
        hu = np.multiply(DG_STEP, u, out=self._hu)
        d = self._d_dg
        Gp = self._Gp
        Gp[:] = pin.computeGeneralizedGravityDerivatives(pm, d, np.add(q, hu, out=self._qx))
        Gp -= pin.computeGeneralizedGravityDerivatives(pm, d, np.subtract(q, hu, out=self._qx))
        v = np.dot(Gp, u, out=self._v)
        v *= s * s / (2.0 * DG_STEP)
        g_ddot += v
