"""Runs overlaid: the paper's comparison figures (Fig. 7: the link position errors of s1, e1 and
w1 with UMVIC and with the full-model controller, one axis per joint, one line per run).

``umvic_plot --compare RUN_A RUN_B ... --out DIR`` (:mod:`umvic_ros.plots.cli`) or
:func:`plot_compare`. A RUN is a run directory of ``umvic_experiment`` (its ``bag/``) or a bag
directory, also one recorded on a robot with ``ros2 bag record`` (read with a topic map, times
from its first state: ``bags.run.Run(topics=..., rebase=True)``). Figures, one file each:

* ``compare_tracking_error``: q - q_d (mrad) per joint at matched stamps, the RMS of each run
  in the legend;
* ``compare_torques``: the motor torque command per joint (``torque_command_stamped``);
* ``compare_gains``: K_PJ in use per joint (``~/gains``).

A run that lacks a figure's topics is left out of that figure (and named in its title); a
figure no run has data for is skipped.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable, Mapping, Sequence

import numpy as np

from umvic_ros.bags.run import Run, match_stamps
from umvic_ros.plots.figures import check_format, plt, save_figures
from umvic_ros.runtime import topics as T

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: one colour per run, in order (the first run is the reference: dark blue)
RUN_COLORS = ("#1f4e9c", "#d1495b", "#2a9d3f", "#edae49", "#6a4c93", "#555555")


def open_run(path: Path | str, topics: Mapping[str, str] | None = None) -> Run:
    """The run at ``path``: a run directory holding ``bag/``, or a bag directory.

    Raises:
        ValueError: no bag there (BagError), or a bad topic map key.
    """
    p = Path(path)
    bag = p / "bag" if (p / "bag" / "metadata.yaml").is_file() else p
    return Run(bag, topics=topics, rebase=True)


def run_labels(runs: Sequence[Run], given: Sequence[str] | None = None) -> list[str]:
    """A legend label per run: ``given`` (one per run), else the controller (and experiment
    when they differ between the runs), else the directory name; repeated labels get the
    directory name added.

    Raises:
        ValueError: ``given`` has not one label per run.
    """
    if given:
        if len(given) != len(runs):
            raise ValueError(f"{len(given)} labels for {len(runs)} runs")
        return list(given)
    dirs = [r.path.parent.name if r.path.name == "bag" else r.path.name for r in runs]
    exps = {r.meta.get("experiment") for r in runs}
    labels = []
    for r, d in zip(runs, dirs):
        parts = [str(r.meta["controller"])] if r.meta.get("controller") else []
        if len(exps) > 1 and r.meta.get("experiment"):
            parts.append(str(r.meta["experiment"]))
        labels.append(", ".join(parts) or d)
    return [f"{lb} ({d})" if labels.count(lb) > 1 else lb for lb, d in zip(labels, dirs)]


def common_joints(runs: Sequence[Run], wanted: Sequence[str] | None = None) -> list[str]:
    """The joints to draw: ``wanted`` (full names, or the part after the prefix: ``s1`` for
    ``left_s1``) in that order, else every joint of the first run the others have too.

    Raises:
        ValueError: a wanted joint is not in every run (the message lists theirs).
    """
    sets = [list(r.joints) for r in runs]
    common = [j for j in sets[0] if all(j in s for s in sets[1:])]
    if not wanted:
        return common
    out = []
    for w in wanted:
        hit = [j for j in common if j == w or j.split("_", 1)[-1] == w]
        if len(hit) != 1:
            raise ValueError(f"joint {w!r} is not in every run; the runs have {common}")
        out.append(hit[0])
    return out


def tracking_error(run: Run, joints: Sequence[str]) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, err): the stamps (s) of the matched control steps and q - q_d (rad, steps x
    ``joints``), q from ``joint_states``, q_d from ``~/q_d`` matched by stamp; None without
    either topic."""
    js, q_d = run.joint_states(T.JOINT_STATES), run.joint_states(T.SIG_Q_D)
    if js is None or q_d is None:
        return None
    ia, ib = match_stamps(q_d.stamp, js.stamp)
    err = js.position[ib][:, js.columns(joints)] - q_d.position[ia][:, q_d.columns(joints)]
    return q_d.stamp[ia], err


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")


def _short(joint: str) -> str:
    return joint.split("_", 1)[1] if "_" in joint else joint


