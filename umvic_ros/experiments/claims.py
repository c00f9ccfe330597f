"""The paper's section VI claims, evaluated from metrics.

Two parts, both computed from what a run recorded (a bag, or the harness's in-memory twin),
never from a controller's internals:

1. The metric set ``task`` (``metrics: [task]`` in an experiment file; registered with
   ``experiments.metric_sets.EXTRA_METRICS``, so ``umvic_experiment`` and the in-process harness
   compute it with this one function). Keys:

   * ``passed_bar``, ``button_pressed``: the world's latched events (MuJoCo state, ``sim/events``);
     None where the world has no bar / button.
   * ``first_contact_time_s``: the simulator's first true contact (None: none).
   * ``peak_contact_force_N``: max true contact-force norm (``sim/truth``'s running peak).
   * ``contact_intervals_s``: [start, end] of true contact, from ``sim/events`` (gaps shorter
     than ``MERGE_GAP_S`` merged).
   * ``joints``: ``compute_metrics``' per-joint keys plus ``rms_error_free_rad`` /
     ``rms_error_contact_rad``: RMS of q - q_d (matched by stamp, as ``rms_error_rad``) outside /
     inside those intervals (None without samples).
   * ``recovery_time_s``: the longest, over contact episodes, time from the end of the contact
     until every joint's |q - q_d| is back within tolerance and stays there ``RECOVERY_HOLD_S``
     (or until the next contact / the end of the run if that comes first and is at least
     ``RECOVERY_HOLD_S`` away); tolerance per joint = max(``RECOVERY_TOL_FACTOR`` x its RMS error
     before the first contact (after ``SETTLE_S``), ``RECOVERY_TOL_MIN_RAD``). None: no contact,
     or some episode never recovered (``recovered``: false, ``recovery_times_s`` per episode).
     Episodes ending less than ``CENSOR_S`` before the end of the run that have not recovered
     are not judged (``recovery_censored``: their indices).
   * ``release``: per contact episode, the deflection at release e_r = mean of q - q_d over the
     last ``RELEASE_AVG_S`` of the contact (rad per joint, and its norm) and the overshoot after
     release, max over the ``OVERSHOOT_WINDOW_S`` after the end of the contact (or until the next
     contact) of max(0, -e(t) . e_r) / |e_r|^2: how far the arm swings through the reference to
     the other side, along the direction the push had moved it, as a fraction of that
     deflection; per joint the largest excursion to the other side of its own deflection (rad,
     for the record: a joint the push barely moved can swing by more than its own deflection
     from the coupling with the others, so a per-joint ratio is not a measure of the release).
   * ``max_sensed_force_N``: max of the trigger's window-averaged force norm (``~/contact``).
   * ``impact``: the law's torque (``~/tau`` effort, before any clamp) per joint, peak |.| in the
     ``IMPACT_WINDOW_S`` after the first true contact (``peak_cmd_Nm``), the applied torque's
     peak in the same window (``peak_applied_Nm``), the number of clamped samples there.
   * ``task_switch_time_s``: where the experiment has a ``task`` (control/task.py), the first
     recorded state whose FK (``ArmModel.frame_pose`` of the recorded q) meets the task's bar
     rule: the controller's switch (the controller evaluates the same rule on the same samples);
     ``task_margin_max_m``: the largest (p - c) . n - r of that frame over the run (m, every 20th
     sample; < 0: it never got past the bar).
   * ``pss_bound_excess_Nm``: max over the run of |tau_PSS| - p_d per joint (<= 0: inside).
   * ``claims``: the per-run claims of :data:`RUN_CLAIMS` for this experiment, as
     ``{claim, measured, holds}``.

2. :func:`evaluate_claims`: the report's table rows from the metrics of all runs plus the
   robustness results (robustness.py): ``{id, claim, figure, measured, holds, verdict}`` with
   verdict ``holds`` / ``fragile`` / ``does not hold`` / ``not run``.

The criteria are the constants below, taken from the paper's words (how they were set:
docs/decisions/claims-criteria.md).
"""

from __future__ import annotations

import json
import math
from typing import Any, Callable, Mapping

import numpy as np

from umvic_ros.bags.run import match_stamps
from umvic_ros.experiments.metrics import compute_metrics
from umvic_ros.runtime import topics as T

