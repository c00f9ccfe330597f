"""The MuJoCo model of the series-elastic arm, built in code (``mujoco.MjSpec``).

Source: ``urdf/baxter_left_arm.urdf`` (loaded unchanged: link masses, inertias, kinematics and
joint ranges) and ``config/sea_arm.yaml`` (K, D, J, tau_max, link friction), through
``umvic_ros.model.ArmModel`` so that nothing restates the robot description.

Spong's reduced model (paper eqs. 1-2), built so that MuJoCo integrates exactly it:

    M(q) q'' + C q' + g(q) = tau_s + tau_e            tau_s = K (th - q) + D (th' - q')
    J th''                 = tau_m - tau_s

- Rotors: per joint a hinge ``<joint>_rotor`` on a body ``<joint>_rotor_body`` that is a child
  of the *world* (not of the moving links), with armature ``J - I_rotor`` and a rotor body
  inertia ``I_rotor = 1e-10`` kg m^2 about every axis, so the rotor block of the mass matrix is
  exactly diag(J) and there is no inertial motor-link coupling at all (the rotors form their
  own kinematic trees; the cross block of M is structurally zero). This is the "reduced" model:
  the gyroscopic coupling of a rotor carried by the previous link is neglected, as in the paper.
- Spring: a fixed tendon ``<joint>_spring`` with coefficients +1 (rotor) and -1 (link), so its
  length is L = th - q; stiffness K, damping D, springlength 0. MuJoCo's passive tendon force is
  F = -K L - D L', applied through the tendon's moment arms: link +K (th - q) + D (th' - q')
  = tau_s, rotor -tau_s. (Checked to 1e-9 by test/test_sim.py.)
- Motor: an actuator ``<joint>_motor`` (gain 1, no bias) on the rotor hinge, ctrlrange
  +-tau_max (Baxter: 50 Nm s0..e1, 15 Nm w0..w2). SeaArmSim clamps and counts before MuJoCo
  sees the command; the ctrlrange keeps an exported MJCF equally limited.
- Link friction: ``dof_damping`` = link_friction.viscous and ``dof_frictionloss`` =
  link_friction.coulomb of config/sea_arm.yaml (default zero), perturbable.
- Optional, default off: a cubic spring term k3 (th - q)^3 on top of the linear spring
  (``plant.spring_cubic``; MuJoCo 4's polynomial tendon stiffness ``stiffness="K 0 k3"``, so it
  is in an exported MJCF too, though only MuJoCo >= 4 reads it), and an S1 gravity-assist spring (``plant.s1_assist``: joint
  stiffness k_a about q_ref on the s1 *link*, a native MuJoCo joint spring, exported).
  Baxter has such S1 springs; their stiffness is unpublished, so it is off by default and the
  controller's g(q) does not know it when it is on (a deliberate model mismatch).

Collision filtering: arm geoms have contype 1 / conaffinity 2, world objects contype 2 /
conaffinity 1, so the arm touches the world but not itself (self-collision is not modelled),
and world objects do not touch each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from umvic_ros.model import ArmModel
from umvic_ros.paths import urdf_path

#: Inertia (kg m^2, each principal axis) and mass (kg) of a rotor body. The armature is J - this.
ROTOR_BODY_INERTIA = 1e-10
ROTOR_BODY_MASS = 1e-6
#: Contact filtering bits (see module docstring).
ARM_CONTYPE, ARM_CONAFFINITY = 1, 2
WORLD_CONTYPE, WORLD_CONAFFINITY = 2, 1


@dataclass
class PlantParams:
    """The simulated plant's parameters, arrays in model joint order (after perturbation)."""

    joint_names: tuple[str, ...]
    K: np.ndarray
    D: np.ndarray
    J: np.ndarray
    tau_max: np.ndarray
    link_viscous: np.ndarray
    link_coulomb: np.ndarray
    #: factor on mass and inertia of each moving link body (by body name); default 1
    link_mass_scale: dict[str, float] = field(default_factory=dict)
    #: extra rigid payload on the hand: mass (kg), com (m, left_hand frame), inertia diag (kg m^2)
    payload_mass: float = 0.0
    payload_com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    payload_inertia: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: cubic spring coefficient k3 (Nm/rad^3) per joint, default zero (linear springs)
    spring_cubic: np.ndarray | None = None
    #: S1 gravity-assist spring: stiffness (Nm/rad) and rest angle (rad); 0 = off
    s1_assist_stiffness: float = 0.0
    s1_assist_q_ref: float = 0.0

    @classmethod
    def from_model(cls, model: ArmModel) -> "PlantParams":
        """The nominal plant of ``model`` (its SEA parameters and link friction, linear springs,
        no payload, no assist spring, link masses unscaled)."""
        s = model.sea
        return cls(
            joint_names=tuple(model.joint_names),
            K=np.array(s.K, float),
            D=np.array(s.D, float),
            J=np.array(s.J, float),
            tau_max=np.array(s.tau_max, float),
            link_viscous=np.array(s.link_viscous, float),
            link_coulomb=np.array(s.link_coulomb, float),
            spring_cubic=np.zeros(model.n),
        )

    @property
    def nonlinear_spring(self) -> bool:
        """Whether any joint has a cubic spring term (k3 != 0)."""
        return self.spring_cubic is not None and bool(np.any(self.spring_cubic != 0.0))


