"""Deliberate model mismatch: the simulated plant differs from the controller's model.

A ``perturbation`` mapping (SeaArmSim argument, or a world file's ``perturbation`` section;
the argument is applied on top of the world's) changes the *plant only*; the controller keeps
reading urdf/ + config/sea_arm.yaml through ``ArmModel``. Keys (all optional):

  K, D, J:    relative factors on the SEA parameters: a number (all joints), a list in model
              joint order, or {joint: factor}. E.g. ``{"K": 0.9}`` = 10 % softer springs
              (K, J factors > 0; D >= 0, so ``{"D": 0}`` removes the flexure damping).
  link_mass:  factor on mass *and* inertia of link bodies: a number (all seven moving links)
              or {body_name: factor}.
  payload:    {mass: kg, com: [x, y, z] m in the left_hand frame, inertia: [ixx, iyy, izz]}.
  friction:   {viscous: .., coulomb: ..}: absolute link-side values (Nms/rad, Nm), number,
              list or {joint: value}; replaces config/sea_arm.yaml link_friction.

Plant options (world section ``plant``), not mismatches but model variants, default off:
  spring_cubic: k3 (Nm/rad^3), tau_s = K d + k3 d^3 + D d',  d = th - q (number/list/{joint: v})
  s1_assist:    {stiffness: Nm/rad, q_ref: rad}: S1 gravity-assist spring on the s1 link.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from umvic_ros.sim.builder import PlantParams

PERTURBATION_KEYS = ("K", "D", "J", "link_mass", "payload", "friction")


def per_joint(value: Any, names: Sequence[str], key: str, default: float) -> np.ndarray:
    """A number, a list in ``names`` order or a {joint: value} mapping -> array."""
    n = len(names)
    if value is None:
        return np.full(n, default)
    if isinstance(value, Mapping):
        unknown = [k for k in value if k not in names]
        if unknown:
            raise ValueError(f"{key}: unknown joints {unknown}")
        arr = np.array([float(value.get(j, default)) for j in names])
    elif np.isscalar(value):
        arr = np.full(n, float(value))
    else:
        arr = np.array(value, dtype=float).reshape(-1)
        if arr.shape != (n,):
            raise ValueError(f"{key}: {arr.size} values for {n} joints")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{key}: non-finite values {arr.tolist()}")
    return arr


def apply(params: PlantParams, perturbation: Mapping | None, plant: Mapping | None,
          link_bodies: Sequence[str]) -> PlantParams:
    """A new PlantParams with the perturbation and plant options applied (validated)."""
    names = params.joint_names
    p = PlantParams(**{k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(params).items()})
    pert = dict(perturbation or {})
    unknown = set(pert) - set(PERTURBATION_KEYS)
    if unknown:
        raise ValueError(f"perturbation: unknown keys {sorted(unknown)} (known: {PERTURBATION_KEYS})")
    for key in ("K", "D", "J"):
        if key in pert:
            f = per_joint(pert[key], names, f"perturbation.{key}", 1.0)
            if np.any(f < 0.0) or (key != "D" and np.any(f == 0.0)):
                need = ">= 0" if key == "D" else "> 0"
                raise ValueError(f"perturbation.{key}: factors must be {need}, got {f.tolist()}")
            setattr(p, key, getattr(p, key) * f)
    if "link_mass" in pert:
        lm = pert["link_mass"]
        table = {b: float(lm) for b in link_bodies} if np.isscalar(lm) else {str(k): float(v) for k, v in lm.items()}
        for b, f in table.items():
            if not (np.isfinite(f) and f > 0.0):
                raise ValueError(f"perturbation.link_mass.{b} must be > 0, got {f}")
        p.link_mass_scale = table
    if "payload" in pert and pert["payload"]:
        pl = dict(pert["payload"])
        bad = set(pl) - {"mass", "com", "inertia"}
        if bad:
            raise ValueError(f"perturbation.payload: unknown keys {sorted(bad)}")
        p.payload_mass = float(pl.get("mass", 0.0))
        p.payload_com = np.array(pl.get("com", [0.0, 0.0, 0.0]), float).reshape(3)
        p.payload_inertia = np.array(pl.get("inertia", [0.0, 0.0, 0.0]), float).reshape(3)
        if not (np.isfinite(p.payload_mass) and p.payload_mass >= 0.0):
            raise ValueError(f"perturbation.payload.mass must be >= 0, got {p.payload_mass}")
    if "friction" in pert:
        fr = dict(pert["friction"])
        bad = set(fr) - {"viscous", "coulomb"}
        if bad:
            raise ValueError(f"perturbation.friction: unknown keys {sorted(bad)}")
        if "viscous" in fr:
            p.link_viscous = per_joint(fr["viscous"], names, "perturbation.friction.viscous", 0.0)
        if "coulomb" in fr:
            p.link_coulomb = per_joint(fr["coulomb"], names, "perturbation.friction.coulomb", 0.0)
        if np.any(p.link_viscous < 0) or np.any(p.link_coulomb < 0):
            raise ValueError("perturbation.friction: values must be >= 0")
    plant = dict(plant or {})
    p.spring_cubic = per_joint(plant.get("spring_cubic", 0.0), names, "plant.spring_cubic", 0.0)
    s1 = dict(plant.get("s1_assist") or {})
    p.s1_assist_stiffness = float(s1.get("stiffness", 0.0))
    p.s1_assist_q_ref = float(s1.get("q_ref", 0.0))
    if not (np.isfinite(p.s1_assist_stiffness) and p.s1_assist_stiffness >= 0):
        raise ValueError(f"plant.s1_assist.stiffness must be >= 0, got {p.s1_assist_stiffness}")
    return p
