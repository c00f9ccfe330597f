"""The figures of a run, in the manner of the paper's section VI plots.

One PNG per figure, each a column of per-joint (or per-signal) panels over sim time:

* ``tracking.png``: q (measured, ``joint_states``) vs q_d (``~/q_d``), and q - q_d (mrad);
* ``gains.png``: K_PJ and K_PM in use (``~/gains``), trigger joints highlighted;
* ``tau_pss.png``: tau_PSS (eq. 16) with its per-joint bounds +-p_d (``~/tau_pss``);
* ``energy.png``: the energy tank E_psi, V (eq. 13) and the ledger V + E_psi, the shaping powers;
* ``contact.png``: |F| of the sensed wrench and its mean over the trigger's window (60 samples
  in config/umvic.yaml) with the trigger's force and restore thresholds, the simulator's true
  contact force (``sim/truth``), the intervals where the trigger is active shaded (also in the
  other figures);
* ``torques.png``: motor torque commands (and their 20 ms moving mean: tau_PSS chatters at the
  control rate) with the limits +-tau_max, the applied torque and the law's unclamped output.

A figure whose topics the bag does not have is skipped (and named in the result).
"""

from __future__ import annotations


from pathlib import Path
from typing import TYPE_CHECKING, Callable, Mapping

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from umvic_ros.bags.run import Run  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.figure import Figure

STYLE = {
    "figure.dpi": 110,
    "savefig.dpi": 110,
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.2,
}
C_MEAS, C_DES, C_LIM, C_AUX = "#1f4e9c", "#d1495b", "#555555", "#edae49"


def _short(joint: str) -> str:
    return joint.split("_", 1)[1] if "_" in joint else joint


def _panels(n: int, title: str, width: float = 8.0, row_h: float = 1.35) -> tuple[Figure, list]:
    fig, axes = plt.subplots(n, 1, sharex=True, figsize=(width, 0.9 + row_h * n), squeeze=False)
    fig.suptitle(title, fontsize=10)
    return fig, list(axes[:, 0])


def _finish(fig: Figure, axes: list, xlabel: str = "t [s]") -> Figure:
    axes[-1].set_xlabel(xlabel)
    fig.align_ylabels(axes)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def _contact_spans(run: Run) -> list[tuple[float, float]]:
    contact = run.joint_states(T.SIG_CONTACT)
    if contact is None or "active" not in contact.names:
        return []
    active = contact.value("active") > 0.5
    t = contact.stamp
    spans = []
    start = None
    for tk, a in zip(t, active):
        if a and start is None:
            start = tk
        elif not a and start is not None:
            spans.append((start, tk))
            start = None
    if start is not None:
        spans.append((start, t[-1]))
    return spans


def _shade(ax, spans: list[tuple[float, float]], label: bool = False) -> None:
    for i, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color=C_AUX, alpha=0.18, lw=0, label="trigger active" if label and i == 0 else None)


def fig_tracking(run: Run) -> Figure | None:
    """``tracking.png``: per joint of ``run.joints``, q (``joint_states``) and q_d (``~/q_d``)
    in rad over the stamps (s), and q - q_d in mrad at matched stamps with its RMS; None
    without either topic."""
    js, q_d = run.joint_states(T.JOINT_STATES), run.joint_states(T.SIG_Q_D)
    if js is None or q_d is None:
        return None
    from umvic_ros.bags.run import match_stamps

    joints = run.joints
    spans = _contact_spans(run)
    fig, axes = plt.subplots(len(joints), 2, sharex=True, figsize=(10.0, 0.9 + 1.3 * len(joints)),
                             squeeze=False, gridspec_kw={"width_ratios": [3, 2]})
    fig.suptitle(f"Joint tracking: q (measured) vs q_d  [{_run_label(run)}]", fontsize=10)
    ia, ib = match_stamps(q_d.stamp, js.stamp)
    for i, j in enumerate(joints):
        ax, ae = axes[i]
        cj, cd = js.index(j), q_d.index(j)
        ax.plot(js.stamp, js.position[:, cj], color=C_MEAS, label="q")
        ax.plot(q_d.stamp, q_d.position[:, cd], "--", color=C_DES, label="q_d")
        ax.set_ylabel(f"{_short(j)} [rad]")
        err = 1e3 * (js.position[ib, cj] - q_d.position[ia, cd])
        ae.plot(q_d.stamp[ia], err, color=C_MEAS)
        ae.set_ylabel("q - q_d [mrad]")
        if len(err):
            rms = float(np.sqrt(np.mean(err**2)))
            ae.text(0.99, 0.95, f"rms {rms:.2f} mrad", transform=ae.transAxes, ha="right", va="top", fontsize=7,
                    bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1.5})
        _shade(ax, spans, label=i == 0)
        _shade(ae, spans)
    axes[0][0].legend(loc="upper right", ncol=3)
    axes[-1][1].set_xlabel("t [s]")
    return _finish(fig, list(axes[:, 0]))