def rotor_joint(name: str) -> str:
    """MuJoCo name of the rotor hinge of link joint ``name``."""
    return f"{name}_rotor"


def spring_tendon(name: str) -> str:
    """MuJoCo name of the spring tendon of link joint ``name``."""
    return f"{name}_spring"


def motor_actuator(name: str) -> str:
    """MuJoCo name of the motor actuator of link joint ``name``."""
    return f"{name}_motor"


def build_arm_spec(params: PlantParams, *, timestep: float, integrator: str = "implicitfast",
                   gravity=(0.0, 0.0, -9.81)) -> mujoco.MjSpec:
    """MjSpec of the arm alone (links from the URDF, rotors, springs, motors; module docstring)
    with the physics step ``timestep`` (s), the integrator (``mjINT_<NAME>``) and gravity
    (m/s^2, world frame). World objects are added by ``umvic_ros.sim.worlds``.

    Raises:
        ValueError: a joint of ``params`` or a perturbed body is not in the URDF, or the URDF
            does not tell MuJoCo to discard its visual elements.
    """
    spec = mujoco.MjSpec.from_file(str(urdf_path()))
    if not spec.compiler.discardvisual:  # every geom below becomes a colliding one
        raise ValueError(f"{urdf_path()}: <mujoco><compiler discardvisual=\"true\"/></mujoco> is needed: its "
                         "visual elements would become collision geoms")
    spec.modelname = "sea_arm"
    spec.option.timestep = float(timestep)
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    spec.option.gravity = np.asarray(gravity, float)
    spec.compiler.autolimits = True

    joints = {j.name: j for j in spec.joints}
    missing = [n for n in params.joint_names if n not in joints]
    if missing:
        raise ValueError(f"URDF has no joints {missing}")
    # name the URDF's collision geoms after their bodies, set contact filtering
    for body in spec.bodies:
        for k, g in enumerate(body.geoms):
            g.name = f"{body.name}_col{k}" if k else f"{body.name}_col"
            g.contype, g.conaffinity = ARM_CONTYPE, ARM_CONAFFINITY
            g.group = 1
    # link-side friction and damping (explicit; the URDF has no <dynamics>)
    for i, n in enumerate(params.joint_names):
        joints[n].damping = [float(params.link_viscous[i]), 0.0, 0.0]
        joints[n].frictionloss = float(params.link_coulomb[i])
    if params.s1_assist_stiffness:
        s1 = next(n for n in params.joint_names if n.endswith("_s1"))
        joints[s1].stiffness = [float(params.s1_assist_stiffness), 0.0, 0.0]
        joints[s1].springref = float(params.s1_assist_q_ref)
    # link mass perturbation and payload
    bodies = {b.name: b for b in spec.bodies}
    for bname, f in params.link_mass_scale.items():
        if bname not in bodies:
            raise ValueError(f"perturbation link_mass: no body {bname!r} in the URDF")
        b = bodies[bname]
        b.mass = float(b.mass) * f
        b.inertia = np.asarray(b.inertia, float) * f
        b.fullinertia = np.asarray(b.fullinertia, float) * f
    if params.payload_mass > 0.0:
        hand = bodies["left_hand"]
        p = hand.add_body(name="payload", pos=np.asarray(params.payload_com, float))
        p.mass = float(params.payload_mass)
        p.inertia = np.maximum(np.asarray(params.payload_inertia, float), 1e-9)
        p.ipos, p.iquat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
        p.explicitinertial = True

    world = spec.worldbody
    k3 = params.spring_cubic if params.spring_cubic is not None else np.zeros(len(params.joint_names))
    for i, n in enumerate(params.joint_names):
        # a rotor per joint, parented to the world: no inertial coupling to the links
        rb = world.add_body(name=f"{n}_rotor_body", pos=[0.0, 0.0, -1.0 - 0.01 * i])
        rb.mass = ROTOR_BODY_MASS
        rb.inertia = [ROTOR_BODY_INERTIA] * 3
        rb.ipos, rb.iquat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]  # (an XML writer needs them set)
        rb.explicitinertial = True
        rj = rb.add_joint(name=rotor_joint(n), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0])
        rj.armature = float(params.J[i]) - ROTOR_BODY_INERTIA
        rj.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        # the flexure: length L = th - q, force -K L - D L'
        t = spec.add_tendon(name=spring_tendon(n))
        t.wrap_joint(rotor_joint(n), 1.0)
        t.wrap_joint(n, -1.0)
        t.stiffness = [float(params.K[i]), 0.0, float(k3[i])]
        t.damping = [float(params.D[i]), 0.0, 0.0]
        t.springlength = [0.0, 0.0]
        t.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        # the motor
        a = spec.add_actuator(name=motor_actuator(n), target=rotor_joint(n),
                              trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.gainprm[0] = 1.0
        a.biastype = mujoco.mjtBias.mjBIAS_NONE
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.ctrlrange = [-float(params.tau_max[i]), float(params.tau_max[i])]
    return spec


@dataclass
class ModelIndex:
    """Indices into qpos/qvel/ctrl of a compiled model (model joint order)."""

    q_adr: np.ndarray
    v_adr: np.ndarray
    th_adr: np.ndarray
    vth_adr: np.ndarray
    act_id: np.ndarray
    tendon_id: np.ndarray
    arm_body_ids: np.ndarray
    hand_body_ids: np.ndarray

    @classmethod
    def of(cls, m: mujoco.MjModel, joint_names) -> "ModelIndex":
        """The indices of a compiled model built by ``build_arm_spec``, for ``joint_names``
        (model order): link and rotor qpos/qvel addresses, motor and tendon ids, and the arm's
        and the hand's bodies (the subtrees of the first link and of ``left_hand``)."""
        def jid(n):
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)

        ql = [jid(n) for n in joint_names]
        rl = [jid(rotor_joint(n)) for n in joint_names]
        # everything below the first link (the URDF chain) belongs to the arm
        root = int(m.jnt_bodyid[ql[0]])
        arm = [b for b in range(m.nbody) if _is_descendant(m, b, root)]
        hand_root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "left_hand")
        hand = [b for b in range(m.nbody) if _is_descendant(m, b, hand_root)]
        return cls(
            q_adr=np.array([m.jnt_qposadr[j] for j in ql]),
            v_adr=np.array([m.jnt_dofadr[j] for j in ql]),
            th_adr=np.array([m.jnt_qposadr[j] for j in rl]),
            vth_adr=np.array([m.jnt_dofadr[j] for j in rl]),
            act_id=np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, motor_actuator(n))
                             for n in joint_names]),
            tendon_id=np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, spring_tendon(n))
                                for n in joint_names]),
            arm_body_ids=np.array(arm),
            hand_body_ids=np.array(hand),
        )


def _is_descendant(m: mujoco.MjModel, b: int, root: int) -> bool:
    while b > 0:
        if b == root:
            return True
        b = int(m.body_parentid[b])
    return root == 0
