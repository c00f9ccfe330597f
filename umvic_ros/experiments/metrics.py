"""metrics.json of a run, computed from its bag (or the harness's in-memory run).

Keys (per joint objects are keyed by joint name, in the controller's ``joints`` order):

* ``experiment``, ``world``, ``world_hash``, ``controller``, ``mode``, ``duration_s`` (sim time
  covered by the recorded joint states).
* ``joints``: per joint

  - ``rms_error_rad``: RMS of q - q_d over the control steps, q from ``joint_states`` matched
    by stamp to ``~/q_d`` (which is stamped with the state the step used);
  - ``max_abs_torque_Nm``: max |applied motor torque| (``motor_states`` effort: after the
    controller's clamp and the simulator's);
  - ``max_abs_torque_cmd_Nm``: max |the law's output before any clamp| (``~/tau`` effort; see
    ``torque_cmd_source``);
  - ``saturation_samples``: recorded ``~/tau`` samples where the clamp to the torque limit
    acted (``~/tau`` velocity flag; the signals may be decimated, ``signal_samples`` says how
    many samples there are);
  - ``tau_max_Nm``: the torque limit (bag metadata ``tau_max``, else config/sea_arm.yaml).

  - ``torque_chatter_Nm``: RMS of the command sent (``torque_command_stamped``: after the clamp
    and the rate limit) minus its own CENTRED moving mean over ``CHATTER_WINDOW_S`` (20 ms;
    41 samples at 2 kHz; centred so that a ramp does not leak in as lag), leaving out the samples
    within half a window of the run's ends or of an abrupt gain decrease;
  - ``max_command_step_Nm``: the largest |tau_k - tau_k-1| of that command, leaving out the
    ``DROP_STEPS`` steps at each abrupt gain decrease (reported apart, ``command_smoothness``).

* ``command_smoothness`` (``{"unavailable": reason}`` when the recording profile decimated the
  stamped command, and the per-joint figures None): ``window_s``, ``source``, ``gain_drop``: {``samples`` (abrupt gain
  decreases seen in ``~/gains``: any gain lower than at the previous sample; increases only
  ramp), ``max_command_step_Nm`` per joint at those steps (None without one)}. Top level:
  ``torque_chatter_max_Nm``, ``max_command_step_Nm`` (max over the joints).
* ``energy`` (from ``~/energy``; None unless the law ran the energy tank, ``tank_on``):
  ``E_psi0_J`` (the budget, run metadata), ``floor_steps``, ``floor_unmet_steps``, ``store_empty_steps`` (counts at the end),
  ``E_psi_min_J`` (minimum of E_psi over the run), ``E_psi_end_J``, ``V_max_J`` (max of V, eq. 13),
  ``tank_inflow_J`` (dissipation credit + shaping energy into the tank + released by abrupt gain
  decreases), ``tank_outflow_J`` (shaping energy the tank paid), ``E_in_diss_J``,
  ``E_in_shaping_J``, ``E_released_J``, ``E_spilled_J``, ``pss_delivered_frac`` (fraction of the
  requested shaping power |p_sse| that tau_PSS delivered over the run), ``gamma_min`` (the floor's
  smallest link-term scale; 1: it never acted).
* ``trigger_events``: last ``events`` of ``~/contact``.
* ``messages_published`` / ``messages_recorded`` / ``messages_lost`` per topic (resolved name):
  published counts come from the publishers (the runner collects them), recorded counts from
  the bag; lost = published - recorded - decimated (``messages_decimated``: left out by a
  recording profile, bags/recording.py). Nothing is hidden: a topic the publishers did not
  report has ``messages_published`` null.

"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from umvic_ros.bags.run import law_torque, match_stamps
from umvic_ros.runtime import topics as T

if TYPE_CHECKING:
    from collections.abc import Mapping

    from umvic_ros.bags.reader import JointStateSeries
    from umvic_ros.bags.run import Run

def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _max_of(per_joint: Mapping[str, float | None] | None) -> float | None:
    vals = [v for v in (per_joint or {}).values() if v is not None]
    return max(vals) if vals else None


def _last(series: JointStateSeries | None, name: str) -> float | None:
    if series is None or name not in series.names:
        return None
    col = series.value(name)
    col = col[np.isfinite(col)]
    return float(col[-1]) if len(col) else None


#: moving-mean window of ``torque_chatter_Nm`` (s) and the command steps at each abrupt gain
#: decrease reported apart from ``max_command_step_Nm``
CHATTER_WINDOW_S = 0.02
DROP_STEPS = 2


def _gain_drop_steps(run: Run, stamps: np.ndarray) -> np.ndarray:
    """Bool per command sample: some gain of ``~/gains`` decreased at it (abrupt by construction:
    the schedule only ramps increases). With decimated signals the whole span between the two
    gains samples is marked."""
    out = np.zeros(len(stamps), bool)
    g = run.joint_states(T.SIG_GAINS)
    if g is None or len(g) < 2:
        return out
    K = g.position
    dec = np.flatnonzero(np.any(np.diff(K, axis=0) < -1e-9 * (1.0 + np.abs(K[1:])), axis=1))
    for i in dec:
        out |= (stamps > g.stamp[i] + 1e-9) & (stamps <= g.stamp[i + 1] + 1e-9)
    return out


def command_smoothness(run: Run, window_s: float = CHATTER_WINDOW_S) -> dict | None:
    """Chatter and steps of the command sent (module docstring), in its samples' order; the window
    in samples from the median interval between distinct stamps. None with fewer than 3 commands
    or a single stamp."""
    cmd = run.joint_states(T.TORQUE_COMMAND_STAMPED)
    if cmd is None or len(cmd) < 3:
        return None
    joints = run.joints
    order = np.argsort(cmd.stamp, kind="stable")
    tau, t = cmd.effort[order][:, cmd.columns(joints)], cmd.stamp[order]
    N = len(t)
    gaps = np.diff(t)
    gaps = gaps[gaps > 0.0]  # several commands may carry one state's stamp (realtime, timer mode)
    if not len(gaps):
        return None
    period = float(np.median(gaps))
    h = max(1, int(round(0.5 * window_s / period)))  # 2 h + 1 samples
    c = np.vstack([np.zeros((1, tau.shape[1])), np.cumsum(tau, axis=0)])
    mean = np.full_like(tau, np.nan)
    if N > 2 * h:
        mean[h:N - h] = (c[2 * h + 1:] - c[:N - 2 * h]) / (2 * h + 1)
    drop = _gain_drop_steps(run, t)
    near = np.zeros(N, bool)
    at_drop = np.zeros(N - 1, bool)  # at_drop[k - 1]: the step into sample k
    for k in np.flatnonzero(drop):
        near[max(0, k - h):k + h + 1] = True
        at_drop[max(0, k - 1):k - 1 + DROP_STEPS] = True
    ok = np.isfinite(mean[:, 0]) & ~near
    chatter = np.sqrt(np.mean((tau - mean)[ok] ** 2, axis=0)) if ok.any() else np.full(len(joints), np.nan)
    step = np.abs(np.diff(tau, axis=0))
    free = step[~at_drop]
    mstep = free.max(axis=0) if len(free) else np.full(len(joints), np.nan)
    dstep = step[at_drop].max(axis=0) if at_drop.any() else None
    return {
        "window_s": (2 * h + 1) * period, "source": run.topic(T.TORQUE_COMMAND_STAMPED),
        "torque_chatter_Nm": {j: _finite_or_none(chatter[i]) for i, j in enumerate(joints)},
        "max_command_step_Nm": {j: _finite_or_none(mstep[i]) for i, j in enumerate(joints)},
        "gain_drop": {"samples": int(drop.sum()),
                      "max_command_step_Nm": None if dstep is None else {j: float(dstep[i]) for i, j in enumerate(joints)}},
    }


def energy_metrics(run: Run) -> dict | None:
    """The tank's figures from ``~/energy`` (module docstring); None without the tank."""
    e = run.joint_states(T.SIG_ENERGY)
    if e is None or len(e) == 0 or "tank_on" not in e.names or not np.nanmax(e.value("tank_on")) > 0.5:
        return None

    def col_ext(name, fn):
        v = e.value(name)
        v = v[np.isfinite(v)]
        return float(fn(v)) if len(v) else None

    last = {k: _last(e, k) for k in ("floor_steps", "floor_unmet_steps", "store_empty_steps", "E_psi", "E_in_diss",
                                      "E_in_shaping", "E_out_shaping", "E_released", "E_spilled",
                                      "pss_delivered_frac")}
    ins = [last[k] for k in ("E_in_diss", "E_in_shaping", "E_released")]
    # E_psi_min is the law's own running minimum (every step, also when the signals are decimated)
    return {
        "E_psi0_J": run.meta.get("E_psi0"),
        "floor_steps": int(last["floor_steps"] or 0), "floor_unmet_steps": int(last["floor_unmet_steps"] or 0),
        "store_empty_steps": int(last["store_empty_steps"] or 0),
        "E_psi_min_J": col_ext("E_psi_min", np.min), "E_psi_end_J": last["E_psi"], "V_max_J": col_ext("V", np.max),
        "tank_inflow_J": None if None in ins else float(sum(ins)), "tank_outflow_J": last["E_out_shaping"],
        "E_in_diss_J": ins[0], "E_in_shaping_J": ins[1], "E_released_J": ins[2], "E_spilled_J": last["E_spilled"],
        "pss_delivered_frac": last["pss_delivered_frac"], "gamma_min": col_ext("gamma", np.min),
    }


