"""``SeaArmSim``: the stepping API of the simulated series-elastic arm.

    sim = SeaArmSim(world="bar", seed=0, control_dt=5e-4, perturbation=None, overrides=None)
    sim.reset(q0=None)       # static equilibrium at q0 (default: the world's start_pose)
    s = sim.sensors()        # Sensors(time, q, dq, theta, dtheta, tau_s, wrench)
    sim.step(tau_m)          # motor torques (model joint order) held for one control_dt
    sim.events()             # contact, bar_passed, button_pressed, ... (from MuJoCo state only)
    sim.truth()              # evaluation only: true contact forces, energies, applied torques
    sim.world_hash           # sha256 of the world file
    sim.tare_wrench()

No rclpy. Deterministic: MuJoCo is stepped single-threaded and all noise comes from one
``numpy.random.default_rng(seed)``, so the same seed and commands give bit-identical
trajectories. Units: rad, rad/s, Nm, N, m, s; arrays in the model's joint order.

Integrator and step: ``implicitfast`` (semi-implicit Euler, damping implicit) at 0.25 ms = 2
physics steps per 0.5 ms control period; the highest natural frequency of the linearised arm +
springs + rotors is ~700 rad/s (the w2 wrist-roll mode), so omega dt = 0.17. Worlds may change
``physics.substeps``/``integrator``. Why this integrator and 2 substeps (energy drift, accuracy
against test/plant.py, cost): docs/decisions/sim-integrator.md.

Stepping path (ROS-free runs; ``python -m umvic_ros.sim.bench``). ``step``, ``sensors`` and the
events work on preallocated buffers and cached MuJoCo views, with the same floating-point
operations in the same order as the plain formulas (kept in ``_true_signals``,
``_deflection_torque``, ``_raw_wrench``, ``_contacts``), so trajectories, samples, events and
truth are bit-identical to those formulas.
"""

from __future__ import annotations

import math
from typing import Mapping

import mujoco
import numpy as np

from umvic_ros.model import ArmModel
from umvic_ros.sim import perturbation as _pert
from umvic_ros.sim.builder import ModelIndex, PlantParams, build_arm_spec
from umvic_ros.sim.sensors import Quantiser, Sensors, SensorModel, WrenchSolver
from umvic_ros.sim.worlds import PersonScript, World, add_world_objects, load_world

#: link bodies moved by the seven joints (the targets of perturbation.link_mass as a number)
LINK_BODIES = ("left_upper_shoulder", "left_lower_shoulder", "left_upper_elbow", "left_lower_elbow",
               "left_upper_forearm", "left_lower_forearm", "left_wrist", "left_hand")


