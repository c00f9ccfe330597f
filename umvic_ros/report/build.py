"""Build DIR/report.md: run the full set (or read finished runs), evaluate the claims
(experiments/claims.py), their robustness (experiments/robustness.py) and write the table
paper claim | simulated figure | holds / fragile / does not hold, the figures beside it, and for
every claim that does not hold (or is fragile) what was investigated and what was found.

Layout::

    DIR/report.md
    DIR/claims.json            the table rows + robustness results (machine-readable)
    DIR/runs/KEY/metrics.json  one per job (robustness.py names the keys)
    DIR/runs/KEY/figures/*.png the shipped runs' figures (plots.plot_run)
    DIR/runs/KEY/tau_cmd.npz   the law's torque per step (windowed comparisons)

Diagnostic jobs (``DIAGNOSTICS``) are runs made only to explain a claim that does not hold;
they change one thing each, are labelled as such in the report, and never enter the table.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import time
from pathlib import Path
from typing import Iterable, Mapping

from umvic_ros.experiments import claims as C
from umvic_ros.experiments import robustness as R

#: job key -> what the diagnostic changes (explanations only; not in the table)
DIAGNOSTICS: dict[str, str] = {
    "bar_button_ic2#contact=200.0:2.0:300.0:4.0": "IC2 with e1 at its nominal K_PM / K_PJ in contact, only w1 soft "
                                                 "(does the soft elbow let the bar push the forearm back?)",
    "bar_button_ic2#contact=10.0:40.0:10.0:80.0": "IC2 with w1 at its nominal K_PM / K_PJ in contact, only e1 soft "
                                                  "(does the folding wrist keep the wrist origin behind the bar?)",
    "hbi4#accel_source=filtered": "HBI4 with esp's accel_source: filtered (q'', q''' by differentiating the "
                                  "MEASURED q', the option config/controllers/esp.yaml scanned in free motion) "
                                  "instead of model (q'', q''' from the contact-free model)",
}

WORLD_RULE = (
    "Worlds are frozen: config/worlds/*.yaml hold placement RULES (bar: touching the hand segment at 50 % of "
    "the nominal upward path; button: at the end of that path, press force by the fixed-gain probe rule between "
    "the IC2/IC3 trigger thresholds; person: against the mid-forearm), written and hashed before any controller "
    "was run; no world file was edited for these runs. Each run records world_hash (sha256 of the file) and "
    "effective_world_hash (file + overrides); the only overrides are the robustness variants' "
    "+-10 % button press force. ESP's gains are the frozen free-motion values of config/controllers/esp.yaml.")


def _fmt(x, nd=3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{nd}g}"
    return str(x)


def summary(row: dict) -> str:
    """The 'simulated figure' cell of a table row: the measured values of its claim in one
    line ("not run" without them)."""
    m, cid = row.get("measured"), row["id"]
    if m is None:
        return "not run"
    if cid.startswith("ic"):
        return (f"passed_bar {_fmt(m.get('passed_bar'))}, button_pressed {_fmt(m.get('button_pressed'))}, "
                f"switch at {_fmt(m.get('task_switch_time_s'))} s (wrist margin {_fmt(m.get('task_margin_max_m'))} m), "
                f"peak contact {_fmt(m.get('peak_contact_force_N'))} N, "
                f"trigger events {_fmt(m.get('trigger_events'))}")
    if cid == "full_model":
        parts = [f"{k.split('/')[0].replace('track_', '')} {k.split('/')[1].replace('left_', '')}: "
                 f"{v['umvic_rad'] * 1e3:.2f} vs {v['full_model_rad'] * 1e3:.2f} mrad (x{v['ratio']:.2f})"
                 for k, v in m.items() if v.get("ratio") is not None]
        return "RMS error umvic vs full model: " + "; ".join(parts)
    if cid in ("impact_esp", "impact_umvic"):
        fw = ((row.get("robustness") or {}).get("free_world") or {})
        return (f"peak commanded w1 torque in the 50 ms after first contact: {_fmt(m.get('peak_cmd_w1_Nm'))} Nm "
                f"(same window, free world: {_fmt(fw.get('peak_cmd_w1_free_Nm'))} Nm; limit 15 Nm)")
    if cid == "impact_slow":
        return "; ".join(f"{k}: {_fmt((v or {}).get('peak_cmd_w1_Nm'))} Nm" for k, v in m.items())
    if cid == "pss_bounds":
        return "; ".join(f"{k}: max(|tau_PSS| - p_d) = {_fmt((v or {}).get('max_excess_Nm'))} Nm" for k, v in m.items())
    if cid == "phri":
        return "; ".join(f"{k}: trigger events {_fmt((v or {}).get('trigger_events'))}, recovery per push "
                         f"{_fmt((v or {}).get('recovery_times_s'))} s, overshoot after release "
                         f"{_fmt([None if o is None else round(o, 3) for o in (v or {}).get('overshoot_after_release') or []])} "
                         f"of the deflection (max {C.OVERSHOOT_MAX:g})" for k, v in m.items())
    return json.dumps(m)[:200]


def _figs(rel_runs: str, runs_dir: Path, keys: Iterable[str], names=("tracking", "gains", "contact", "torques")) -> str:
    out = []
    for k in keys:
        for n in names:
            p = runs_dir / k / "figures" / f"{n}.png"
            if p.is_file():
                out.append(f"[{k}/{n}]({rel_runs}/{k}/figures/{n}.png)")
    return " ".join(out) or "-"


def investigation(row: dict, metrics: Mapping[str, dict], rob: Mapping) -> list[str]:
    """What was looked at and what it showed, from the runs' numbers (claims that do not hold)."""
    cid = row["id"]
    lines = []
    r = rob.get(cid) or {}
    if r.get("variants"):
        vs = ", ".join(f"{v['job'].split('#')[1]}: {_fmt(v['holds'])}" for v in r["variants"])
        lines.append(f"Robustness variants (claim holds?): {vs}; flips: {r.get('flips') or 'none'}.")
    if cid.startswith("ic"):
        m = metrics.get(C.TABLE[cid][2][0]) or {}
        j = m.get("joints") or {}
        sat = {k.replace("left_", ""): v.get("saturation_samples") for k, v in j.items() if v.get("saturation_samples")}
        dev = {k.replace("left_", ""): round((v.get("rms_error_contact_rad") or 0) * 1e3, 1) for k, v in j.items()
               if k in C.TRACKED}
        lines.append(f"Shipped run: first contact {_fmt(m.get('first_contact_time_s'))} s, contact spans "
                     f"{_fmt(m.get('contact_intervals_s'))}, peak true contact force {_fmt(m.get('peak_contact_force_N'))} N, "
                     f"RMS q - q_d during contact (mrad) {dev}, clamped command samples {sat or 'none'}; "
                     f"wrist-beyond-bar switch {_fmt(m.get('task_switch_time_s'))}, the wrist origin's largest "
                     f"margin beyond the bar {_fmt(m.get('task_margin_max_m'))} m (> 0 passes).")
        sw = (rob.get("threshold_sweep") or {}).get("rows") or []
        if sw:
            lines.append("Threshold sweep (force_threshold N: passed_bar / button_pressed): " + ", ".join(
                f"{s['force_threshold_N']:g}: {_fmt(s['passed_bar'])}/{_fmt(s['button_pressed'])}" for s in sw) + ".")
        for key, what in DIAGNOSTICS.items():
            d = metrics.get(key)
            if not key.startswith("bar_button_ic") or not d:
                continue
            dj = d.get("joints") or {}
            rms = {k.replace("left_", ""): round((dj.get(k, {}).get("rms_error_contact_rad") or 0) * 1e3, 1)
                   for k in C.TRACKED}
            lines.append(
                f"Diagnostic (not a claim): {what} -> passed_bar {_fmt(d.get('passed_bar'))}, button_pressed "
                f"{_fmt(d.get('button_pressed'))}, the wrist origin's largest margin beyond the bar "
                f"{_fmt(d.get('task_margin_max_m'))} m, RMS q - q_d during contact (mrad) {rms}, max |commanded s1| "
                f"{_fmt((dj.get('left_s1') or {}).get('max_abs_torque_cmd_Nm'))} Nm, clamped s1 samples "
                f"{_fmt((dj.get('left_s1') or {}).get('saturation_samples'))}.")
    if cid in ("impact_esp", "impact_umvic", "impact_slow"):
        fw = r.get("free_world") or {}
        if fw:
            lines.append(f"Same controller, same speed, free world, same 50 ms window: {_fmt(fw.get('peak_cmd_w1_free_Nm'))} Nm "
                         f"(bar run {_fmt(fw.get('peak_cmd_w1_bar_Nm'))} Nm; excess due to the impact "
                         f"{_fmt(fw.get('impact_excess_Nm'))} Nm).")
        for k in C.TABLE[cid][2]:
            m = metrics.get(k) or {}
            w = (m.get("joints") or {}).get(C.WRIST) or {}
            lines.append(f"{k}: max |commanded w1| over the whole run {_fmt(w.get('max_abs_torque_cmd_Nm'))} Nm, clamped "
                         f"samples {_fmt(w.get('saturation_samples'))}, first contact {_fmt(m.get('first_contact_time_s'))} s, "
                         f"passed_bar {_fmt(m.get('passed_bar'))}.")
        d = metrics.get("hbi4#accel_source=filtered")
        if d and cid == "impact_esp":
            imp = (d.get("impact") or {}).get("peak_cmd_Nm") or {}
            w = (d.get("joints") or {}).get(C.WRIST) or {}
            lines.append("Diagnostic (not a claim): " + DIAGNOSTICS["hbi4#accel_source=filtered"] + f" -> peak commanded "
                         f"w1 in the impact window {_fmt(imp.get(C.WRIST))} Nm, whole run {_fmt(w.get('max_abs_torque_cmd_Nm'))} "
                         f"Nm, clamped samples {_fmt(w.get('saturation_samples'))}.")
    if cid == "phri":
        for k in C.TABLE[cid][2]:
            m = metrics.get(k) or {}
            lines.append(f"{k}: true contact spans {_fmt(m.get('contact_intervals_s'))}, trigger events "
                         f"{_fmt(m.get('trigger_events'))}, recovery per episode {_fmt(m.get('recovery_times_s'))} s "
                         f"(not judged: {_fmt(m.get('recovery_censored'))}; tolerance "
                         f"{ {j.replace('left_', ''): round(v * 1e3, 1) for j, v in (m.get('recovery_tolerance_rad') or {}).items() if j in C.TRACKED} } mrad), "
                         f"max sensed (window-averaged) force {_fmt(m.get('max_sensed_force_N'))} N.")
            for i, rel in enumerate(m.get("release") or []):
                d, o = rel.get("deflection_rad") or {}, rel.get("opposite_excursion_rad") or {}
                lines.append(f"{k} push {i + 1}: deflection at release (mrad) "
                             f"{ {j.replace('left_', ''): round(v * 1e3, 1) for j, v in d.items() if j in C.TRACKED} }, "
                             f"largest excursion to the other side per joint (mrad) "
                             f"{ {j.replace('left_', ''): round(v * 1e3, 1) for j, v in o.items() if j in C.TRACKED} }, "
                             f"overshoot along the deflection {_fmt(rel.get('overshoot'))}.")
    if cid in ("phri", "impact_esp", "impact_umvic"):
        free = [(k, m) for k, m in sorted(metrics.items()) if m.get("world") == "free" and m.get("trigger_events")]
        if free:
            lines.append("Trigger events in the FREE world (no contact at all; the sensed force is the trigger's source, "
                         "trigger.wrench_source: the joint-torque wrench estimate reads inertial and chattering torques "
                         "as force, the momentum observer does not): " + ", ".join(
                             f"{k}: {m.get('trigger_events')} (max sensed {_fmt(m.get('max_sensed_force_N'))} N)"
                             for k, m in free) + ".")
    if cid == "full_model":
        for k in ("track_slow@motor_pd", "track_slow@esp", "track_fast@motor_pd", "track_fast@esp"):
            m = metrics.get(k)
            if m:
                lines.append(f"{k}: RMS error (mrad) " + ", ".join(
                    f"{j.replace('left_', '')} {m['joints'][j]['rms_error_rad'] * 1e3:.2f}" for j in C.TRACKED) + ".")
    return lines


