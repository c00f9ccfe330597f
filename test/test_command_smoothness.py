"""The command UMVIC sends is smooth (metrics.json's ``torque_chatter_Nm``: RMS of the command
minus its centred 20 ms moving mean; ``max_command_step_Nm``: the largest change between two
consecutive commands, the samples of an abrupt gain decrease apart), in free motion and in
contact, on the shipped experiments (in-process harness, shortened):

* track_fast to 10 s (homing, settle, 3 s of the fast pattern), umvic and motor_pd (the
  comparison run of umvic_report): chatter <= 0.3 Nm on every joint and at most 2 x motor_pd's
  on the joints that move (s1, e1, w1), largest step <= 2 Nm (measured on the whole runs:
  chatter <= 0.048 Nm, 1.25-1.51 x motor_pd's, step 0.31 Nm; with the bang-bang ``sign_l1``
  PSS, the former default, this 10 s run measures chatter 3.4 Nm and a 21 Nm step);
* phri_fast to 8 s (the first push, 5-7 s, and its release): the same bounds while the trigger
  drops and restores the gains, the gain decrease reported apart.
"""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")
pytest.importorskip("rosbags")  # the harness records through the bag layer

from umvic_ros.experiments.config import load_experiment  # noqa: E402
from umvic_ros.experiments.harness import run_harness  # noqa: E402
from umvic_ros.experiments.robustness import parse_key  # noqa: E402
from umvic_ros.model import ArmModel  # noqa: E402

CHATTER_MAX = 0.3  # Nm
STEP_MAX = 2.0  # Nm
MOVING = ("left_s1", "left_e1", "left_w1")


@pytest.fixture(scope="module")
def model():
    return ArmModel()


def _metrics(key: str, duration: float, model) -> dict:
    name, kw = parse_key(key)
    exp = load_experiment(name).with_options(controller=kw.pop("controller", None), duration=duration)
    return run_harness(exp, model=model, **kw).metrics


def _smooth(m: dict) -> tuple[dict, dict]:
    j = m["joints"]
    return ({k: v["torque_chatter_Nm"] for k, v in j.items()}, {k: v["max_command_step_Nm"] for k, v in j.items()})


@pytest.mark.timeout(600)
def test_free_motion_command_is_smooth_and_as_quiet_as_motor_pd(model):
    chatter, step = _smooth(_metrics("track_fast", 10.0, model))
    chatter_pd, _ = _smooth(_metrics("track_fast@motor_pd", 10.0, model))
    assert max(chatter.values()) <= CHATTER_MAX, chatter
    assert max(step.values()) <= STEP_MAX, step
    for j in MOVING:
        assert chatter[j] <= 2.0 * chatter_pd[j], (j, chatter[j], chatter_pd[j])


@pytest.mark.timeout(600)
def test_contact_command_is_smooth_with_the_gain_decrease_apart(model):
    m = _metrics("phri_fast", 8.0, model)
    assert m["trigger_events"] >= 1  # the push dropped the gains
    chatter, step = _smooth(m)
    assert max(chatter.values()) <= CHATTER_MAX, chatter
    assert max(step.values()) <= STEP_MAX, step
    assert m["command_smoothness"]["gain_drop"]["samples"] >= 1