#: contact intervals closer than this (s) are one episode
MERGE_GAP_S = 0.25
#: the impact window after the first true contact (s)
IMPACT_WINDOW_S = 0.05
#: recovery: the error must stay within tolerance this long (s)
RECOVERY_HOLD_S = 0.5
#: recovery tolerance per joint: max(factor x its RMS error before the first contact, minimum (rad))
RECOVERY_TOL_FACTOR = 3.0
RECOVERY_TOL_MIN_RAD = 2e-3
#: an episode followed by less than this (s) of run that has not recovered is not judged:
#: trigger hold_time 0.5 s + gain restore ramp 2 s + RECOVERY_HOLD_S do not fit (config/umvic.yaml)
CENSOR_S = 3.0
#: samples before this (s) are bring-up, not "free-motion tracking" for the recovery tolerance
SETTLE_S = 2.0
#: the deflection at release: mean of q - q_d over this last part of a contact episode (s)
RELEASE_AVG_S = 0.05
#: the overshoot after release is looked for this long after the end of the contact (s)
OVERSHOOT_WINDOW_S = 3.0
#: pHRI: the overshoot after release may be at most this fraction of the deflection at release
OVERSHOOT_MAX = 0.3
#: the paper's wrist torque limit (Baxter w1, Nm), Fig. 33
WRIST_LIMIT_NM = 15.0
#: the joint of the impact claims
WRIST = "left_w1"
#: "close" (Fig. 7: "perform almost identically"): RMS error ratio UMVIC / full model per tracked joint
CLOSE_RATIO = 1.5
#: the joints the tracking comparisons are made on
TRACKED = ("left_s1", "left_e1", "left_w1")


def _f(x) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def events_of(run) -> list[dict]:
    """The ``sim/events`` JSON messages of a run (bag or in-memory), sorted by their ``time``
    (s); messages that are not JSON are skipped."""
    rows = run.get(T.SIM_EVENTS) or run.messages(T.SIM_EVENTS)
    out = []
    for row in rows or []:
        data = row[1]
        if not isinstance(data, str):
            data = getattr(data, "data", "")
        try:
            out.append(json.loads(data))
        except ValueError:
            continue
    out.sort(key=lambda e: e.get("time", 0.0))
    return out


def contact_intervals(events: list[dict], t_end: float) -> list[list[float]]:
    """[start, end] (s) of true contact from the events' ``contact`` flag (a contact still on
    at the end closes at ``t_end``), gaps shorter than ``MERGE_GAP_S`` merged."""
    spans, start = [], None
    for e in events:
        c = bool(e.get("contact"))
        if c and start is None:
            start = float(e["time"])
        elif not c and start is not None:
            spans.append([start, float(e["time"])])
            start = None
    if start is not None:
        spans.append([start, float(t_end)])
    merged: list[list[float]] = []
    for s in spans:
        if merged and s[0] - merged[-1][1] < MERGE_GAP_S:
            merged[-1][1] = s[1]
        else:
            merged.append(list(s))
    return merged


