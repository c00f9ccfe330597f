"""umvic_plot on a synthetic run bag: every figure is drawn, headless, and is a real PNG of a
readable size; figures whose topics are missing are skipped, not faked."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it
pytest.importorskip("matplotlib")  # rosdep key python3-matplotlib (exec_depend of umvic_plot)

import matplotlib

from run_bag import write_run_bag
from umvic_ros.bags import BagWriter
from umvic_ros.bags import messages as bm
from umvic_ros.runtime import topics as T
from umvic_ros.plots import FIGURES, plot_run
from umvic_ros.plots.cli import main as plot_main


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "bag"
    write_run_bag(path, rate_hz=200.0, duration_s=2.5)
    return path


def test_cli_draws_every_figure(run_bag, tmp_path, capsys):
    assert plot_main([str(run_bag), "--out", str(tmp_path / "fig")]) == 0
    printed = capsys.readouterr().out
    assert matplotlib.get_backend().lower() == "agg"
    for name in FIGURES:
        png = tmp_path / "fig" / f"{name}.png"
        assert f"{name}: {png}" in printed
        head = png.read_bytes()[:24]
        assert head[:8] == b"\x89PNG\r\n\x1a\n"
        width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        assert 600 <= width <= 1400 and 300 <= height <= 1400, (name, width, height)


def test_missing_topics_skip_their_figures(tmp_path):
    path = tmp_path / "bag"
    names = ["a", "b"]
    with BagWriter(path, custom_data={"joints": names, "tau_max": [1.0, 2.0]}) as bag:
        for spec in (T.JOINT_STATES, T.SIG_Q_D):
            bag.add_topic(spec.resolved(), spec.type_name, T.qos_fields(spec, T.LOCKSTEP))
        for k in range(20):
            t = 0.01 * k
            bag.write("/joint_states", k + 1, bm.joint_state(t, names, [t, -t]))
            bag.write("/umvic_controller/q_d", k + 1, bm.joint_state(t, names, [t, -t + 0.001]))
    result = plot_run(path, tmp_path / "fig")
    assert result["tracking"] == tmp_path / "fig" / "tracking.png"
    assert all(result[k] is None for k in FIGURES if k != "tracking")
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == ["tracking.png"]


def test_unknown_figure_and_missing_bag_are_errors(run_bag, tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown figures"):
        plot_run(run_bag, tmp_path, ["nope"])
    assert plot_main([str(tmp_path / "no_bag"), "--out", str(tmp_path)]) == 2
    assert "not a rosbag2 bag" in capsys.readouterr().err


def test_figure_data_is_the_bag_data(run_bag):
    """The tracking figure plots exactly the recorded q and q_d (not resampled)."""
    from umvic_ros.bags.run import Run
    from umvic_ros.plots.figures import fig_tracking

    run = Run(run_bag)
    fig = fig_tracking(run)
    ax = fig.axes[0]
    q_line, qd_line = ax.get_lines()[:2]
    js = run.joint_states(T.JOINT_STATES)
    np.testing.assert_array_equal(q_line.get_ydata(), js.position[:, 0])
    np.testing.assert_array_equal(q_line.get_xdata(), js.stamp)
    assert qd_line.get_label() == "q_d"


def test_moving_mean_keeps_constants_and_ends():
    from umvic_ros.plots.figures import _moving_mean

    t = np.arange(1000) * 5e-4
    np.testing.assert_allclose(_moving_mean(t, np.full(1000, 3.0), 0.02), 3.0)
    chatter = 2.0 + np.where(np.arange(1000) % 2, 1.0, -1.0)     # +-1 at the sample rate
    mean = _moving_mean(t, chatter, 0.02)
    assert np.max(np.abs(mean[50:-50] - 2.0)) < 0.03
    assert _moving_mean(t[:2], chatter[:2], 0.02) is None
