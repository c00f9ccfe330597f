"""Interaction worlds (``config/worlds/NAME.yaml``): validation, placement rules, MjSpec objects.

A world file holds *rules*, not tuned numbers: where a bar or a button goes is computed here
from the arm's nominal path (``placement_path``: a straight joint-space line from the world's
``start_pose`` to ``placement_path.to``) with ``ArmModel.frame_pose``, so the objects sit where
the forearm/hand really goes. The file's sha256 (``World.hash``, ``SeaArmSim.world_hash``) goes
into every run's metrics; a world is never changed to make a controller's run come out right.

Geometry used by the rules (model frames of the URDF):
  W  = origin of ``left_lower_forearm`` (the w1 axis, "the wrist joint")
  T  = ``left_hand`` origin + 0.04 m along its z axis (the tip of the hand's collision cylinder)
  the hand segment is W -> T; all bend axes (s1, e1, w1) are parallel when e0 = w0 = 0, and the
  arm then moves in a vertical plane whose normal ``a`` is that common axis.

Rules (each world file repeats the one it uses, in words):
  bar:    a horizontal cylinder with axis ``a``. At path fraction ``contact_fraction`` the point
          P = W + ``point_on_hand`` (T - W) is taken; the bar axis is put at P + (r_bar + r_hand) n,
          n = unit motion direction of P (perpendicular to a), so the hand segment touches the
          bar exactly at that fraction of the nominal path and would sweep through it beyond.
          ``bar_passed`` latches when the origin of ``left_wrist`` is beyond the bar along n,
          (p_wrist - c) . n > r_bar: "above the bar" generalised to the direction the hand was
          moving when it met the bar (with Baxter's 50 Nm s1 limit and no S1 assist spring the
          feasible "upward" moves from a hanging forearm swing the hand forward and up, so n
          is not vertical; ``World.bar_passed(p)`` is the same test for a controller's FK).
  button: a spring-loaded cap on a slide joint (spring k, preload; press force = preload +
          k travel, latched ``button_pressed`` when the cap is within ``latch_tolerance`` of
          bottoming out). Press direction u = the hand tip's direction of motion along the
          nominal path at ``button.pose`` (its end); cap face placed so that at that pose the
          hand tip's leading surface would be ``overtravel`` beyond the bottomed-out cap, i.e.
          the reference asks for a push the controller's stiffness must supply. Press force by
          the probe rule written in the file (umvic_ros/sim/probe.py).
  person: a mocap-driven soft capsule (axis ``a``) touching the middle of the forearm
          (midpoint of left_upper_forearm -> W) at ``person.contact_fraction`` of the path, on
          the side the forearm moves towards when it goes DOWN the path (the person meets the
          arm coming down, paper Fig. 8); during scripted windows it moves ``push_depth``
          beyond touching (pushing the forearm back up the path), otherwise it waits
          ``retract`` away. Softness = contact stiffness/damping (solref < 0: N/m, Ns/m).
"""

from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import mujoco
import numpy as np
import yaml

from umvic_ros.model import ArmModel
from umvic_ros.paths import config_path
from umvic_ros.sim.builder import WORLD_CONAFFINITY, WORLD_CONTYPE

WORLD_NAMES = ("free", "phri", "bar", "bar_button")
HAND_TIP = 0.04  # m beyond the left_hand origin along its z (the hand's collision cylinder)
HAND_RADIUS = 0.04  # m, the hand's collision cylinder
CAP_PROTRUSION = 0.015  # m the button cap still stands out of its housing when bottomed out

