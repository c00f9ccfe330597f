"""The URDF's visual elements (for RViz and robot_state_publisher) do not change the simulated arm:
the MuJoCo model the simulator builds from the URDF with them is the one it builds without them,
field by field, and a run on it is bit-identical. The builder refuses a URDF whose visual
elements MuJoCo would keep (they would become colliding geoms)."""

from __future__ import annotations

import re

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from umvic_ros.model import ArmModel  # noqa: E402
from umvic_ros.paths import urdf_path  # noqa: E402
from umvic_ros.sim import builder  # noqa: E402

FIELDS = ("ngeom", "nbody", "njnt", "geom_type", "geom_size", "geom_pos", "geom_quat", "geom_contype",
          "geom_conaffinity", "body_mass", "body_inertia", "body_ipos", "body_iquat", "jnt_range", "dof_armature")


def _stripped(tmp_path):
    text = urdf_path().read_text()
    out = re.sub(r"\s*<visual>.*?</visual>", "", text, flags=re.S)
    assert out.count("<visual>") == 0 and out.count("<collision>") == text.count("<collision>")
    p = tmp_path / "no_visuals.urdf"
    p.write_text(out)
    return p


def test_every_collision_has_a_visual():
    text = urdf_path().read_text()
    assert text.count("<visual>") == text.count("<collision>") == 8
    assert 'discardvisual="true"' in text


def test_the_visuals_do_not_change_the_simulated_arm(tmp_path, monkeypatch):
    from umvic_ros.sim import SeaArmSim

    def run():
        sim = SeaArmSim(world="free", seed=3)
        sim.reset()
        qs = []
        for k in range(400):
            sim.step(np.full(7, 2.0 * np.sin(0.01 * k)))
            qs.append(sim.sensors().q.copy())
        return sim, np.array(qs)

    a, qa = run()
    monkeypatch.setattr(builder, "urdf_path", lambda: _stripped(tmp_path))
    b, qb = run()
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a.m, f), getattr(b.m, f), err_msg=f)
    np.testing.assert_array_equal(qa, qb)


def test_the_builder_refuses_visuals_mujoco_would_keep(tmp_path, monkeypatch):
    p = tmp_path / "keeps_visuals.urdf"
    p.write_text(urdf_path().read_text().replace('discardvisual="true"', 'discardvisual="false"'))
    monkeypatch.setattr(builder, "urdf_path", lambda: p)
    with pytest.raises(ValueError, match="discardvisual"):
        builder.build_arm_spec(builder.PlantParams.from_model(ArmModel()), timestep=2.5e-4)