def fig_gains(run: Run) -> Figure | None:
    """``gains.png``: K_PJ and K_PM (Nm/rad) in use per joint (``~/gains`` values
    ``<joint>/<gain>``), the trigger joints of the run's metadata bold; None without
    ``~/gains``."""
    gains = run.joint_states(T.SIG_GAINS)
    if gains is None:
        return None
    joints = run.joints
    trig = set(run.meta.get("trigger_joints") or [])
    fig, axes = _panels(2, f"Gains in use (trigger joints bold)  [{_run_label(run)}]", row_h=2.0)
    spans = _contact_spans(run)
    cmap = plt.get_cmap("tab10")
    for ax, gain in zip(axes, ("K_PJ", "K_PM")):
        for i, j in enumerate(joints):
            name = f"{j}/{gain}"
            if name not in gains.names:
                continue
            bold = j in trig
            ax.plot(gains.stamp, gains.value(name), color=cmap(i % 10), lw=2.0 if bold else 0.9,
                    alpha=1.0 if bold else 0.7, label=_short(j))
        ax.set_ylabel(f"{gain} [Nm/rad]")
        _shade(ax, spans)
    for ax in axes:  # room for the legend above the data
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.25 * (hi - lo))
    axes[0].legend(loc="upper right", ncol=len(joints), fontsize=7)
    return _finish(fig, axes)


def fig_tau_pss(run: Run) -> Figure | None:
    """``tau_pss.png``: per joint tau_PSS (eq. 16, ``~/tau_pss`` effort, Nm) with its bounds
    +-p_d (``~/tau_pss`` position); None without ``~/tau_pss``."""
    pss = run.joint_states(T.SIG_TAU_PSS)
    if pss is None:
        return None
    joints = run.joints
    fig, axes = _panels(len(joints), f"Power-shaping torque tau_PSS (eq. 16) with bounds +-p_d  [{_run_label(run)}]")
    spans = _contact_spans(run)
    for ax, j in zip(axes, joints):
        c = pss.index(j)
        ax.plot(pss.stamp, pss.effort[:, c], color=C_MEAS, label="tau_PSS")
        ax.plot(pss.stamp, pss.position[:, c], color=C_LIM, ls=":", label="+-p_d")
        ax.plot(pss.stamp, -pss.position[:, c], color=C_LIM, ls=":")
        ax.set_ylabel(f"{_short(j)} [Nm]")
        _shade(ax, spans)
    axes[0].legend(loc="upper right", ncol=2)
    return _finish(fig, axes)


def fig_energy(run: Run) -> Figure | None:
    """``energy.png`` from ``~/energy`` (the paper's Fig. 15 analogue): the tank E_psi (J) with its
    floor steps (cumulative, right axis, when there are any) and the zero line; V (eq. 13) and the
    ledger V + E_psi (J: non-increasing but for the port work); the powers p_sse, p_sl and the
    tank's dissipation credit psi_c (W) with the delivered fraction of p_sse. None without
    ``~/energy``."""
    energy = run.joint_states(T.SIG_ENERGY)
    if energy is None:
        return None
    names = energy.names
    fig, axes = _panels(3, f"Energy tank and shaping power  [{_run_label(run)}]", row_h=1.8)
    t = energy.stamp
    spans = _contact_spans(run)
    ax = axes[0]
    ax.plot(t, energy.value("E_psi"), color=C_MEAS, label="E_psi")
    ax.axhline(0.0, color=C_LIM, lw=0.6, ls=":")
    ax.set_ylabel("E_psi [J]")
    floor = energy.value("floor_steps") if "floor_steps" in names else np.zeros(len(t))
    if np.nanmax(floor, initial=0) > 0:  # cumulative count of floor steps, right axis
        ac = ax.twinx()
        ac.plot(t, floor, color=C_DES, lw=0.9, ls="--", label="floor steps (count, right)")
        ac.set_ylabel("steps [-]", color=C_DES)
        ac.tick_params(axis="y", colors=C_DES)
        ac.grid(False)
        ac.spines["right"].set_visible(True)
        lines = ax.get_lines() + ac.get_lines()
        ax.legend(lines, [x.get_label() for x in lines], loc="upper left")
    else:
        ax.legend(loc="upper left")
    axes[1].plot(t, energy.value("V"), color=C_MEAS, label="V (eq. 13)")
    if "V_plus_E_psi" in names:
        axes[1].plot(t, energy.value("V_plus_E_psi"), color=C_DES, lw=1.0, label="V + E_psi")
    axes[1].set_ylabel("energy [J]")
    axes[1].legend(loc="upper left", ncol=2)
    for name, color, lw, alpha in (("p_sl", C_AUX, 2.0, 0.6), ("p_sse", C_DES, 1.0, 0.9), ("psi_c", C_MEAS, 0.6, 1.0)):
        if name in names:
            axes[2].plot(t, energy.value(name), color=color, label=name, lw=lw, alpha=alpha)
    axes[2].set_ylabel("power [W]")
    frac = energy.value("pss_delivered_frac")
    last = frac[np.isfinite(frac)]
    if len(last):
        axes[2].text(0.01, 0.9, f"p_sse delivered: {100 * last[-1]:.1f} %", transform=axes[2].transAxes,
                     va="top", fontsize=7)
    axes[2].legend(loc="upper right", ncol=3)
    for a in axes:
        _shade(a, spans)
    return _finish(fig, axes)