#: Defaults every world starts from; a world file overrides any of these (same keys only).
DEFAULTS: dict[str, Any] = {
    "name": None,
    "description": "",
    "rule": "",
    "start_pose": {},
    "physics": {
        "substeps": 2,  # physics steps per control period (timestep = control_dt / substeps)
        "integrator": "implicitfast",
        "gravity": [0.0, 0.0, -9.81],
        "joint_limits": True,
    },
    "contact": {  # default contact parameters of world objects (MuJoCo geom attributes)
        "solref": [0.005, 1.0],
        "solimp": [0.95, 0.99, 0.001, 0.5, 2.0],
        "friction": [0.3, 0.005, 0.0001],
        "condim": 3,
    },
    "sensors": {
        "wrench_source": "joint_torque_estimate",  # or hand_ft
        "wrench_frame": "left_hand",
        # damped least squares lambda^2 of the J^T inversion (a bias against noise trade-off:
        # docs/decisions/wrench-dls-damping.md)
        "wrench_dls_damping": 1e-4,
        "noise": {"q": 0.0, "dq": 0.0, "theta": 0.0, "dtheta": 0.0, "tau_s": 0.0,
                  "force": 0.0, "torque": 0.0},
        "quantisation": {"q": 0.0, "dq": 0.0, "theta": 0.0, "dtheta": 0.0, "tau_s": 0.0,
                         "force": 0.0, "torque": 0.0},
    },
    "plant": {"spring_cubic": 0.0, "s1_assist": {"stiffness": 0.0, "q_ref": 0.0}},
    "perturbation": None,
    "placement_path": None,
    "bar": None,
    "button": None,
    "person": None,
}

_SECTION_KEYS = {
    "placement_path": {"to"},
    "bar": {"radius", "length", "contact_fraction", "point_on_hand", "contact", "rule"},
    "button": {"pose", "radius", "travel", "overtravel", "press_force", "preload_fraction",
               "latch_tolerance", "mass", "damping", "housing", "contact", "rule", "probe"},
    "button.probe": {"trigger_thresholds_N", "approach_fraction", "push_fraction", "duration", "hold",
                     "measured"},
    "button.housing": {"depth", "half_width"},
    "person": {"radius", "length", "contact_fraction", "push_depth", "retract", "pushes",
               "ramp_time", "contact", "rule"},
}


class WorldError(ValueError):
    """A world file is invalid (message names the key)."""


def _merge(base: Any, over: Any, path: str) -> Any:
    if isinstance(base, Mapping) and isinstance(over, Mapping):
        out = dict(base)
        for k, v in over.items():
            if k not in base:
                if k in _SECTION_KEYS.get(path.rstrip("."), ()):  # optional key of a section
                    out[k] = copy.deepcopy(v)
                    continue
                raise WorldError(f"world: unknown key {path + k!r}")
            free_form = base[k] is None or (isinstance(base[k], Mapping) and not base[k])
            out[k] = copy.deepcopy(v) if free_form else _merge(base[k], v, f"{path}{k}.")
        return out
    return copy.deepcopy(over)


def world_path(name: str) -> Path:
    """The file of world ``name``: ``config/worlds/<name>.yaml`` (not checked for existence)."""
    return config_path("worlds", f"{name}.yaml")


def pose_from(mapping: Mapping | None, base: np.ndarray, joint_names, what: str) -> np.ndarray:
    """A joint pose from a {joint: value} mapping over ``base`` (unknown joints rejected)."""
    q = np.array(base, float)
    for k, v in (mapping or {}).items():
        if k not in joint_names:
            raise WorldError(f"world {what}: unknown joint {k!r}")
        v = float(v)
        if not np.isfinite(v):
            raise WorldError(f"world {what}: {k} is {v}")
        q[joint_names.index(k)] = v
    return q


@dataclass
class World:
    """A validated world: the merged mapping, the file hash and the resolved geometry."""

    name: str
    data: dict
    hash: str  # sha256 of the world file's bytes (of the canonical YAML for a mapping)
    start_pose: np.ndarray
    #: sha256 of ``hash`` + the canonical JSON of the overrides; equals ``hash`` without overrides
    effective_hash: str = ""
    path_to: np.ndarray | None = None
    resolved: dict = field(default_factory=dict)  # computed object poses, for reports

    def bar_passed(self, p_wrist: np.ndarray) -> bool:
        """The bar_passed criterion for a wrist position (base frame), see module docstring."""
        b = self.resolved["bar"]
        return bool((np.asarray(p_wrist, float) - b["center"]) @ b["normal"] > b["radius"])

    def path(self, f: float) -> np.ndarray:
        """The nominal placement path q(f) = start + f (to - start)."""
        if self.path_to is None:
            raise WorldError(f"world {self.name}: no placement_path")
        return self.start_pose + f * (self.path_to - self.start_pose)


