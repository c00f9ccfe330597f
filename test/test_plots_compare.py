"""umvic_plot --compare (runs overlaid, Fig. 7 style), --format png|pdf|svg, and bags recorded
under other topic names (``ros2 bag record`` on a robot: a topic map, wall-clock stamps, no
custom_data). The figures' line data are checked against the bags' numbers."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it
pytest.importorskip("matplotlib")  # rosdep key python3-matplotlib (exec_depend of umvic_plot)

from umvic_ros.bags import BagWriter  # noqa: E402
from umvic_ros.bags import messages as bm  # noqa: E402
from umvic_ros.bags.run import Run, parse_topic_map  # noqa: E402
from umvic_ros.plots.cli import main as plot_main  # noqa: E402
from umvic_ros.plots.compare import fig_compare_tracking_error, plot_compare  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402

JOINTS = ["left_s1", "left_e1", "left_w1"]
RATE = 200.0
STEPS = 400          # 2 s: whole periods of the 5 Hz error
MAGIC = {"png": b"\x89PNG", "pdf": b"%PDF", "svg": b"<?xml"}


def write_small_run(path, err_amp, *, controller="umvic", names=None, t0=0.0, meta=True, gains=True):
    """A run bag: joint_states, ~/q_d, torque_command_stamped (and ~/gains), q - q_d =
    err_amp[i] sin(2 pi 5 t); ``names``: spec -> recorded name (default the resolved names);
    ``t0``: added to every stamp (a robot's wall clock)."""
    names = names or {}
    topic = {s: names.get(s, s.resolved()) for s in (T.JOINT_STATES, T.SIG_Q_D, T.TORQUE_COMMAND_STAMPED, T.SIG_GAINS)}
    custom = {"experiment": "track_slow", "controller": controller, "joints": JOINTS} if meta else None
    with BagWriter(path, custom_data=custom) as bag:
        for spec, name in topic.items():
            if spec is not T.SIG_GAINS or gains:
                bag.add_topic(name, spec.type_name, T.qos_fields(spec, T.REALTIME))
        for k in range(STEPS):
            t = k / RATE
            q_d = 0.3 * np.sin(2 * np.pi * 0.5 * t) * np.ones(3)
            q = q_d + np.asarray(err_amp) * np.sin(2 * np.pi * 5.0 * t)
            ns = int(round((t0 + t) * 1e9))
            tau = np.array([1.0, 2.0, 3.0]) * np.sin(2 * np.pi * t) * (2.0 if controller != "umvic" else 1.0)
            bag.write(topic[T.JOINT_STATES], ns, bm.joint_state(t0 + t, ["head_pan"] + JOINTS, np.r_[0.0, q]))
            bag.write(topic[T.SIG_Q_D], ns, bm.joint_state(t0 + t, JOINTS, q_d))
            bag.write(topic[T.TORQUE_COMMAND_STAMPED], ns, bm.joint_state(t0 + t, JOINTS, q, np.zeros(3), tau))
            if gains:
                g = np.array([[1000.0, 10.0, 300.0 + 100 * i, 5.0] for i in range(3)]).reshape(-1)
                bag.write(topic[T.SIG_GAINS], ns, bm.joint_state(t0 + t, [f"{j}/{n}" for j in JOINTS
                                                                         for n in T.GAIN_NAMES], g))


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    a, b = root / "run_a", root / "run_b"
    a.mkdir()
    write_small_run(a / "bag", [0.001, 0.002, 0.004])                        # a run directory
    write_small_run(b, [0.0015, 0.001, 0.002], controller="umvic_full_model", gains=False)  # a bag directory
    return a, b


def test_compare_overlays_the_tracking_error_of_each_run(two_runs, tmp_path, capsys):
    a, b = two_runs
    assert plot_main(["--compare", str(a), str(b), "--out", str(tmp_path / "fig")]) == 0
    printed = capsys.readouterr().out
    for name in ("compare_tracking_error", "compare_torques", "compare_gains"):
        path = tmp_path / "fig" / f"{name}.png"
        assert f"{name}: {path}" in printed and path.read_bytes()[:4] == MAGIC["png"]
    runs = [Run(a / "bag"), Run(b)]
    fig = fig_compare_tracking_error(runs, ["umvic", "umvic_full_model"], JOINTS)
    amps = ([0.001, 0.002, 0.004], [0.0015, 0.001, 0.002])
    for i, ax in enumerate(fig.axes):
        lines = ax.get_lines()
        assert [ln.get_label().split(" (")[0] for ln in lines] == ["umvic", "umvic_full_model"]
        for ln, amp, run in zip(lines, amps, runs):
            t = ln.get_xdata()
            np.testing.assert_allclose(t, np.arange(STEPS) / RATE, atol=1e-9)
            np.testing.assert_allclose(ln.get_ydata(), 1e3 * amp[i] * np.sin(2 * np.pi * 5.0 * t), atol=1e-9)
            # the legend's RMS: amplitude / sqrt(2) over whole periods
            assert f"rms {1e3 * amp[i] / np.sqrt(2):.2f} mrad" in ln.get_label()


def test_compare_labels_formats_joints_and_a_run_without_a_topic(two_runs, tmp_path):
    a, b = two_runs
    res = plot_compare([a, b], tmp_path, labels=["A", "B"], joints=["e1", "left_w1"], fmt="svg")
    for name, path in res.items():
        assert path.suffix == ".svg" and path.read_bytes()[:5] == MAGIC["svg"], name
    from umvic_ros.plots.compare import fig_compare_gains, open_run

    runs = [open_run(a), open_run(b)]
    fig = fig_compare_gains(runs, ["A", "B"], ["left_e1"])
    assert "no data: B" in fig.texts[0].get_text()            # b has no ~/gains: named, not faked
    assert [ln.get_label() for ln in fig.axes[0].get_lines()] == ["A"]
    with pytest.raises(ValueError, match="two runs or more"):
        plot_compare([a], tmp_path)
    with pytest.raises(ValueError, match="joint 'w9' is not in every run"):
        plot_compare([a, b], tmp_path, joints=["w9"])
    with pytest.raises(ValueError, match="format 'jpg'"):
        plot_compare([a, b], tmp_path, fmt="jpg")


@pytest.mark.parametrize("fmt", ["pdf", "svg"])
def test_single_run_figures_in_pdf_and_svg(two_runs, tmp_path, capsys, fmt):
    a, _ = two_runs
    assert plot_main([str(a / "bag"), "--out", str(tmp_path), "--format", fmt, "--only", "tracking"]) == 0
    path = tmp_path / f"tracking.{fmt}"
    assert f"tracking: {path}" in capsys.readouterr().out
    assert path.read_bytes()[:len(MAGIC[fmt])] == MAGIC[fmt]


def test_a_robot_bag_under_other_names_plots_with_a_topic_map(tmp_path, capsys):
    """``ros2 bag record`` of a robot's topics: /robot/joint_states (with the robot's other
    joints), the controller in a namespace, wall-clock stamps, no custom_data."""
    bag = tmp_path / "robot_bag"
    names = {T.JOINT_STATES: "/robot/joint_states", T.SIG_Q_D: "/left/umvic_controller/q_d",
             T.TORQUE_COMMAND_STAMPED: "/left/torque_command_stamped", T.SIG_GAINS: "/left/umvic_controller/gains"}
    t_wall = 1_767_225_600.0       # 2026-01-01
    write_small_run(bag, [0.001, 0.002, 0.004], names=names, t0=t_wall, meta=False)
    out = tmp_path / "fig"
    assert plot_main([str(bag), "--out", str(out)]) == 0           # without the map: nothing to draw
    assert "tracking: skipped" in capsys.readouterr().out
    args = [str(bag), "--out", str(out), "--topic", "joint_states=/robot/joint_states",
            "--topic", "~/q_d=/left/umvic_controller/q_d", "--topic", "torque_command_stamped=/left/torque_command_stamped",
            "--topic", "gains=/left/umvic_controller/gains"]
    assert plot_main(args) == 0
    printed = capsys.readouterr().out
    for name in ("tracking", "gains", "torques"):
        assert f"{name}: {out / (name + '.png')}" in printed, printed
    run = Run(bag, topics=parse_topic_map(args[4::2]), rebase=True)
    assert run.t0 == pytest.approx(t_wall) and run.joints == tuple(JOINTS)
    from umvic_ros.plots.figures import fig_tracking

    ax = fig_tracking(run).axes[0]
    q = ax.get_lines()[0]
    np.testing.assert_allclose(q.get_xdata(), np.arange(STEPS) / RATE, atol=1e-6)   # from the first state
    np.testing.assert_allclose(q.get_ydata(), run.joint_states(T.JOINT_STATES).position[:, 1])
    # compare two such runs: the same map for both
    bag2 = tmp_path / "robot_bag2"
    write_small_run(bag2, [0.002, 0.002, 0.002], names=names, t0=t_wall + 600, meta=False)
    assert plot_main(["--compare", str(bag), str(bag2), "--out", str(out), *args[3:]]) == 0
    assert "compare_tracking_error: " + str(out / "compare_tracking_error.png") in capsys.readouterr().out


def test_bad_topic_maps_and_arguments_are_refused(two_runs, tmp_path, capsys):
    a, _ = two_runs
    with pytest.raises(ValueError, match="unknown key 'joints'.*joint_states, motor_states"):
        parse_topic_map(["joints=/robot/joint_states"])
    with pytest.raises(ValueError, match="must be absolute"):
        parse_topic_map(["joint_states=robot/joint_states"])
    assert plot_main([str(a / "bag"), "--out", str(tmp_path), "--topic", "q_d"]) == 2
    assert "expected KEY=/recorded/name" in capsys.readouterr().err
    assert plot_main(["--out", str(tmp_path)]) == 2                    # neither BAG nor --compare
    assert plot_main([str(a / "bag"), "--out", str(tmp_path), "--only", "compare_gains"]) == 2
    assert "not drawn without --compare" in capsys.readouterr().err