def fig_contact(run: Run) -> Figure | None:
    """``contact.png``: |F| of the sensed wrench (N), the trigger's window-averaged |F| with
    its force and restore thresholds and window length (``~/contact``), the simulator's true
    contact force (``sim/truth``), trigger-active intervals shaded; None without both
    ``~/contact`` and ``wrench``."""
    contact, wrench = run.joint_states(T.SIG_CONTACT), run.wrenches()
    if contact is None and wrench is None:
        return None
    fig, axes = _panels(1, f"Contact force and trigger threshold  [{_run_label(run)}]", row_h=3.0)
    ax = axes[0]
    if wrench is not None:
        ax.plot(wrench.stamp, np.linalg.norm(wrench.force, axis=1), color=C_LIM, lw=0.6, alpha=0.6,
                label="|F| sensed")
    truth = run.arrays(T.SIM_TRUTH)
    if truth is not None:  # the simulator's true contact force (evaluation only)
        from umvic_ros.sim.truth import truth_offsets

        off = truth_offsets()
        if truth.data.shape[1] >= off["contact_force_norm"].stop:
            ax.plot(truth.data[:, off["time"]].ravel(), truth.data[:, off["contact_force_norm"]].ravel(),
                    color="#2a9d3f", lw=1.0, label="true contact |F| (sim)")
    if contact is not None:
        t = contact.stamp
        ax.plot(t, contact.value("force_norm"), color=C_MEAS, label="|mean F| over window")
        ax.plot(t, contact.value("force_threshold"), "--", color=C_DES, label="force_threshold")
        if "restore_threshold" in contact.names:
            ax.plot(t, contact.value("restore_threshold"), ":", color=C_DES, label="restore threshold")
        win = contact.value("window_s")
        if np.isfinite(win).any():
            ax.text(0.01, 0.95, f"window {int(contact.value('window_samples')[-1])} samples "
                    f"= {1e3 * np.nanmedian(win):.1f} ms", transform=ax.transAxes, va="top", fontsize=7)
    _shade(ax, _contact_spans(run), label=True)
    ax.set_ylabel("force [N]")
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + 0.35 * (hi - lo))  # room for the legend above the data
    ax.legend(loc="upper right", ncol=3)
    return _finish(fig, axes)


def fig_torques(run: Run) -> Figure | None:
    """``torques.png``: per joint the motor torque command (Nm; ``torque_command_stamped``,
    else ``torque_command`` over log time) and its ``MEAN_WINDOW_S`` moving mean, the limits
    +-tau_max, the applied torque (``motor_states`` effort) and, where ``~/tau`` was recorded,
    the law's unclamped output; None without either command topic."""
    stamped = run.joint_states(T.TORQUE_COMMAND_STAMPED)
    cmd = run.arrays(T.TORQUE_COMMAND)
    if stamped is None and cmd is None:
        return None
    from umvic_ros.bags.run import law_torque

    joints = run.joints
    tau_max = run.tau_max
    applied = run.joint_states(T.MOTOR_STATES)
    law, clamped, law_t, source = law_torque(run)
    if clamped is None:  # no unclamped law output recorded: only the command is drawn
        law_t = None
    fig, axes = _panels(len(joints), f"Motor torques with limits +-tau_max  [{_run_label(run)}]")
    spans = _contact_spans(run)
    for i, (ax, j) in enumerate(zip(axes, joints)):
        if applied is not None:
            ax.plot(applied.stamp, applied.effort[:, applied.index(j)], color=C_DES, lw=0.5, alpha=0.5,
                    label="applied (sim)")
        if law_t is not None:
            ax.plot(law_t, law[:, i], color=C_AUX, lw=0.8, label="law output (unclamped)")  # type: ignore[index]
        if stamped is not None:
            t_cmd, cmd_i = stamped.stamp, stamped.effort[:, stamped.index(j)]
        else:
            t_cmd, cmd_i = cmd.log_time - cmd.log_time[0], cmd.data[:, i]  # type: ignore[union-attr]
        ax.plot(t_cmd, cmd_i, color=C_MEAS, lw=0.5, alpha=0.6, label="command")
        mean = _moving_mean(t_cmd, cmd_i, MEAN_WINDOW_S)
        if mean is not None:
            ax.plot(t_cmd, mean, color="#0b1f4d", lw=1.3, label=f"command, {1e3 * MEAN_WINDOW_S:.0f} ms mean")
        ax.axhline(tau_max[i], color=C_LIM, ls=":", lw=1.0, label="+-tau_max")
        ax.axhline(-tau_max[i], color=C_LIM, ls=":", lw=1.0)
        ax.set_ylabel(f"{_short(j)} [Nm]")
        lim = max(tau_max[i] * 1.15, 1e-3)
        if law_t is not None:
            peak = float(np.nanmax(np.abs(law[:, i]))) if len(law) else 0.0  # type: ignore[index]
            lim = max(lim, min(peak * 1.05, 3 * tau_max[i]))
        ax.set_ylim(-lim, lim)
        _shade(ax, spans)
    axes[0].legend(loc="upper right", ncol=5, fontsize=7)
    return _finish(fig, axes)