def load_world(world: str | Path | Mapping, arm: ArmModel, overrides: Mapping | None = None) -> World:
    """Load a world by name (config/worlds/NAME.yaml), path (ending in .yaml) or mapping, merged
    over DEFAULTS and then ``overrides``; validated, with the objects placed by the rules of the
    module docstring (``World.resolved``). Raises ``WorldError`` naming the key."""
    if isinstance(world, Mapping):
        raw = dict(world)
        text = yaml.safe_dump(raw, sort_keys=True).encode()
    else:
        p = Path(world) if (isinstance(world, Path) or str(world).endswith(".yaml")) else world_path(str(world))
        if not p.is_file():
            raise WorldError(f"no world file {p} (known worlds: {', '.join(WORLD_NAMES)})")
        text = p.read_bytes()
        raw = yaml.safe_load(text) or {}
    h = hashlib.sha256(text).hexdigest()
    data = _merge(DEFAULTS, raw, "")
    if overrides:
        data = _merge(data, overrides, "")
    for sec, keys in _SECTION_KEYS.items():
        node = data
        for part in sec.split("."):
            node = node.get(part) if isinstance(node, Mapping) else None
        if node is not None:
            unknown = set(node) - keys
            if unknown:
                raise WorldError(f"world: unknown keys {sorted(unknown)} in section {sec!r}")
    name = str(data.get("name") or (Path(str(world)).stem if not isinstance(world, Mapping) else "custom"))
    names = list(arm.joint_names)
    q0 = pose_from(data["start_pose"], np.zeros(arm.n), names, "start_pose")
    _check_range(q0, arm, "start_pose")
    ph = data["physics"]
    if int(ph["substeps"]) < 1:
        raise WorldError(f"world physics.substeps must be >= 1, got {ph['substeps']}")
    if data["sensors"]["wrench_source"] not in ("hand_ft", "joint_torque_estimate"):
        raise WorldError(f"world sensors.wrench_source must be hand_ft or joint_torque_estimate, "
                         f"got {data['sensors']['wrench_source']!r}")
    eff = h
    if overrides:
        import json

        eff = hashlib.sha256((h + json.dumps(overrides, sort_keys=True, default=str)).encode()).hexdigest()
    w = World(name=name, data=data, hash=h, start_pose=q0, effective_hash=eff)
    if data["placement_path"] is not None:
        w.path_to = pose_from(data["placement_path"]["to"], q0, names, "placement_path.to")
        _check_range(w.path_to, arm, "placement_path.to")
    _resolve(w, arm)
    return w


def _check_range(q, arm, what):
    bad = [(n, float(v)) for n, v, lo, hi in zip(arm.joint_names, q, arm.q_min, arm.q_max) if not lo <= v <= hi]
    if bad:
        raise WorldError(f"world {what}: joints outside their limits: {bad}")


