"""``umvic_bench stiffness`` (bench/stiffness.py): the static link stiffness of the hold.

Formula: H = diag(k) + G(q_h), k = K (K_PM + K_PJ) / (K + K_PM) (design note section 8); the
nonlinear static solve agrees with it for the benchmark's small loads. The simulator (world
free, the node's ControlLoop, config/umvic.yaml with the Lipschitz PSS) measures the contact
set within 5 % of the formula on e1 and at the hand.
"""

import numpy as np
import pytest

from umvic_ros.bench import stiffness as S
from umvic_ros.bench.cli import build_parser
from umvic_ros.model import ArmModel
from umvic_ros.params import load_config
from umvic_ros.params.loader import load_params_file
from umvic_ros.paths import config_path

#: the law options the measurement runs with (a Lipschitz PSS: the arm comes to rest under a
#: constant load; sign_l1's bang-bang limit cycle stiffens it by 5-7 %, measured)
LAW = {"umvic": {"pss_distribution": "min_norm_reg", "pss_reg": 0.3, "E_psi0": 1.0}}


@pytest.fixture(scope="module")
def model():
    return ArmModel()


def test_formula_static_solve_and_linearisation_agree(model):
    cfg = load_config(load_params_file(config_path("umvic.yaml")), model)
    q_h, u = S.hold_pose_and_push(model)
    np.testing.assert_allclose(q_h, [0.0, 0.78, 0.0, 0.68, 0.0, 0.0, 0.0], atol=1e-12)
    assert u @ np.array([0.6913, 0.6913, 0.2102]) > 0.999
    for name, gs in S.gain_sets(cfg).items():
        f = S.formula(model, gs, q_h, u, S.DEFAULT_JOINTS)
        for v in list(f["joints"].values()) + [f["hand"]]:
            assert v["static"] == pytest.approx(v["linear"], rel=0.02), (name, v)
        # at rest under the static solve's q the law's hold equation holds: a residual check
        tau = np.zeros(7)
        tau[3] = 2.5
        q = S.static_solve(model, gs, q_h, tau)
        K = np.asarray(model.sea.K)
        res = (1 + gs.K_PM / K) * (model.gravity(q) - model.gravity(q_h) - tau) + (gs.K_PM + gs.K_PJ) * (q - q_h)
        assert np.abs(res).max() < 1e-9


@pytest.mark.timeout(300)
def test_simulator_measures_the_contact_set_within_5_percent_of_the_formula(tmp_path):
    res = S.run(tmp_path / "s.json", sets=("contact",), joints=("left_e1",), overrides=LAW)
    c = res["sets"]["contact"]["compare"]
    for key in ("left_e1", "hand"):
        assert c[key]["measured_over_formula"] == pytest.approx(1.0, abs=0.05), (key, c[key])
    assert res["sets"]["contact"]["measured"]["clamped_steps"] == 0
    assert (tmp_path / "s.json").exists()


def test_cli_has_the_stiffness_subcommand():
    a = build_parser().parse_args(["stiffness", "--json", "x.json", "--sets", "contact"])
    assert a.func is not None and a.sets == "contact" and a.json == "x.json"