def compute_metrics(
    run: Run,
    *,
    messages_published: Mapping[str, int | None] | None = None,
    messages_decimated: Mapping[str, int] | None = None,
    extra: Mapping[str, object] | None = None,
) -> dict[str, object]:
    """Compute the metrics of one run.

    Args:
        run: The run's bag.
        messages_published: Per resolved topic name, messages the publishers sent.
        messages_decimated: Per resolved topic name, messages the recorder left out on purpose
            (its recording profile's decimation).
        extra: Keys added to (or overriding) the result, e.g. the runner's wall time.

    Returns:
        The metrics mapping (JSON-serializable; NaN becomes None).

    """
    joints = run.joints
    n = len(joints)
    meta = run.meta
    js = run.joint_states(T.JOINT_STATES)
    q_d = run.joint_states(T.SIG_Q_D)
    ms = run.joint_states(T.MOTOR_STATES)

    rms = np.full(n, np.nan)
    if js is not None and q_d is not None:
        ia, ib = match_stamps(q_d.stamp, js.stamp)
        if len(ia):
            err = js.position[ib][:, js.columns(joints)] - q_d.position[ia][:, q_d.columns(joints)]
            rms = np.sqrt(np.nanmean(err**2, axis=0))
    applied = np.full(n, np.nan)
    if ms is not None:
        applied = np.nanmax(np.abs(ms.effort[:, ms.columns(joints)]), axis=0)
    tau, clamped, _, tau_source = law_torque(run)
    tau_max = run.tau_max
    cmd_max = np.full(n, np.nan)
    saturated = np.zeros(n, dtype=int)
    if tau is not None and len(tau):
        cmd_max = np.nanmax(np.abs(tau), axis=0)
        if clamped is not None:
            saturated = clamped.sum(axis=0)
        else:  # only the clamped command is known: count the samples at the limit
            saturated = (np.abs(tau) >= tau_max * (1 - 1e-9)).sum(axis=0)

    duration = None
    if js is not None and len(js):
        duration = float(js.stamp.max() - js.stamp.min())

    contact = run.joint_states(T.SIG_CONTACT)
    events = _last(contact, 'events')

    published = dict(messages_published or {})
    recorded = {name: run.counts.get(name, 0) for name in sorted(set(run.counts) | set(published))}
    decimated = {k: int(v) for k, v in (messages_decimated or {}).items() if v}
    stamped = run.topic(T.TORQUE_COMMAND_STAMPED)
    # a decimated command's sample-to-sample steps are not the command's: not measured
    smooth = None if decimated.get(stamped) else command_smoothness(run)
    lost = {
        name: (published[name] - recorded[name] - decimated.get(name, 0)) if published.get(name) is not None else None
        for name in recorded
    }
    out: dict[str, object] = {
        'experiment': meta.get('experiment'),
        'world': meta.get('world'),
        'world_hash': meta.get('world_hash'),
        'controller': meta.get('controller'),
        'mode': meta.get('mode'),
        'duration_s': duration,
        'joints': {
            j: {
                'rms_error_rad': _finite_or_none(rms[i]),
                'max_abs_torque_Nm': _finite_or_none(applied[i]),
                'max_abs_torque_cmd_Nm': _finite_or_none(cmd_max[i]),
                'saturation_samples': int(saturated[i]),
                'tau_max_Nm': float(tau_max[i]),
                'torque_chatter_Nm': smooth['torque_chatter_Nm'][j] if smooth else None,
                'max_command_step_Nm': smooth['max_command_step_Nm'][j] if smooth else None,
            }
            for i, j in enumerate(joints)
        },
        'torque_cmd_source': tau_source,
        'signal_samples': 0 if tau is None else len(tau),
        'energy': energy_metrics(run),
        'command_smoothness': smooth if not decimated.get(stamped) else {
            'unavailable': f'{stamped} decimated by the recording profile (bags/recording.py)'},
        'torque_chatter_max_Nm': _max_of(smooth and smooth['torque_chatter_Nm']),
        'max_command_step_Nm': _max_of(smooth and smooth['max_command_step_Nm']),
        'trigger_events': int(events) if events is not None else None,
        'messages_published': {k: published.get(k) for k in recorded},
        'messages_recorded': recorded,
        'messages_lost': lost,
        'messages_decimated': decimated,
    }
    out.update(extra or {})
    return out