def hand_segment(arm: ArmModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """W (w1 axis point) and T (hand tip) at pose q, in base coordinates."""
    W, _ = arm.frame_pose(q, "left_lower_forearm")
    H, R = arm.frame_pose(q, "left_hand")
    return W, H + HAND_TIP * R[:, 2]


def bend_axis(arm: ArmModel, q: np.ndarray) -> np.ndarray:
    """Unit axis of s1 (the normal of the arm's plane of motion when e0 = w0 = 0)."""
    _, R = arm.frame_pose(q, "left_lower_shoulder")
    return R[:, 2] / np.linalg.norm(R[:, 2])


def _unit(v):
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise WorldError("placement: degenerate direction (the path does not move the point)")
    return v / n


def _resolve(w: World, arm: ArmModel) -> None:
    d = w.data
    if d["bar"] is not None:
        b = d["bar"]
        f, s = float(b["contact_fraction"]), float(b["point_on_hand"])
        a = bend_axis(arm, w.path(f))

        def P(ff):
            W, T = hand_segment(arm, w.path(ff))
            return W + s * (T - W)

        h = 1e-4
        v = (P(f + h) - P(f - h)) / (2 * h)
        n = _unit(v - (v @ a) * a)
        c = P(f) + (float(b["radius"]) + HAND_RADIUS) * n
        a = a - (a @ np.array([0, 0, 1.0])) * np.array([0, 0, 1.0])  # exactly horizontal
        a = _unit(a)
        w.resolved["bar"] = {"center": c, "axis": a, "normal": n, "radius": float(b["radius"]),
                             "length": float(b["length"]), "top_z": float(c[2] + float(b["radius"]))}
    if d["button"] is not None:
        bt = d["button"]
        qb = pose_from(bt["pose"], w.start_pose, list(arm.joint_names), "button.pose")
        _check_range(qb, arm, "button.pose")
        h = 1e-4
        if w.path_to is not None:
            # the pose lies on (or is) the nominal path's end: press along the tip's motion there
            _, T1 = hand_segment(arm, qb)
            _, T0 = hand_segment(arm, qb - h * (w.path_to - w.start_pose))
            u = _unit(T1 - T0)
        else:
            u = _unit(arm.frame_pose(qb, "left_hand")[1][:, 2])
        _, T = hand_segment(arm, qb)
        travel, over = float(bt["travel"]), float(bt["overtravel"])
        lead = T + HAND_RADIUS * u  # leading surface of the hand tip
        face = lead - (travel + over) * u  # cap face at rest (unpressed)
        F = float(bt["press_force"])
        pre = float(bt["preload_fraction"]) * F
        if not (travel > 0 and F > 0 and 0 <= pre < F):
            raise WorldError(f"world button: need travel > 0, press_force > 0, 0 <= preload_fraction < 1; "
                             f"got travel={travel}, press_force={F}, preload={pre}")
        k = (F - pre) / travel
        w.resolved["button"] = {"pose": qb, "face": face, "direction": u, "travel": travel,
                                "press_force": F, "preload": pre, "stiffness": k,
                                "radius": float(bt["radius"])}
    if d["person"] is not None:
        pr = d["person"]
        f = float(pr["contact_fraction"])
        fore_r = 0.05  # left_upper_forearm collision radius

        def mid(ff):
            A, _ = arm.frame_pose(w.path(ff), "left_upper_forearm")
            W, _ = arm.frame_pose(w.path(ff), "left_lower_forearm")
            return 0.5 * (A + W)

        a = bend_axis(arm, w.path(f))
        h = 1e-4
        v = -(mid(f + h) - mid(f - h)) / (2 * h)  # the forearm's motion when it moves DOWN the path
        down = _unit(v - (v @ a) * a)
        touch = mid(f) + (fore_r + float(pr["radius"])) * down  # capsule axis when just touching
        a = _unit(a - (a @ np.array([0, 0, 1.0])) * np.array([0, 0, 1.0]))
        w.resolved["person"] = {"touch": touch, "axis": a, "push_direction": -down,
                                "rest": touch + float(pr["retract"]) * down,
                                "push": touch - float(pr["push_depth"]) * down}


def _geom_contact(g, contact: Mapping, default: Mapping) -> None:
    c = dict(default)
    c.update(contact or {})
    g.contype, g.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
    g.solref = np.asarray(c["solref"], float)
    g.solimp = np.asarray(c["solimp"], float)
    g.friction = np.asarray(c["friction"], float)
    g.condim = int(c["condim"])


def _quat_z_to(u: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) rotating +z onto unit vector u."""
    q = np.zeros(4)
    mujoco.mju_quatZ2Vec(q, np.asarray(u, float))
    return q


def add_world_objects(spec: mujoco.MjSpec, w: World) -> None:
    """Add the bar, button and person of a world to an arm MjSpec."""
    d, r = w.data, w.resolved
    wb = spec.worldbody
    if "bar" in r:
        b = r["bar"]
        body = wb.add_body(name="bar", pos=b["center"], quat=_quat_z_to(b["axis"]))
        g = body.add_geom(name="bar_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                          size=[b["radius"], 0.5 * b["length"], 0.0], rgba=[0.6, 0.6, 0.6, 1])
        _geom_contact(g, d["bar"].get("contact"), d["contact"])
    if "button" in r:
        bt, cfg = r["button"], d["button"]
        u = bt["direction"]
        housing = cfg.get("housing") or {"depth": 0.04, "half_width": 0.05}
        hd = float(housing["depth"])
        cap_h = 0.5 * (bt["travel"] + CAP_PROTRUSION)  # cap half height (mushroom head on a stem)
        # housing: a box behind the cap (the cap's face at rest is `face`)
        hb = wb.add_body(name="button_housing", pos=bt["face"] + (2 * cap_h + 0.5 * hd) * u,
                         quat=_quat_z_to(u))
        hw = float(housing["half_width"])
        g = hb.add_geom(name="button_housing_geom", type=mujoco.mjtGeom.mjGEOM_BOX,
                        size=[hw, hw, 0.5 * hd], rgba=[0.9, 0.8, 0.1, 1])
        _geom_contact(g, cfg.get("contact"), d["contact"])
        cb = wb.add_body(name="button_cap", pos=bt["face"] + cap_h * u, quat=_quat_z_to(u))
        cb.mass = float(cfg["mass"])
        cb.inertia = [1e-5, 1e-5, 1e-5]
        cb.ipos, cb.iquat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
        cb.explicitinertial = True
        j = cb.add_joint(name="button_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1.0])
        j.range = [0.0, bt["travel"]]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.stiffness = [bt["stiffness"], 0.0, 0.0]
        j.springref = -bt["preload"] / bt["stiffness"]
        j.damping = [float(cfg["damping"]), 0.0, 0.0]
        j.solref_limit = [0.002, 1.0]
        g = cb.add_geom(name="button_cap_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                        size=[bt["radius"], cap_h, 0.0], rgba=[0.9, 0.1, 0.1, 1])
        _geom_contact(g, cfg.get("contact"), d["contact"])
    if "person" in r:
        p, cfg = r["person"], d["person"]
        body = wb.add_body(name="person_hand", pos=p["rest"], quat=_quat_z_to(p["axis"]), mocap=True)
        g = body.add_geom(name="person_hand_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                          size=[float(cfg["radius"]), 0.5 * float(cfg["length"]), 0.0],
                          rgba=[0.9, 0.7, 0.6, 1])
        _geom_contact(g, cfg.get("contact"), d["contact"])


class PersonScript:
    """The person's scripted mocap position as a function of time, with the world's numbers
    read once (``person_position(w, t)`` is ``PersonScript(w)(t)``; the simulator keeps one).

    Cosine ramps of ``ramp_time`` into and out of each push window; the largest push wins."""

    def __init__(self, w: World):
        """Args: w: a world with a ``person`` section."""
        p, cfg = w.resolved["person"], w.data["person"]
        self.ramp = float(cfg["ramp_time"])
        self.pushes = tuple((float(push["start"]), float(push["start"]) + float(push["duration"]))
                            for push in cfg["pushes"])
        self._rest, self._delta = p["rest"], p["push"] - p["rest"]
        self._s_full = self._s(1.0)

    @staticmethod
    def _s(x: float):
        return 0.5 - 0.5 * np.cos(np.pi * min(max(x, 0.0), 1.0))

    def _at(self, s) -> np.ndarray:
        return self._rest + s * self._delta

    def __call__(self, t: float) -> np.ndarray:
        """The mocap position (3,) m, base frame, at time t (s)."""
        ramp, s = self.ramp, 0.0
        for t0, t1 in self.pushes:
            if t0 - ramp <= t <= t1 + ramp:
                if t < t0:
                    s = max(s, self._s((t - (t0 - ramp)) / ramp))
                elif t > t1:
                    s = max(s, self._s(((t1 + ramp) - t) / ramp))
                else:
                    s = max(s, self._s_full)
        return self._at(s)


def person_position(w: World, t: float) -> np.ndarray:
    """Scripted mocap position of the person's hand at time t (cosine ramps in and out)."""
    return PersonScript(w)(t)