def tracking_errors(run) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (s), q - q_d (N, joints) in rad, in ``run.joints`` order), ``joint_states`` and
    ``~/q_d`` matched by stamp as for ``rms_error_rad``; empty without either topic."""
    js, q_d = run.joint_states(T.JOINT_STATES), run.joint_states(T.SIG_Q_D)
    if js is None or q_d is None:
        return np.zeros(0), np.zeros((0, len(run.joints)))
    ia, ib = match_stamps(q_d.stamp, js.stamp)
    joints = run.joints
    err = js.position[ib][:, js.columns(joints)] - q_d.position[ia][:, q_d.columns(joints)]
    return q_d.stamp[ia], err


def _rms(err: np.ndarray, mask: np.ndarray) -> np.ndarray:
    if not mask.any():
        return np.full(err.shape[1], np.nan)
    return np.sqrt(np.mean(err[mask] ** 2, axis=0))


def recovery(times: np.ndarray, err: np.ndarray, episodes: list[list[float]], tol: np.ndarray,
             censored: list | None = None) -> list[float | None]:
    """Per episode: time from its end until |err| <= tol on every joint for RECOVERY_HOLD_S
    (module docstring); None if it does not recover before the next episode / the end. An
    episode that does not recover but is followed by less than ``CENSOR_S`` of run (the gains'
    hold + restore ramp + the hold of this test do not fit) is appended to ``censored``."""
    ok = np.all(np.abs(err) <= tol, axis=1)
    out: list[float | None] = []
    t_last = times[-1] if len(times) else 0.0
    for i, (_, t_e) in enumerate(episodes):
        limit = episodes[i + 1][0] if i + 1 < len(episodes) else t_last
        k = int(np.searchsorted(times, t_e))
        found = None
        while k < len(times) and times[k] <= limit:
            if not ok[k]:
                k += 1
                continue
            bad = np.flatnonzero(~ok[k:])
            f = k + int(bad[0]) if bad.size else len(times)
            t_stop = times[f] if f < len(times) else t_last
            if t_stop - times[k] >= RECOVERY_HOLD_S or (t_stop >= limit and limit - times[k] >= RECOVERY_HOLD_S):
                found = float(times[k] - t_e)
                break
            k = f
        if found is None and censored is not None and limit - t_e < CENSOR_S:
            censored.append(i)
        out.append(found)
    return out


def release_overshoot(times: np.ndarray, err: np.ndarray, episodes: list[list[float]], joints) -> list[dict]:
    """Per episode: the deflection at release and the overshoot after it (module docstring,
    ``release``): {"deflection_rad": {joint: e_r}, "deflection_norm_rad", "overshoot" (fraction;
    None without samples or without deflection), "opposite_excursion_rad": {joint: rad}}."""
    out = []
    t_last = times[-1] if len(times) else 0.0
    for i, (_, t_e) in enumerate(episodes):
        rel = (times >= t_e - RELEASE_AVG_S) & (times < t_e)
        nxt = episodes[i + 1][0] if i + 1 < len(episodes) else t_last
        after = (times >= t_e) & (times <= min(nxt, t_e + OVERSHOOT_WINDOW_S))
        if not rel.any() or not after.any():
            out.append({"deflection_rad": None, "deflection_norm_rad": None, "overshoot": None,
                        "opposite_excursion_rad": None})
            continue
        e_r = err[rel].mean(axis=0)
        nn = float(e_r @ e_r)
        proj = -(err[after] @ e_r)
        opp = np.max(np.maximum(-np.sign(e_r) * err[after], 0.0), axis=0)
        out.append({"deflection_rad": {j: float(e_r[k]) for k, j in enumerate(joints)},
                    "deflection_norm_rad": math.sqrt(nn),
                    "overshoot": float(max(proj.max(), 0.0) / nn) if nn > 0 else None,
                    "opposite_excursion_rad": {j: float(opp[k]) for k, j in enumerate(joints)}})
    return out


def impact_window(stamps: np.ndarray, values: np.ndarray, t_c: float | None, window: float = IMPACT_WINDOW_S):
    """Peak |values| per column over the samples with stamps (s) in [t_c, t_c + window];
    None without t_c or samples in the window."""
    if t_c is None or values is None or len(stamps) == 0:
        return None
    m = (stamps >= t_c - 1e-9) & (stamps <= t_c + window + 1e-9)
    if not m.any():
        return None
    return np.max(np.abs(values[m]), axis=0)


def _task_switch(run, exp) -> tuple[float | None, float | None]:
    """(switch time s, largest margin m): where the experiment has a ``task``, the first recorded
    state whose FK meets the bar rule (p - c) . n > r, and the largest (p - c) . n - r over the
    run (every 20th sample; negative: the frame never got past the bar). (None, None) without a
    task or joint states."""
    task = ((getattr(exp, "controller_params", None) or {}).get("task") or {})
    if not task.get("enabled"):
        return None, None
    from umvic_ros.model import ArmModel

    js = run.joint_states(T.JOINT_STATES)
    if js is None or not len(js):
        return None, None
    arm = ArmModel()
    c = np.asarray(task["bar_center"], float)
    nrm = np.asarray(task["bar_normal"], float)
    nrm = nrm / np.linalg.norm(nrm)
    r = float(task.get("bar_radius", 0.02))
    frame = task.get("frame", "left_wrist")
    Q = js.position[:, js.columns(arm.joint_names)]
    margin = lambda q: float((arm.frame_pose(q, frame)[0] - c) @ nrm - r)  # noqa: E731
    # coarse scan (every 20th sample), then the first sample of the first coarse hit's block
    step = 20
    coarse = [margin(Q[k]) for k in range(0, len(Q), step)]
    t_switch = None
    for i, mg in enumerate(coarse):
        if mg > 0:
            k = i * step
            for kk in range(max(k - step + 1, 0), k + 1):
                if margin(Q[kk]) > 0:
                    t_switch = float(js.stamp[kk])
                    break
            break
    return t_switch, max(coarse)


def task_metrics(run, exp) -> dict:
    """The ``task`` metric set of a run (module docstring): a dict of those keys, ``claims``
    included. ``exp``: the Experiment (its ``controller_params.task`` and ``name``), or None
    (name from the run's metadata)."""
    from umvic_ros.sim.truth import truth_offsets

    joints = list(run.joints)
    js = run.joint_states(T.JOINT_STATES)
    t_end = float(js.stamp.max()) if js is not None and len(js) else 0.0
    evs = events_of(run)
    last = evs[-1] if evs else {}
    passed = last.get("bar_passed") if "bar_passed" in last else None
    pressed = last.get("button_pressed") if "button_pressed" in last else None
    t_c = _f(last.get("first_contact_time"))
    spans = contact_intervals(evs, t_end)

    times, err = tracking_errors(run)
    in_c = np.zeros(len(times), bool)
    for a, b in spans:
        in_c |= (times >= a) & (times < b)
    rms_free, rms_contact = _rms(err, ~in_c), _rms(err, in_c)
    pre = (times >= SETTLE_S) & ((times < t_c) if t_c is not None else True)
    tol = np.maximum(RECOVERY_TOL_FACTOR * np.nan_to_num(_rms(err, pre), nan=0.0), RECOVERY_TOL_MIN_RAD)
    censored: list[int] = []
    rec = recovery(times, err, spans, tol, censored) if spans else []
    judged = [r for i, r in enumerate(rec) if i not in censored]
    recovered = bool(judged) and all(r is not None for r in judged)

    truth = run.arrays(T.SIM_TRUTH)
    peak_force = None
    if truth is not None and len(truth):
        off = truth_offsets()
        peak_force = _f(np.max(truth.data[:, off["peak_contact_force"]]))
    tau = run.joint_states(T.SIG_TAU)
    impact = None
    if tau is not None and t_c is not None:
        cols = tau.columns(joints)
        pk = impact_window(tau.stamp, tau.effort[:, cols], t_c)
        ms = run.joint_states(T.MOTOR_STATES)
        pa = impact_window(ms.stamp, ms.effort[:, ms.columns(joints)], t_c) if ms is not None else None
        m = (tau.stamp >= t_c - 1e-9) & (tau.stamp <= t_c + IMPACT_WINDOW_S + 1e-9)
        if pk is not None:
            impact = {"window_s": [t_c, t_c + IMPACT_WINDOW_S],
                      "peak_cmd_Nm": {j: _f(pk[i]) for i, j in enumerate(joints)},
                      "peak_applied_Nm": {j: _f(pa[i]) for i, j in enumerate(joints)} if pa is not None else None,
                      "clamped_samples": {j: int(np.sum(tau.velocity[m][:, cols[i]] > 0.5)) for i, j in enumerate(joints)}}
    pss = run.joint_states(T.SIG_TAU_PSS)
    pss_excess = None
    if pss is not None and len(pss):
        cols = pss.columns(joints)
        ex = np.max(np.abs(pss.effort[:, cols]) - pss.position[:, cols], axis=0)
        pss_excess = {j: _f(ex[i]) for i, j in enumerate(joints)}
    t_switch, task_margin = _task_switch(run, exp)
    contact = run.joint_states(T.SIG_CONTACT)
    trig, sensed = None, None
    if contact is not None and "events" in contact.names:
        trig = int(contact.value("events")[-1])
        sensed = _f(np.max(contact.value("force_norm")))

    out: dict[str, Any] = {
        "passed_bar": passed,
        "button_pressed": pressed,
        "first_contact_time_s": t_c,
        "peak_contact_force_N": peak_force,
        "contact_intervals_s": spans,
        "recovery_time_s": (max(judged) if recovered else None),
        "recovery_times_s": rec,
        "recovery_censored": censored,
        "recovered": recovered if spans else None,
        "recovery_tolerance_rad": {j: float(tol[i]) for i, j in enumerate(joints)},
        "release": release_overshoot(times, err, spans, joints) if spans else [],
        "max_sensed_force_N": sensed,
        "impact": impact,
        "task_switch_time_s": t_switch,
        "task_margin_max_m": task_margin,
        "pss_bound_excess_Nm": pss_excess,
    }
    # per joint: the standard keys (compute_metrics, the same function) plus the free/contact RMS
    per_joint = compute_metrics(run)["joints"]
    for i, j in enumerate(joints):
        per_joint[j].update(rms_error_free_rad=_f(rms_free[i]), rms_error_contact_rad=_f(rms_contact[i]))
    out["joints"] = per_joint
    m = dict(out, trigger_events=trig, controller=run.meta.get("controller"))
    name = getattr(exp, "name", run.meta.get("experiment"))
    out["claims"] = [c(m) for c in RUN_CLAIMS.get(str(name), ())]
    return out


# --------------------------------------------------------------------------- per-run claims
def _claim(text: str, measured: Any, holds: bool | None) -> dict:
    return {"claim": text, "measured": measured, "holds": holds}


def _ic(passed_want: bool, pressed_want: bool, text: str) -> Callable[[dict], dict]:
    def f(m: dict) -> dict:
        got = (m.get("passed_bar"), m.get("button_pressed"))
        holds = None if None in got else (bool(got[0]) == passed_want and bool(got[1]) == pressed_want)
        return _claim(text, {"passed_bar": got[0], "button_pressed": got[1],
                             "task_switch_time_s": m.get("task_switch_time_s"),
                             "task_margin_max_m": m.get("task_margin_max_m"),
                             "peak_contact_force_N": m.get("peak_contact_force_N"),
                             "trigger_events": m.get("trigger_events")}, holds)

    return f


def _impact(exceeds: bool, text: str) -> Callable[[dict], dict]:
    def f(m: dict) -> dict:
        imp = m.get("impact") or {}
        pk = (imp.get("peak_cmd_Nm") or {}).get(WRIST)
        holds = None if pk is None else ((pk > WRIST_LIMIT_NM) == exceeds)
        return _claim(text, {"peak_cmd_w1_Nm": pk, "window_s": imp.get("window_s")}, holds)

    return f


def _pss(m: dict) -> dict:
    ex = m.get("pss_bound_excess_Nm") or {}
    worst = max((v for v in ex.values() if v is not None), default=None)
    return _claim("tau_PSS stays within the user-defined bounds p_d (Fig. 6)", {"max_excess_Nm": worst},
                  None if worst is None else worst <= 1e-9)


def _phri(m: dict) -> dict:
    """Every push drops the gains (a trigger event per contact episode), every push recovers
    within the run (no episode excused by ``CENSOR_S``) and its overshoot after release is at
    most ``OVERSHOOT_MAX`` of the deflection at release."""
    rec = m.get("recovery_times_s") or []
    over = [r.get("overshoot") for r in (m.get("release") or [])]
    ok = (bool(rec) and (m.get("trigger_events") or 0) >= len(rec) and all(r is not None for r in rec)
          and len(over) == len(rec) and all(o is not None and o <= OVERSHOOT_MAX for o in over))
    return _claim("contact drops the e1/w1 gains and tracking recovers after contact (Figs. 9-13)",
                  {"trigger_events": m.get("trigger_events"), "recovery_times_s": rec,
                   "overshoot_after_release": over,
                   "deflection_at_release_rad": [r.get("deflection_norm_rad") for r in (m.get("release") or [])]}, ok)


RUN_CLAIMS: dict[str, tuple[Callable[[dict], dict], ...]] = {
    "bar_button_ic1": (_ic(False, False, "IC1 (fixed high gains) does not get past the bar"),),
    "bar_button_ic2": (_ic(True, False, "IC2 (very sensitive trigger) passes the bar but does not press the button"),),
    "bar_button_ic3": (_ic(True, True, "IC3 (less sensitive trigger) passes the bar and presses the button"),),
    "hbi1": (_impact(False, "UMVIC, low speed: commanded w1 torque at impact stays within 15 Nm"),),
    "hbi2": (_impact(False, "UMVIC, higher speed: commanded w1 torque at impact stays within 15 Nm"),),
    "hbi3": (_impact(False, "link-jerk scheme, low speed: commanded w1 torque at impact stays within 15 Nm"),),
    "hbi4": (_impact(True, "link-jerk scheme, higher speed: commanded w1 torque at impact exceeds 15 Nm"),),
    "track_slow": (_pss,),
    "track_fast": (_pss,),
    "phri_slow": (_phri,),
    "phri_fast": (_phri,),
}


# --------------------------------------------------------------------------- the table
#: report rows: id -> (paper claim, paper figure, runs it needs)
TABLE: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "ic1": ("IC1 (fixed high gains) does not get past the bar", "Figs. 20-21", ("bar_button_ic1",)),
    "ic2": ("IC2 (very sensitive trigger) passes the bar but does not press the button", "Figs. 22-23",
            ("bar_button_ic2",)),
    "ic3": ("IC3 (less sensitive trigger) passes the bar and presses the button", "Figs. 24-25", ("bar_button_ic3",)),
    "full_model": ("UMVIC's tracking error is close to the full-model comparator's (identical gains)", "Fig. 7",
                   ("track_slow", "track_fast", "track_slow@umvic_full_model", "track_fast@umvic_full_model")),
    "impact_esp": ("the link-jerk scheme's commanded wrist torque exceeds the 15 Nm limit at impact at the "
                   "higher speed", "Fig. 33", ("hbi4",)),
    "impact_umvic": ("UMVIC's commanded wrist torque stays inside the 15 Nm limit at impact at the higher speed",
                     "Fig. 29", ("hbi2",)),
    "impact_slow": ("at low speed both schemes stay inside the wrist limit at impact", "Figs. 27, 31",
                    ("hbi1", "hbi3")),
    "pss_bounds": ("tau_PSS stays within the user-defined bounds p_d", "Fig. 6", ("track_slow", "track_fast")),
    "phri": ("contact drops the e1/w1 gains and tracking recovers after contact", "Figs. 9-15",
             ("phri_slow", "phri_fast")),
}