def caveat_lines(rows: list[dict], metrics: Mapping[str, dict]) -> list[str]:
    """Where a claim holds for a reason other than the paper's (from the runs' numbers)."""
    v = {r["id"]: r["verdict"] for r in rows}
    out = []
    passed = [k for k, m in metrics.items() if k.startswith("bar_button") and m.get("passed_bar")]
    if v.get("ic1") == "holds" and not passed:
        out.append("ic1 holds, but no bar_button run passes the bar (neither trigger, nor any threshold of the sweep, "
                   "seed or button force): the contrast IC1 vs IC2/IC3 the paper draws is not reproduced.")
    for cid in ("impact_umvic", "impact_slow"):
        if v.get(cid) == "holds":
            out.append(f"{cid} holds, and so does every impact window measured here (see impact_esp): no run shows "
                       "the impact spike of Fig. 33.")
            break
    return out


def _short(joint: str | None) -> str:
    return "-" if joint is None else joint.split("_", 1)[-1]


def energy_table(metrics: Mapping[str, dict]) -> list[str]:
    """Report lines: per run the energy tank (budget E_psi0, floor steps and how many were unmet,
    minimum E_psi, inflow / outflow, the delivered fraction of p_sse; experiments/metrics.py
    ``energy``) and the command's smoothness (largest chatter and its joint, its ratio to
    ``NAME@motor_pd``'s on the same joint where that run exists, the worst per-joint ratio, the
    largest step between samples, the largest step at an abrupt gain decrease)."""
    L = ["## Energy tank and command smoothness", "",
         "Tank: control/umvic/tank.py; budget rule docs/decisions/energy-budget.md. Chatter: RMS of the command "
         "sent minus its centred 20 ms moving mean; steps between consecutive commands, the samples of abrupt "
         "gain decreases apart.", "",
         "| run | controller | E_psi0 J | floor steps (unmet) | min E_psi J | inflow / outflow J | p_sse delivered "
         "| chatter max Nm (joint) | / motor_pd's, worst joint | max step Nm (joint) | at gain drops Nm |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, m in sorted(metrics.items()):
        en = m.get("energy") or {}
        tank = (f"{_fmt(en.get('E_psi0_J'))} | {_fmt(en.get('floor_steps'))} ({_fmt(en.get('floor_unmet_steps'))}) | "
                f"{_fmt(en.get('E_psi_min_J'))} | {_fmt(en.get('tank_inflow_J'))} / {_fmt(en.get('tank_outflow_J'))} | "
                f"{_fmt(en.get('pss_delivered_frac'))}") if en else "- | no tank | - | - | -"
        j = m.get("joints") or {}
        ch = {n: v.get("torque_chatter_Nm") for n, v in j.items() if v.get("torque_chatter_Nm") is not None}
        st = {n: v.get("max_command_step_Nm") for n, v in j.items() if v.get("max_command_step_Nm") is not None}
        jc = max(ch, key=ch.get) if ch else None
        js = max(st, key=st.get) if st else None
        ref = (metrics.get(f"{k.partition('@')[0].partition('#')[0]}@motor_pd") or {}).get("joints") or {}
        ratios = {n: v / ref[n]["torque_chatter_Nm"] for n, v in ch.items()
                  if (ref.get(n) or {}).get("torque_chatter_Nm")}
        worst = max(ratios, key=ratios.get) if ratios and m.get("controller") != "motor_pd" else None
        rat = f"{_fmt(ratios.get(jc))}, {_fmt(ratios[worst])} ({_short(worst)})" if worst else "-"
        drop = ((m.get("command_smoothness") or {}).get("gain_drop") or {}).get("max_command_step_Nm")
        L.append(f"| {k} | {m.get('controller')} | {tank} | {_fmt(ch.get(jc))} ({_short(jc)}) | {rat} | "
                 f"{_fmt(st.get(js))} ({_short(js)}) | {_fmt(max(drop.values())) if drop else '-'} |")
    L.append("")
    return L


def write_report(out: Path, metrics: Mapping[str, dict], rows: list[dict], rob: Mapping, meta: Mapping) -> Path:
    """Write ``out/report.md``: provenance line (``meta``), the world-freezing rule, the claims
    table (``rows`` of ``claims.evaluate_claims``), caveats, the investigation of every claim
    that does not hold or is fragile (``rob``: ``robustness.evaluate``), the threshold sweep, the
    energy tank and command smoothness per run (``energy_table``) and one row per run
    (``metrics``: job key -> metrics.json). Returns the path."""
    runs_dir = out / "runs"
    L = ["# UMVIC paper, section VI, re-run in simulation", ""]
    L.append(f"Generated {meta.get('date')} by `{meta.get('command')}`; {meta.get('jobs')} runs "
             f"(in-process lockstep harness, umvic_ros/experiments/harness.py: the same sim, ControlLoop and "
             f"controllers as umvic_experiment); the set was run by `{meta.get('made_by')}`: wall time "
             f"{_fmt(meta.get('wall_time_s'), 4)} s on {meta.get('machine')} (load average at the end {meta.get('load')}), {meta.get('cpu_time_s')} CPU-seconds in the harness runs"
             + (f"; durations reduced to {meta['duration']} s" if meta.get("duration") else "") + ".")
    L += ["", "World-freezing rule: " + WORLD_RULE, ""]
    L += ["| # | paper claim | paper figure | simulated figure | verdict | figures |", "|---|---|---|---|---|---|"]
    for r in rows:
        figs = _figs("runs", runs_dir, [k for k in C.TABLE[r["id"]][2] if "@" not in k])
        L.append(f"| {r['id']} | {r['claim']} | {r['figure']} | {summary(r)} | **{r['verdict']}** | {figs} |")
    L.append("")
    caveats = caveat_lines(rows, metrics)
    if caveats:
        L += ["## Caveats on claims that hold", ""] + [f"- {x}" for x in caveats] + [""]
    bad = [r for r in rows if r["verdict"] in ("does not hold", "fragile")]
    if bad:
        L += ["## Claims that do not hold (or are fragile): what was investigated, what was found", ""]
        for r in bad:
            L += [f"### {r['id']}: {r['claim']} ({r['verdict']})", ""]
            L += [f"- {x}" for x in investigation(r, metrics, rob)]
            L.append("")
    sw = (rob.get("threshold_sweep") or {}).get("rows") or []
    if sw:
        L += ["## Threshold sweep (bar_button)", "", "| force_threshold N | passed_bar | button_pressed | peak contact N | run |",
              "|---|---|---|---|---|"]
        L += [f"| {s['force_threshold_N']:g} | {_fmt(s['passed_bar'])} | {_fmt(s['button_pressed'])} | "
              f"{_fmt(s['peak_contact_force_N'])} | {s['job']} |" for s in sw]
        L.append("")
    L += energy_table(metrics)
    L += ["## Runs", "", "| run | world | controller | world_hash | wall s | key figures |", "|---|---|---|---|---|---|"]
    for k, m in sorted(metrics.items()):
        L.append(f"| {k} | {m.get('world')} | {m.get('controller')} | {str(m.get('world_hash'))[:12]} | "
                 f"{_fmt(m.get('wall_time_s'))} | passed_bar {_fmt(m.get('passed_bar'))}, button {_fmt(m.get('button_pressed'))}, "
                 f"first contact {_fmt(m.get('first_contact_time_s'))} s, trigger events {_fmt(m.get('trigger_events'))} |")
    L.append("")
    p = out / "report.md"
    p.write_text("\n".join(L))
    return p


def build(out: Path | str, *, run: bool = True, jobs: list[str] | None = None, duration: float | None = None,
          workers: int = 2, figures: bool = True, diagnostics: bool = True, command: str = "umvic_report",
          log=print) -> dict:
    """Run (or read) the set, evaluate and write the report (module docstring).

    Args:
        out: the report directory (``runs/`` created).
        run: run the jobs with the in-process harness (False: read ``out/runs``).
        jobs: job keys (default: ``robustness.all_jobs()`` plus ``DIAGNOSTICS`` if
            ``diagnostics``).
        duration: override every run's duration (s).
        workers: parallel harness processes.
        figures: draw the figures of the nominal runs.
        command: the command line recorded in the report.
        log: progress messages.

    Returns:
        ``{rows, robustness, report (path of report.md), wall_time_s, meta}``; failed jobs
        are in ``meta["failed"]`` (key -> error), not raised.
    """
    out = Path(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    keys = list(jobs) if jobs is not None else R.all_jobs() + (list(DIAGNOSTICS) if diagnostics else [])
    t0 = time.monotonic()
    status = {}
    if run:
        log(f"umvic_report: {len(keys)} runs on {workers} workers into {runs_dir}")
        status = R.run_jobs(keys, runs_dir, workers=workers, duration=duration,
                            figures_for=(R.NOMINAL if figures else ()), log=log)
    wall = time.monotonic() - t0
    metrics = R.read_metrics(runs_dir)
    previous = {}
    if not run and (out / "claims.json").is_file():  # keep the figures of the run that made them
        try:
            previous = json.loads((out / "claims.json").read_text()).get("meta") or {}
        except ValueError:
            previous = {}
    rob = R.evaluate(metrics, runs_dir)
    rows = C.evaluate_claims(metrics, rob)
    meta = {"date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "command": command,
            "jobs": len(metrics), "wall_time_s": round(wall, 1) if run else previous.get("wall_time_s"),
            "cpu_time_s": round(sum(m.get("cpu_time_s") or 0.0 for m in metrics.values()), 1),
            "made_by": command if run else previous.get("made_by", previous.get("command")),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, {workers} workers",
            "load": previous.get("load") if not run else " / ".join(f"{x:.1f}" for x in os.getloadavg()),
            "duration": duration, "failed": {k: v["error"] for k, v in status.items() if v.get("error")}}
    (out / "claims.json").write_text(json.dumps({"rows": rows, "robustness": rob, "meta": meta}, indent=1,
                                                default=str))
    rep = write_report(out, metrics, rows, rob, meta)
    return {"rows": rows, "robustness": rob, "report": rep, "wall_time_s": wall, "meta": meta}
