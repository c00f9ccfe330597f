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

* ``store_empty_steps``, ``pss_power_delivered_frac``: last values of ``~/energy``
  (``store_empty_steps``; ``pss_delivered_frac`` = fraction of the requested shaping power p_sse that
  tau_PSS delivered over the run).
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


def _last(series: JointStateSeries | None, name: str) -> float | None:
    if series is None or name not in series.names:
        return None
    col = series.value(name)
    col = col[np.isfinite(col)]
    return float(col[-1]) if len(col) else None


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

    energy = run.joint_states(T.SIG_ENERGY)
    contact = run.joint_states(T.SIG_CONTACT)
    clamps = _last(energy, 'store_empty_steps')
    events = _last(contact, 'events')

    published = dict(messages_published or {})
    recorded = {name: run.counts.get(name, 0) for name in sorted(set(run.counts) | set(published))}
    decimated = {k: int(v) for k, v in (messages_decimated or {}).items() if v}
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
            }
            for i, j in enumerate(joints)
        },
        'torque_cmd_source': tau_source,
        'signal_samples': 0 if tau is None else len(tau),
        'store_empty_steps': int(clamps) if clamps is not None else None,
        'pss_power_delivered_frac': _last(energy, 'pss_delivered_frac'),
        'trigger_events': int(events) if events is not None else None,
        'messages_published': {k: published.get(k) for k in recorded},
        'messages_recorded': recorded,
        'messages_lost': lost,
        'messages_decimated': decimated,
    }
    out.update(extra or {})
    return out