class SeaArmSim:
    """MuJoCo series-elastic arm in a world. See the module docstring."""

    def __init__(self, world: str | Mapping = "free", seed: int = 0, control_dt: float = 5e-4,
                 perturbation: Mapping | None = None, overrides: Mapping | None = None,
                 model: ArmModel | None = None):
        """Args:
            world: a world name (config/worlds/NAME.yaml), a YAML path or a mapping.
            seed: seed of the sensor noise.
            control_dt: control period (s, > 0); the physics step is control_dt / substeps.
            perturbation: plant-only mismatch, applied on top of the world's (``perturbation``).
            overrides: merged over the world file (same keys only).
            model: the NOMINAL ``ArmModel`` (default: the package's URDF and SEA file).
        Raises:
            ValueError: a non-positive control_dt; ``WorldError`` (a ValueError) for an invalid
                world, ValueError for an invalid perturbation or plant option.
        """
        if not (np.isfinite(control_dt) and control_dt > 0):
            raise ValueError(f"control_dt must be > 0, got {control_dt}")
        self.model = model if model is not None else ArmModel()  # the NOMINAL model
        self.world: World = load_world(world, self.model, overrides)
        self.world_hash = self.world.hash  # sha256 of the world file
        #: world file + overrides (+ perturbation argument): what a run's metrics should also record
        self.effective_world_hash = self.world.effective_hash
        if perturbation:
            import hashlib
            import json

            self.effective_world_hash = hashlib.sha256(
                (self.effective_world_hash + json.dumps(dict(perturbation), sort_keys=True, default=str)).encode()
            ).hexdigest()
        self.control_dt = float(control_dt)
        self.seed = seed
        wd = self.world.data
        pert = dict(wd["perturbation"] or {})
        pert.update(perturbation or {})
        self.perturbation = pert
        self.params: PlantParams = _pert.apply(PlantParams.from_model(self.model), pert, wd["plant"], LINK_BODIES)
        ph = wd["physics"]
        self.substeps = int(ph["substeps"])
        self.spec = build_arm_spec(self.params, timestep=self.control_dt / self.substeps,
                                   integrator=str(ph["integrator"]), gravity=ph["gravity"])
        add_world_objects(self.spec, self.world)
        self.m = self.spec.compile()
        if not ph["joint_limits"]:
            self.m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
        self.d = mujoco.MjData(self.m)
        self._d_eval = mujoco.MjData(self.m)  # scratch for truth() (energies at the current state)
        self.ix = ModelIndex.of(self.m, self.model.joint_names)
        self.n = self.model.n
        self.joint_names = tuple(self.model.joint_names)
        self.tau_max = self.params.tau_max.copy()
        self._neg_tau_max = -self.tau_max
        self._cubic = self.params.nonlinear_spring
        self._arm_body = np.zeros(self.m.nbody, bool)
        self._arm_body[self.ix.arm_body_ids] = True
        self._hand_body = np.zeros(self.m.nbody, bool)
        self._hand_body[self.ix.hand_body_ids] = True
        self._obj_of_geom = {}
        for obj in ("bar", "button_cap", "button_housing", "person_hand"):
            bid = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, obj)
            if bid >= 0:
                for g in range(self.m.ngeom):
                    if self.m.geom_bodyid[g] == bid:
                        self._obj_of_geom[g] = obj.replace("_cap", "").replace("_housing", "").replace("_hand", "")
        self._button_qadr = None
        if "button" in self.world.resolved:
            jid = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, "button_slide")
            self._button_qadr = int(self.m.jnt_qposadr[jid])
            bt = self.world.resolved["button"]
            self._latch_at = bt["travel"] - float(wd["button"]["latch_tolerance"])
        self._wrist_body = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, "left_wrist")
        self._ctrl_in_order = bool(np.array_equal(self.ix.act_id, np.arange(self.n)))
        self._bar = None
        if "bar" in self.world.resolved:
            b = self.world.resolved["bar"]
            self._bar = (tuple(map(float, b["center"])), tuple(map(float, b["normal"])), float(b["radius"]))
        self._mocap = None
        if "person" in self.world.resolved:
            self._mocap = int(self.m.body_mocapid[mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, "person_hand")])
        self._sensor_cfg = wd["sensors"]
        self._wrench_source = wd["sensors"]["wrench_source"]
        self._wrench_frame = self.model.frame_id(wd["sensors"]["wrench_frame"])
        self._hand_id = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, wd["sensors"]["wrench_frame"])
        self._wrench_solve = WrenchSolver(float(wd["sensors"]["wrench_dls_damping"]))
        self._cforce = np.zeros(6)
        self._cforce3 = self._cforce[:3]
        self._truth_v, self._truth_Mv = np.zeros(self.m.nv), np.zeros(self.m.nv)  # _energies
        arm = self.ix.arm_body_ids  # 0.5 K, 0.25 k3 as the formula's left-to-right products give them
        self._energy_consts = (0.5 * self.params.K, 0.25 * self.params.spring_cubic, arm, self.m.body_mass[arm],
                               self.m.opt.gravity.copy())
        self._init_fast_path()
        self.reset()

    def _init_fast_path(self) -> None:
        """Preallocated buffers and cached MuJoCo views of the stepping path (see ``step``,
        ``sensors``, ``_update_events``); the arithmetic is the plain one's, operation for
        operation, so results are bit-identical to computing them afresh."""
        m, d, n, ix = self.m, self.d, self.n, self.ix
        self._qpos, self._qvel, self._xpos = d.qpos, d.qvel, d.xpos  # views into d (stable)
        self._ctrl = d.ctrl[:n] if self._ctrl_in_order else None
        self._n_shape = (n,)

        def selector(adr):  # a slice when the addresses are contiguous, else an index array
            adr = np.asarray(adr)
            if np.array_equal(adr, np.arange(adr[0], adr[0] + adr.size)):
                return slice(int(adr[0]), int(adr[0]) + adr.size)
            return adr  # pragma: no cover - a different model layout

        # sensor state buffer, internal order q, theta, dq, dtheta, tau_s (sensors.STATE_BLOCKS)
        self._pos_sel = selector(np.concatenate((ix.q_adr, ix.th_adr)))
        self._vel_sel = selector(np.concatenate((ix.v_adr, ix.vth_adr)))
        x = self._sx = np.zeros(5 * n)
        self._sx_pos, self._sx_vel = x[: 2 * n], x[2 * n: 4 * n]
        self._sx_q, self._sx_th, self._sx_tau = x[:n], x[n: 2 * n], x[4 * n:]
        self._dl = np.zeros(n)
        self._sw = np.zeros(6)  # sensed wrench
        self._w_raw = np.zeros(6)
        self._tau_e = np.zeros(n)
        self._wq_key = None  # measured q of the cached g, J and factor (_raw_wrench_into)
        self._K = self.params.K
        self._sens = Sensors(0.0, x[:n], x[2 * n: 3 * n], x[n: 2 * n], x[3 * n: 4 * n], x[4 * n:], self._sw, x)
        # contact classification per geom (python lists: cheap scalar lookups)
        self._geom_body = [int(b) for b in m.geom_bodyid]
        self._geom_arm = [bool(self._arm_body[b]) for b in self._geom_body]
        self._geom_obj = [self._obj_of_geom.get(g, "world") for g in range(m.ngeom)]
        self._mocap_pos = d.mocap_pos[self._mocap] if self._mocap is not None else None
        self._person = PersonScript(self.world) if self._mocap is not None else None

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Simulation time (s)."""
        return float(self.d.time)

    def reset(self, q0: np.ndarray | None = None, seed: int | None = None) -> None:
        """Static equilibrium at link pose q0: springs deflected to hold gravity, all at rest.

        th solves K d + k3 d^3 = g_plant(q) - tau_assist(q) per joint (Newton), with the TRUE
        plant's gravity (payload and mass perturbations included). Counters, latches, noise
        RNG (re-seeded with ``seed`` or the constructor's) and the tare are reset too. Raises
        ValueError unless q0 is n finite values (rad, model order).
        """
        m, d, ix = self.m, self.d, self.ix
        q = np.array(self.world.start_pose if q0 is None else q0, float).reshape(-1)
        if q.shape != (self.n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"reset: q0 must be {self.n} finite values, got {q0!r}")
        mujoco.mj_resetData(m, d)
        self._ext = None  # no external load (set_external_load)
        d.qpos[ix.q_adr] = q
        d.qpos[ix.th_adr] = q
        if self._mocap is not None:
            d.mocap_pos[self._mocap] = self._person(0.0)
        mujoco.mj_forward(m, d)
        need = d.qfrc_bias[ix.v_adr] - d.qfrc_passive[ix.v_adr]  # spring torque that holds q
        K, k3 = self.params.K, self.params.spring_cubic
        delta = need / K
        for _ in range(30):
            r = K * delta + k3 * delta**3 - need
            delta = delta - r / (K + 3 * k3 * delta**2)
        d.qpos[ix.th_adr] = q + delta
        mujoco.mj_forward(m, d)
        self.rng = np.random.default_rng(self.seed if seed is None else seed)
        self.sensor_model = sm = SensorModel(self._sensor_cfg, self.rng, self.n)
        self._quant_state = Quantiser(sm.state_step, self._sx)
        self._quant_wrench = Quantiser(sm.wrench_step, self._sw)
        self.tau_applied = np.zeros(self.n)
        self.tau_requested = np.zeros(self.n)
        self.clamp_count = np.zeros(self.n, dtype=np.int64)  # steps with |tau| > tau_max, per joint
        self.steps = 0
        self._tare = np.zeros(6)
        self._events = {"contact": False}
        for obj in sorted(set(self._obj_of_geom.values())):
            self._events[f"contact_{obj}"] = False
        self._contact_keys = [k for k in self._events if k.startswith("contact_")]
        self._in_contact = True  # forces the first _update_events to clear the flags
        if "bar" in self.world.resolved:
            self._events["bar_passed"] = False
        if self._button_qadr is not None:
            self._events["button_pressed"] = False
        self.first_contact_time = None
        self.peak_contact_force = 0.0
        self._update_events()

    # ------------------------------------------------------------------- step
    def step(self, tau_m) -> None:
        """Hold motor torques tau_m (model order, Nm) for one control_dt, clamped to +-tau_max.

        Non-finite or wrongly sized commands raise ValueError (nothing is applied).
        ``clamp_count[i]`` counts the steps in which joint i's command was clamped.
        """
        tau = np.array(tau_m, dtype=float)  # a copy: it is kept as tau_requested
        if tau.shape != self._n_shape:
            tau = tau.reshape(-1)
            if tau.shape != self._n_shape:
                raise ValueError(f"step: tau_m must have {self.n} values, got {tau.shape}")
        applied = np.minimum(np.maximum(tau, self._neg_tau_max), self.tau_max)
        clamped = applied != tau
        if clamped.any():  # some command clamped, or NaN/inf (NaN propagates, +-inf is clamped)
            if not np.isfinite(tau).all():
                bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(tau))]
                raise ValueError(f"step: non-finite motor torque for {bad}: {tau.tolist()}")
            self.clamp_count += clamped
        self.tau_requested = tau
        self.tau_applied = applied
        if self._ctrl is not None:
            self._ctrl[:] = applied
        else:  # pragma: no cover - a different model layout
            self.d.ctrl[self.ix.act_id] = applied
        if self._mocap is not None:
            # mocap target at the middle of the period (piecewise constant at control rate)
            self._mocap_pos[:] = self._person(self.d.time + 0.5 * self.control_dt)
        if self._ext is not None:
            self._apply_external_load()
        mujoco.mj_step(self.m, self.d, self.substeps)
        self.steps += 1
        self._update_events()

    # ------------------------------------------------------ external load
    def set_external_load(self, joint_torque=None, hand_force=None, body: str = "left_hand") -> None:
        """A constant external load from the next ``step`` on (benchmarks: the static stiffness,
        ``umvic_ros/bench/stiffness.py``): ``joint_torque`` (n, model order, Nm) on the link
        joints and/or ``hand_force`` (3, N, base axes) at the origin of ``body``, through
        MuJoCo's qfrc_applied; the force's joint torques J(q)^T F are recomputed at the pose of
        every control step (mj_applyFT). Both None removes the load; ``reset`` removes it too.
        It is an external torque tau_e of the link equation: the joint-torque wrench estimate
        and the controller's observer see it, ``contact_force`` and the contact events do not.
        Raises ValueError for wrong sizes, non-finite values or an unknown body."""
        self._ext = None
        self.d.qfrc_applied[:] = 0.0
        if joint_torque is None and hand_force is None:
            return
        jt = np.zeros(self.n) if joint_torque is None else np.array(joint_torque, float).reshape(-1)
        f = np.zeros(3) if hand_force is None else np.array(hand_force, float).reshape(-1)
        if jt.shape != (self.n,) or f.shape != (3,) or not (np.isfinite(jt).all() and np.isfinite(f).all()):
            raise ValueError(f"set_external_load: need {self.n} joint torques and 3 force components, finite; "
                             f"got {joint_torque!r}, {hand_force!r}")
        bid = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise ValueError(f"set_external_load: no body {body!r}")
        self._ext = (jt, f, bid)

    def _apply_external_load(self) -> None:
        jt, f, bid = self._ext
        d = self.d
        d.qfrc_applied[:] = 0.0
        if f.any():  # kinematics of the present pose first (after mj_step d.xpos is a substep old)
            mujoco.mj_kinematics(self.m, d)
            mujoco.mj_comPos(self.m, d)
            mujoco.mj_applyFT(self.m, d, f, np.zeros(3), d.xpos[bid].copy(), bid, d.qfrc_applied)
        d.qfrc_applied[self.ix.v_adr] += jt

    # ----------------------------------------------------------------- events
    def _contacts(self):
        """(object name, arm body id, force on the arm in world axes (3,), world position) per contact.

        Contact filtering (builder) makes every contact arm <-> world object.
        mj_contactForce gives the force geom1 exerts on geom2 in the contact frame (rows:
        normal from geom1 to geom2, two tangents); the force on the arm is + that if the arm
        is geom2, - that if it is geom1.
        """
        m, d = self.m, self.d
        out = []
        if not d.ncon:
            return out
        con = d.contact  # struct-of-arrays view of the ncon active contacts
        frame, pos = con.frame, con.pos
        arm, obj_of, body = self._geom_arm, self._geom_obj, self._geom_body
        for i, (g1, g2) in enumerate(con.geom.tolist()):
            if arm[g2] and not arm[g1]:
                arm_b, obj_g, sign = body[g2], g1, 1.0
            elif arm[g1] and not arm[g2]:
                arm_b, obj_g, sign = body[g1], g2, -1.0
            else:
                continue
            mujoco.mj_contactForce(m, d, i, self._cforce)
            f = frame[i].reshape(3, 3).T @ self._cforce3
            out.append((obj_of[obj_g], arm_b, sign * f, pos[i].copy()))
        return out

    def _update_events(self) -> None:
        ev, d = self._events, self.d
        ncon = d.ncon
        if ncon:
            for k in self._contact_keys:
                ev[k] = False
            m, cf, c3, arm, obj_of = self.m, self._cforce, self._cforce3, self._geom_arm, self._geom_obj
            con = d.contact
            frame_t = con.frame.reshape(-1, 3, 3).transpose(0, 2, 1)  # frame_t[i] is frame[i].reshape(3, 3).T
            # total force on the arm: the sum of _contacts()'s forces in its order; a + (-1 f)
            # is a - f exactly, and 0 + f is f up to the sign of a zero, which |.| ignores
            ftot = None
            for i, (g1, g2) in enumerate(con.geom.tolist()):
                if arm[g2] and not arm[g1]:
                    obj, neg = obj_of[g1], False
                elif arm[g1] and not arm[g2]:
                    obj, neg = obj_of[g2], True
                else:
                    continue
                ev["contact_" + obj] = True
                mujoco.mj_contactForce(m, d, i, cf)
                f = frame_t[i] @ c3
                if ftot is None:
                    ftot = -f if neg else f
                elif neg:
                    ftot -= f
                else:
                    ftot += f
            ev["contact"] = True
            self._in_contact = True
            fn = math.sqrt(ftot @ ftot) if ftot is not None else 0.0
            if fn > self.peak_contact_force:
                self.peak_contact_force = fn
            if self.first_contact_time is None:
                self.first_contact_time = float(d.time)
        elif self._in_contact:
            for k in self._contact_keys:
                ev[k] = False
            ev["contact"] = False
            self._in_contact = False
        if self._bar is not None and not ev["bar_passed"]:
            (x0, x1, x2), (c, nrm, r) = self._xpos[self._wrist_body].tolist(), self._bar
            ev["bar_passed"] = (x0 - c[0]) * nrm[0] + (x1 - c[1]) * nrm[1] + (x2 - c[2]) * nrm[2] > r
        if self._button_qadr is not None and not ev["button_pressed"]:
            ev["button_pressed"] = bool(self._qpos[self._button_qadr] >= self._latch_at)

    def events(self) -> dict:
        """World events from MuJoCo state only (a copy). ``bar_passed`` (left_wrist origin
        beyond the bar, ``World.bar_passed``) and ``button_pressed`` (cap bottomed out) latch;
        ``contact`` and ``contact_<object>`` are the current state. Contacts and body positions
        are MuJoCo's of the last physics step (at most control_dt / substeps = 0.25 ms old)."""
        ev = dict(self._events)
        ev["first_contact_time"] = self.first_contact_time
        return ev

    # ---------------------------------------------------------------- sensing
    def _true_signals(self):
        d, ix = self.d, self.ix
        q, dq = d.qpos[ix.q_adr].copy(), d.qvel[ix.v_adr].copy()
        th, dth = d.qpos[ix.th_adr].copy(), d.qvel[ix.vth_adr].copy()
        return q, dq, th, dth

    def _deflection_torque(self, q, th):
        dl = th - q
        if self._cubic:
            return self.params.K * dl + self.params.spring_cubic * dl**3
        return self.params.K * dl

    def _raw_wrench(self, q, tau_s) -> np.ndarray:
        if self._wrench_source == "joint_torque_estimate":
            tau_e = self.model.gravity(q) - tau_s
            J = self.model.frame_jacobian(q, self._wrench_frame)
            return self._wrench_solve(J, tau_e)
        return self.hand_wrench_true()

    def _raw_wrench_into(self, out: np.ndarray, q: np.ndarray, tau_s: np.ndarray) -> np.ndarray:
        """``_raw_wrench`` written into ``out`` (preallocated scratch).

        The joint-torque estimate's q-dependent part (g(q), J(q) and the factor of
        J J^T + lam2 I) is recomputed only when the measured q differs from the last one
        (bytewise): q is quantised, so it repeats whenever the arm is slow or at rest."""
        if self._wrench_source == "joint_torque_estimate":
            key = q.tobytes()
            if key != self._wq_key:
                self._wg = self.model.gravity(q)
                self._wJ = self.model.frame_jacobian(q, self._wrench_frame)
                self._wrench_solve.factor(self._wJ)
                self._wq_key = key
            np.subtract(self._wg, tau_s, self._tau_e)
            return self._wrench_solve.solve_factored(out, self._wJ, self._tau_e)
        out[:] = self.hand_wrench_true()
        return out

    def sensors(self, fresh: bool = True) -> Sensors:
        """Measured signals (noise + quantisation of the world's ``sensors`` section).

        Default: fresh arrays (views into one new buffer per sample). ``fresh=False``: the same
        preallocated ``Sensors`` every call, its arrays overwritten by the next call (for loops
        that use a sample before taking the next one; copy what you keep). The samples, and
        the random stream, are the same either way."""
        x, d = self._sx, self.d
        # state in the internal order q, theta, dq, dtheta, tau_s (two copies out of MuJoCo)
        self._sx_pos[:] = self._qpos[self._pos_sel]
        self._sx_vel[:] = self._qvel[self._vel_sel]
        q, th = self._sx_q, self._sx_th
        if self._cubic:
            self._sx_tau[:] = self._deflection_torque(q, th)
        else:
            np.multiply(self._K, np.subtract(th, q, self._dl), self._sx_tau)
        zs, zw = self.sensor_model.next_noise()
        if zs is not None:
            np.add(x, zs, x)
        self._quant_state()
        w = self._sw
        np.subtract(self._raw_wrench_into(self._w_raw, q, self._sx_tau), self._tare, w)
        if zw is not None:
            np.add(w, zw, w)
        self._quant_wrench()
        t = float(d.time)
        if not fresh:
            self._sens.time = t
            return self._sens
        x, n = x.copy(), self.n
        return Sensors(t, x[:n], x[2 * n: 3 * n], x[n: 2 * n], x[3 * n: 4 * n], x[4 * n:], w.copy(), x)

    def tare_wrench(self) -> np.ndarray:
        """Zero the wrench at the present state (noise-free, i.e. as if averaged); returns it."""
        q, _, th, _ = self._true_signals()
        self._tare = self._raw_wrench(q, self._deflection_torque(q, th))
        return self._tare.copy()

    def contact_force(self) -> np.ndarray:
        """True total contact force on the arm from the world (N, base axes); evaluation only."""
        f = np.zeros(3)
        for _, _, fc, _ in (self._contacts() if self.d.ncon else []):
            f += fc
        return f

    def hand_wrench_true(self, contacts: list | None = None) -> np.ndarray:
        """True contact wrench on the hand body (force, torque about its origin; base axes);
        ``contacts``: ``_contacts()`` of the present state when the caller has it."""
        o = self.d.xpos[self._hand_id]
        w = np.zeros(6)
        if contacts is None:
            contacts = self._contacts() if self.d.ncon else []
        for _, b, f, p in contacts:
            if self._hand_body[b]:
                w[:3] += f
                w[3:] += np.cross(p - o, f)
        return w

    # ------------------------------------------------------------------ truth
    def truth(self) -> dict:
        """Evaluation-only signals (never for a controller), true (noise-free) values at the
        present state: time; q, dq, theta, dtheta; tau_s (spring + damper torque, Nm);
        tau_m_requested / tau_m_applied (Nm), clamp_count; contact_force (3,) N on the arm, base
        axes, its norm, contact_forces per object; hand_wrench (6,); peak_contact_force (N);
        button_position (m, None without a button); T_link, T_motor, V_spring, V_gravity and
        their sum energy (J)."""
        d = self.d
        q, dq, th, dth = self._true_signals()
        cons = self._contacts() if d.ncon else []
        per_obj: dict[str, np.ndarray] = {}
        ftot = np.zeros(3)
        for obj, _, f, _ in cons:
            per_obj[obj] = per_obj.get(obj, np.zeros(3)) + f
            ftot += f
        T_link, T_motor, V_spring, V_grav = self._energies(q, dq, th, dth)
        return {
            "time": self.time,
            "q": q, "dq": dq, "theta": th, "dtheta": dth,
            "tau_s": self._deflection_torque(q, th) + self.params.D * (dth - dq),
            "tau_m_requested": self.tau_requested.copy(),
            "tau_m_applied": self.tau_applied.copy(),
            "clamp_count": self.clamp_count.copy(),
            "contact_force": ftot,
            "contact_force_norm": float(np.linalg.norm(ftot)),
            "contact_forces": per_obj,
            "hand_wrench": self.hand_wrench_true(cons),
            "peak_contact_force": self.peak_contact_force,
            "button_position": (float(d.qpos[self._button_qadr]) if self._button_qadr is not None else None),
            "T_link": T_link, "T_motor": T_motor, "V_spring": V_spring, "V_gravity": V_grav,
            "energy": T_link + T_motor + V_spring + V_grav,
        }

    def _energies(self, q, dq, th, dth) -> tuple[float, float, float, float]:
        """(T_link, T_motor, V_spring, V_gravity) in J at the CURRENT state: after mj_step, d's
        kinematics and mass matrix belong to the start of the last physics step, so they are
        evaluated on a scratch copy (``_d_eval``). Sums are ``np.add.reduce``, the reduction
        ``np.sum`` calls (the same bits, without its Python wrapper)."""
        m, d, e = self.m, self.d, self._d_eval
        e.qpos[:], e.qvel[:] = d.qpos, d.qvel
        mujoco.mj_kinematics(m, e)
        mujoco.mj_comPos(m, e)
        mujoco.mj_crb(m, e)
        v, Mv = self._truth_v, self._truth_Mv  # v: zero outside the link velocities
        v[self.ix.v_adr] = dq
        mujoco.mj_mulM(m, e, Mv, v)
        T_link = 0.5 * float(v @ Mv)
        T_motor = 0.5 * float(self.params.J @ dth**2)
        dl = th - q
        half_K, quarter_k3, arm, arm_mass, grav = self._energy_consts
        V_spring = float(np.add.reduce(half_K * dl**2 + quarter_k3 * dl**4))
        V_grav = -float(np.add.reduce(arm_mass * (e.xipos[arm] @ grav)))
        return T_link, T_motor, V_spring, V_grav

    def truth_into(self, out: np.ndarray) -> np.ndarray:
        """``sim.truth.truth_vector(self.truth())`` written into ``out`` (a row of
        ``sim.truth.TRUTH_SIZE`` values, ``TRUTH_LAYOUT`` order) without the dict and its copies:
        the same expressions, bit for bit (test/test_sim.py). Returns ``out``."""
        d, ix, n = self.d, self.ix, self.n
        qpos, qvel = d.qpos, d.qvel
        q, dq = qpos[ix.q_adr], qvel[ix.v_adr]
        th, dth = qpos[ix.th_adr], qvel[ix.vth_adr]
        out[0] = d.time
        if d.ncon:
            cons = self._contacts()
            ftot = np.zeros(3)
            for _, _, f, _ in cons:
                ftot += f
            out[1:4] = ftot
            out[4] = float(np.linalg.norm(ftot))
            out[5:11] = self.hand_wrench_true(cons)
        else:
            out[1:11] = 0.0
        out[11:11 + n] = self.tau_requested
        out[11 + n:11 + 2 * n] = self.tau_applied
        out[11 + 2 * n:11 + 3 * n] = self.clamp_count
        o = 11 + 3 * n
        out[o:o + n], out[o + n:o + 2 * n], out[o + 2 * n:o + 3 * n], out[o + 3 * n:o + 4 * n] = q, dq, th, dth
        out[o + 4 * n:o + 5 * n] = self._deflection_torque(q, th) + self.params.D * (dth - dq)
        T_link, T_motor, V_spring, V_grav = self._energies(q, dq, th, dth)
        o += 5 * n
        out[o:o + 6] = (T_link + T_motor + V_spring + V_grav, T_link, T_motor, V_spring, V_grav,
                        self.peak_contact_force)
        return out

    def describe(self) -> dict:
        """World geometry as resolved by the placement rules (for reports), plus plant facts."""
        res = {k: {kk: (vv.tolist() if isinstance(vv, np.ndarray) else vv) for kk, vv in v.items()}
               for k, v in self.world.resolved.items()}
        return {"world": self.world.name, "world_hash": self.world_hash,
                "effective_world_hash": self.effective_world_hash, "objects": res,
                "timestep": self.m.opt.timestep, "substeps": self.substeps,
                "integrator": mujoco.mjtIntegrator(self.m.opt.integrator).name,
                "start_pose": self.world.start_pose.tolist()}