def _run_claim(metrics: Mapping[str, dict], name: str) -> dict | None:
    m = metrics.get(name)
    if not m:
        return None
    cl = m.get("claims") or []
    return cl[0] if cl else None


def full_model_ratios(metrics: Mapping[str, dict]) -> dict | None:
    """``"<speed>/<joint>"`` -> {umvic_rad, full_model_rad, ratio} (RMS tracking error of
    umvic / umvic_full_model, joints ``TRACKED``, speeds track_slow, track_fast); None when a
    run is missing."""
    out = {}
    for speed in ("track_slow", "track_fast"):
        a, b = metrics.get(speed), metrics.get(f"{speed}@umvic_full_model")
        if not a or not b:
            return None
        for j in TRACKED:
            ea, eb = a["joints"][j]["rms_error_rad"], b["joints"][j]["rms_error_rad"]
            out[f"{speed}/{j}"] = {"umvic_rad": ea, "full_model_rad": eb,
                                   "ratio": (ea / eb) if (ea is not None and eb) else None}
    return out


def evaluate_claims(metrics: Mapping[str, dict], robustness: Mapping[str, dict] | None = None) -> list[dict]:
    """The claims table (module docstring). ``metrics``: run key (experiment name, or
    ``NAME@CONTROLLER`` for a controller override) -> metrics.json content. ``robustness``:
    claim id -> {"flips": [variant descriptions where the outcome differs], "variants": [...]}."""
    robustness = robustness or {}
    rows = []
    for cid, (text, fig, needs) in TABLE.items():
        holds, measured = None, None
        if all(metrics.get(n) for n in needs):
            if cid == "full_model":
                r = full_model_ratios(metrics)
                ratios = [v["ratio"] for v in r.values()] if r else []
                holds = bool(ratios) and all(x is not None and 1 / CLOSE_RATIO <= x <= CLOSE_RATIO for x in ratios)
                measured = r
            elif cid in ("impact_slow", "pss_bounds", "phri"):
                cs = [_run_claim(metrics, n) for n in needs]
                hs = [None if c is None else c["holds"] for c in cs]
                holds = None if None in hs else all(hs)
                measured = {n: (c or {}).get("measured") for n, c in zip(needs, cs)}
            else:
                c = _run_claim(metrics, needs[0])
                holds, measured = (c or {}).get("holds"), (c or {}).get("measured")
        rb = robustness.get(cid) or {}
        if holds is None:
            verdict = "not run"
        elif rb.get("flips"):
            verdict = "fragile"
        else:
            verdict = "holds" if holds else "does not hold"
        rows.append({"id": cid, "claim": text, "figure": fig, "measured": measured, "holds": holds,
                     "verdict": verdict, "robustness": rb or None})
    return rows
