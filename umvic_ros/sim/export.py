"""``sea_arm_sim --export-mjcf PATH [--world NAME]``: write the simulator's model as MJCF and exit.

``umvic_ros.nodes.sim_node:main`` (the ``sea_arm_sim`` console script) hands ``--export-mjcf``
and ``--describe`` to ``main(argv)`` here, without starting ROS; the same without the script:
``python -m umvic_ros.sim.export --export-mjcf out.xml --world bar``. With the default linear
springs the file is self-contained: plain ``mujoco.MjModel.from_xml_path`` gets the same rotors
(armature), spring tendons (stiffness K, damping D), motors (ctrlrange +-tau_max), link
friction, joint limits, world objects and options (timestep = control_dt / substeps,
integrator); a cubic spring is written as MuJoCo's polynomial tendon stiffness, which only
MuJoCo >= 4 reads. Not in the file: the clamp counter,
sensor noise, events and the person's mocap script (SeaArmSim's Python side).
``--describe`` prints the world's resolved geometry (placement rules) as JSON instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from umvic_ros.sim.arm import SeaArmSim


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in np.atleast_1d(np.asarray(v, float)))


def _poly(v) -> str:
    v = np.asarray(v, float)
    return _fmt(v) if np.any(v[1:] != 0.0) else _fmt(v[:1])


def full_precision_xml(spec) -> str:
    """``spec.to_xml()`` with the numbers that matter rewritten at full double precision.

    MuJoCo's XML writer prints 6 significant digits; this rewrites body poses and inertials,
    joint ranges/armature/damping/friction/springs, tendon stiffness/damping, actuator
    ctrlrange and geom poses/sizes from the spec, so the exported model equals the in-code
    one (test/test_sim.py compares trajectories).
    """
    root = ET.fromstring(spec.to_xml())
    by = {tag: {e.get("name"): e for e in root.iter(tag) if e.get("name")}
          for tag in ("body", "joint", "geom", "fixed", "general")}
    for b in spec.bodies:
        e = by["body"].get(b.name)
        if e is None:
            continue
        if "pos" in e.attrib:
            e.set("pos", _fmt(b.pos))
        if "quat" in e.attrib:
            e.set("quat", _fmt(b.quat))
        ie = e.find("inertial")
        if ie is not None:
            for k in ("quat", "diaginertia", "fullinertia"):
                ie.attrib.pop(k, None)
            ie.set("pos", _fmt(b.ipos))
            ie.set("mass", _fmt(b.mass))
            if np.isfinite(b.fullinertia[0]):
                ie.set("fullinertia", _fmt(b.fullinertia))
            else:
                ie.set("quat", _fmt(b.iquat))
                ie.set("diaginertia", _fmt(b.inertia))
    for j in spec.joints:
        e = by["joint"].get(j.name)
        if e is None:
            continue
        if "range" in e.attrib:
            e.set("range", _fmt(j.range))
        for key, val in (("armature", j.armature), ("frictionloss", j.frictionloss), ("springref", j.springref)):
            if key in e.attrib or val:
                e.set(key, _fmt(val))
        for key, val in (("damping", j.damping), ("stiffness", j.stiffness)):
            if key in e.attrib or np.any(np.asarray(val) != 0):
                e.set(key, _poly(val))
    for t in spec.tendons:
        e = by["fixed"].get(t.name)
        if e is not None:
            e.set("stiffness", _poly(t.stiffness))
            e.set("damping", _poly(t.damping))
    for a in spec.actuators:
        e = by["general"].get(a.name)
        if e is not None and "ctrlrange" in e.attrib:
            e.set("ctrlrange", _fmt(a.ctrlrange))
    for g in spec.geoms:
        e = by["geom"].get(g.name)
        if e is None:
            continue
        for key, val in (("pos", g.pos), ("quat", g.quat)):
            if key in e.attrib:
                e.set(key, _fmt(val))
        if "size" in e.attrib:
            n = len(e.get("size").split())
            e.set("size", _fmt(np.asarray(g.size)[:n]))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def export_mjcf(path: str | Path, world: str = "free", control_dt: float = 5e-4) -> Path:
    """Write the MJCF of ``SeaArmSim(world, control_dt=control_dt)`` to ``path`` (parent
    directories created); returns the path. Raises as ``SeaArmSim`` for an invalid world."""
    sim = SeaArmSim(world=world, control_dt=control_dt)
    xml = full_precision_xml(sim.spec)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(xml)
    return p


def build_parser(prog: str = "sea_arm_sim") -> argparse.ArgumentParser:
    """The parser of ``--export-mjcf PATH``, ``--world NAME``, ``--control-dt S``, ``--describe``."""
    ap = argparse.ArgumentParser(prog=prog, description="Export the series-elastic arm simulator model.")
    ap.add_argument("--export-mjcf", metavar="PATH", help="write the model as MJCF to PATH and exit")
    ap.add_argument("--world", default="free", help="world name (config/worlds/NAME.yaml) or a YAML path")
    ap.add_argument("--control-dt", type=float, default=5e-4, help="control period (s); timestep = dt / substeps")
    ap.add_argument("--describe", action="store_true", help="print the world's resolved geometry as JSON")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run the export (or ``--describe``) for ``argv``; returns 0, or 2 when neither is asked."""
    a = build_parser().parse_args(argv)
    if a.describe:
        print(json.dumps(SeaArmSim(world=a.world, control_dt=a.control_dt).describe(), indent=2))
        return 0
    if not a.export_mjcf:
        print("nothing to do: give --export-mjcf PATH (or --describe)", file=sys.stderr)
        return 2
    p = export_mjcf(a.export_mjcf, a.world, a.control_dt)
    print(f"wrote {p} (world {a.world})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