#: window of the moving mean drawn over chattering torques (s)
MEAN_WINDOW_S = 0.02


def _moving_mean(t: np.ndarray, x: np.ndarray, window: float) -> np.ndarray | None:
    """Centred moving mean over ``window`` seconds (uniform samples assumed); None if too short."""
    if len(t) < 3:
        return None
    dt = float(np.median(np.diff(t)))
    k = int(round(window / dt)) if dt > 0 else 0
    if k < 3 or k >= len(x):
        return None
    kernel = np.ones(k)
    # normalised by the samples inside the window, so that the ends are not pulled to zero
    return np.convolve(x, kernel, mode="same") / np.convolve(np.ones_like(x), kernel, mode="same")


def _run_label(run: Run) -> str:
    m = run.meta
    parts = [str(m[k]) for k in ("experiment", "controller", "mode") if m.get(k)]
    return ", ".join(parts) or run.path.name


FIGURES: dict[str, Callable[[Run], Figure | None]] = {
    "tracking": fig_tracking,
    "gains": fig_gains,
    "tau_pss": fig_tau_pss,
    "energy": fig_energy,
    "contact": fig_contact,
    "torques": fig_torques,
}


#: the file formats of the figures (matplotlib's savefig, by the file suffix)
FORMATS = ("png", "pdf", "svg")


def check_format(fmt: str) -> str:
    """``fmt`` if it is one of ``FORMATS``.

    Raises:
        ValueError: another format (the message lists them).
    """
    if fmt not in FORMATS:
        raise ValueError(f"figure format {fmt!r}: must be one of {FORMATS}")
    return fmt


def plot_run(bag: Path | str | Run, out: Path | str, names: list[str] | None = None,
             fmt: str = "png") -> dict[str, Path | None]:
    """Draw the figures of the run in ``bag`` into ``out`` (created).

    Args:
        bag: a bag directory, or a :class:`~umvic_ros.bags.run.Run` (e.g. the harness's
            in-memory run, or one read with a topic map).
        out: directory for ``<name>.<fmt>``.
        names: figures to draw (keys of :data:`FIGURES`; default all).
        fmt: file format, one of ``FORMATS``.

    Returns:
        figure name -> file path, or None when the bag lacks the figure's topics.

    Raises:
        ValueError: An unknown figure name or format, or ``bag`` is not a rosbag2 bag (BagError).

    """
    check_format(fmt)
    run = bag if isinstance(bag, Run) else Run(bag)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(FIGURES) if names is None else names
    unknown = [x for x in names if x not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figures {unknown}; known: {list(FIGURES)}")
    return save_figures({name: (lambda f=FIGURES[name]: f(run)) for name in names}, out, fmt)


def save_figures(drawers: Mapping[str, Callable[[], Figure | None]], out: Path, fmt: str) -> dict[str, Path | None]:
    """Draw each figure in the package style (``STYLE``) and save it as ``out/<name>.<fmt>``.

    Args:
        drawers: figure name -> function drawing it (None: nothing to draw, skipped).
        out: an existing directory.
        fmt: one of ``FORMATS`` (the file suffix chooses matplotlib's writer).

    Returns:
        figure name -> file path, or None when its drawer returned None.
    """
    result: dict[str, Path | None] = {}
    with plt.rc_context(STYLE):
        for name, draw in drawers.items():
            fig = draw()
            if fig is None:
                result[name] = None
                continue
            path = out / f"{name}.{fmt}"
            fig.savefig(path)
            plt.close(fig)
            result[name] = path
    return result