def _overlay(runs: Sequence[Run], labels: Sequence[str], joints: Sequence[str], title: str, ylabel: str,
             series: Callable[[Run], tuple[np.ndarray, np.ndarray, list[str]] | None]) -> Figure | None:
    """One axis per joint, one line per run: ``series(run)`` -> (t, values steps x joints,
    per-joint legend suffixes) or None (the run is left out and named in the title)."""
    data = [series(r) for r in runs]
    if all(d is None for d in data):
        return None
    fig, axes = plt.subplots(len(joints), 1, sharex=True, figsize=(8.0, 0.9 + 1.6 * len(joints)), squeeze=False)
    axes = list(axes[:, 0])
    missing = [lb for lb, d in zip(labels, data) if d is None]
    fig.suptitle(title + (f"  (no data: {', '.join(missing)})" if missing else ""), fontsize=10)
    for k, (lb, d) in enumerate(zip(labels, data)):
        if d is None:
            continue
        t, y, notes = d
        for i, ax in enumerate(axes):
            ax.plot(t, y[:, i], color=RUN_COLORS[k % len(RUN_COLORS)], lw=1.0 if k else 1.3,
                    alpha=0.9, label=f"{lb}{notes[i]}")
    for ax, j in zip(axes, joints):
        ax.set_ylabel(f"{_short(j)} [{ylabel}]")
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.3 * (hi - lo))  # room for the legend above the data
        ax.legend(loc="upper right", fontsize=7, ncol=min(3, len(runs)))
    axes[-1].set_xlabel("t [s]" if all(r.t0 == 0 for r in runs) else "t [s] from the first state")
    fig.align_ylabels(axes)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def fig_compare_tracking_error(runs: Sequence[Run], labels: Sequence[str], joints: Sequence[str]) -> Figure | None:
    """``compare_tracking_error``: q - q_d (mrad) per joint, the run's RMS in its label."""
    def series(run):
        te = tracking_error(run, joints)
        if te is None:
            return None
        t, err = te
        return t, 1e3 * err, [f" (rms {1e3 * _rms(err[:, i]):.2f} mrad)" for i in range(len(joints))]

    return _overlay(runs, labels, joints, "Link position error q - q_d", "mrad", series)


def fig_compare_torques(runs: Sequence[Run], labels: Sequence[str], joints: Sequence[str]) -> Figure | None:
    """``compare_torques``: the motor torque command (Nm, ``torque_command_stamped``) per joint."""
    def series(run):
        cmd = run.joint_states(T.TORQUE_COMMAND_STAMPED)
        if cmd is None:
            return None
        tau = cmd.effort[:, cmd.columns(joints)]
        return cmd.stamp, tau, [f" (max |tau| {np.nanmax(np.abs(tau[:, i])):.1f} Nm)" for i in range(len(joints))]

    return _overlay(runs, labels, joints, "Motor torque command", "Nm", series)


def fig_compare_gains(runs: Sequence[Run], labels: Sequence[str], joints: Sequence[str]) -> Figure | None:
    """``compare_gains``: K_PJ (Nm/rad) in use per joint (``~/gains`` ``<joint>/K_PJ``)."""
    def series(run):
        g = run.joint_states(T.SIG_GAINS)
        if g is None or not all(f"{j}/K_PJ" in g.names for j in joints):
            return None
        return g.stamp, np.column_stack([g.value(f"{j}/K_PJ") for j in joints]), [""] * len(joints)

    return _overlay(runs, labels, joints, "Joint stiffness K_PJ in use", "Nm/rad", series)


COMPARE_FIGURES: dict[str, Callable[[Sequence[Run], Sequence[str], Sequence[str]], Figure | None]] = {
    "compare_tracking_error": fig_compare_tracking_error,
    "compare_torques": fig_compare_torques,
    "compare_gains": fig_compare_gains,
}


def plot_compare(runs: Sequence[Path | str | Run], out: Path | str, *, labels: Sequence[str] | None = None,
                 joints: Sequence[str] | None = None, names: Sequence[str] | None = None, fmt: str = "png",
                 topics: Mapping[str, str] | None = None) -> dict[str, Path | None]:
    """Draw the comparison figures of ``runs`` into ``out`` (created).

    Args:
        runs: two or more runs (paths as :func:`open_run` takes them, or Run objects).
        out: directory for ``<name>.<fmt>``.
        labels: legend label per run (default :func:`run_labels`).
        joints: joints to draw (default every joint the runs share; :func:`common_joints`).
        names: figures to draw (keys of ``COMPARE_FIGURES``; default all).
        fmt: ``png``, ``pdf`` or ``svg``.
        topics: topic map for the runs given as paths (``bags.run.parse_topic_map``).

    Returns:
        figure name -> file path, or None when no run has the figure's topics.

    Raises:
        ValueError: fewer than two runs, an unknown figure, format or joint, no bag at a path.
    """
    check_format(fmt)
    if len(runs) < 2:
        raise ValueError(f"--compare needs two runs or more, got {len(runs)}")
    names = list(COMPARE_FIGURES) if names is None else list(names)
    unknown = [x for x in names if x not in COMPARE_FIGURES]
    if unknown:
        raise ValueError(f"unknown figures {unknown}; known: {list(COMPARE_FIGURES)}")
    loaded = [r if isinstance(r, Run) else open_run(r, topics) for r in runs]
    labels = run_labels(loaded, labels)
    joints = common_joints(loaded, joints)
    if not joints:
        raise ValueError("the runs have no joint in common")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return save_figures({name: (lambda f=COMPARE_FIGURES[name]: f(loaded, labels, joints)) for name in names},
                        out, fmt)
