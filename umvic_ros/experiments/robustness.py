"""Robustness of the claims and the set of runs behind the claims table.

Jobs are named by a key: ``NAME`` (the experiment file as shipped), ``NAME@CONTROLLER``
(``--controller`` override: the Fig. 7 comparison), ``NAME#VARIANT`` (a robustness variant):

* ``threshold=X``: ``trigger.force_threshold`` X N (the threshold sweep; IC2's claim is tested
  at 3 and 5 N around its 4 N, IC3's at 9 and 15 N around its 12 N, i.e. +-25 %; the sweep
  table adds 8 N, config/umvic.yaml's default);
* ``seed=K``: simulator noise seed K (1, 2 besides the shipped 0: three seeds);
* ``press_force=F``: the world's button press force F N (+-10 % of bar_button.yaml's 8 N), a
  world override recorded in ``world_overrides`` and the effective world hash;
* ``NAME@motor_pd`` runs with ``gains.initial_scale`` 0.5 instead of 0.25 (the loader refuses
  motor PD's 0.25 x bring-up set: without K_PJ it cannot hold s1 against gravity); the nominal
  gains are the shipped ones;
* ``world=free``: the same experiment (same controller, same trajectory, same speed) in the
  ``free`` world: the impact claim compares the peak commanded wrist torque in the 50 ms after
  the first true contact with the same window of this run;
* ``contact=P1:P2:J1:J2``, ``accel_source=S``: diagnostic runs only (report/build.py
  ``DIAGNOSTICS``): the trigger joints' contact K_PM (P) and K_PJ (J) (the shipped contact K_DM /
  K_DJ kept); esp's accel_source.

A claim is **fragile** when its outcome (``holds``) differs in any of its variants from the
shipped run. Variants are not tuning: the shipped files are what the table reports; the
variants only say how far that outcome carries.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from umvic_ros.experiments.claims import IMPACT_WINDOW_S, WRIST, impact_window

#: gains.initial_scale for the motor_pd comparison runs (the only difference to the shipped gains)
MOTOR_PD_INITIAL_SCALE = 0.5
#: the shipped runs of the table (experiment names) and the comparison runs
NOMINAL = ("track_slow", "track_fast", "phri_slow", "phri_fast", "bar_button_ic1", "bar_button_ic2",
           "bar_button_ic3", "hbi1", "hbi2", "hbi3", "hbi4")
COMPARE = tuple(f"{speed}@{c}" for speed in ("track_slow", "track_fast")
                for c in ("umvic_full_model", "motor_pd", "esp"))
#: claim id -> variant job keys whose outcome must agree with the shipped run's
VARIANTS: dict[str, tuple[str, ...]] = {
    "ic1": ("bar_button_ic1#seed=1", "bar_button_ic1#seed=2"),
    "ic2": ("bar_button_ic2#threshold=3.0", "bar_button_ic2#threshold=5.0", "bar_button_ic2#seed=1",
            "bar_button_ic2#seed=2", "bar_button_ic2#press_force=7.2", "bar_button_ic2#press_force=8.8"),
    "ic3": ("bar_button_ic3#threshold=9.0", "bar_button_ic3#threshold=15.0", "bar_button_ic3#seed=1",
            "bar_button_ic3#seed=2", "bar_button_ic3#press_force=7.2", "bar_button_ic3#press_force=8.8"),
    "impact_esp": ("hbi4#seed=1", "hbi4#seed=2"),
    "impact_umvic": ("hbi2#seed=1", "hbi2#seed=2"),
}
#: the same-speed free-world twins of the impact claim
FREE_TWINS = {"impact_esp": "hbi4#world=free", "impact_umvic": "hbi2#world=free"}
#: threshold sweep table: force_threshold -> job key (bar_button, trigger on)
SWEEP = {3.0: "bar_button_ic2#threshold=3.0", 4.0: "bar_button_ic2", 5.0: "bar_button_ic2#threshold=5.0",
         8.0: "bar_button_ic3#threshold=8.0", 9.0: "bar_button_ic3#threshold=9.0", 12.0: "bar_button_ic3",
         15.0: "bar_button_ic3#threshold=15.0"}


def all_jobs() -> list[str]:
    """Every job of the full set, longest first (better packing on a small pool)."""
    keys = list(NOMINAL) + list(COMPARE)
    for v in VARIANTS.values():
        keys += v
    keys += list(FREE_TWINS.values()) + list(SWEEP.values())
    seen, out = set(), []
    for k in keys:
        if k not in seen:
            seen.add(k)
            out.append(k)
    return out


def parse_key(key: str) -> tuple[str, dict]:
    """``NAME[@CONTROLLER][#VAR=VALUE]`` -> (experiment name, kwargs): ``controller`` and
    ``seed`` for ``Experiment.with_options``, ``world``, ``world_overrides``,
    ``controller_overrides`` for ``run_harness`` (module docstring).

    Raises:
        ValueError: an unknown variant name.
    """
    name, _, var = key.partition("#")
    name, _, ctl = name.partition("@")
    kw: dict = {}
    if ctl:
        kw["controller"] = ctl
        if ctl == "motor_pd":  # the loader refuses motor PD's bring-up set at 0.25 x (no K_PJ term holds
            # s1 against gravity: lambda_min < 0); 0.5 x passes. Nominal gains unchanged.
            kw["controller_overrides"] = {"gains": {"initial_scale": MOTOR_PD_INITIAL_SCALE}}
    if var:
        k, _, v = var.partition("=")
        if k == "threshold":
            kw["controller_overrides"] = {"trigger": {"force_threshold": float(v)}}
        elif k == "seed":
            kw["seed"] = int(v)
        elif k == "press_force":
            kw["world_overrides"] = {"button": {"press_force": float(v)}}
        elif k == "world":
            kw["world"] = v
        elif k == "contact":  # diagnostics only
            x = [float(y) for y in v.split(":")]
            h = len(x) // 2
            kw["controller_overrides"] = {"trigger": {"K_PJ_contact": [], "contact": {"K_PM": x[:h], "K_PJ": x[h:]}}}
        elif k == "accel_source":  # diagnostics only
            kw["controller_overrides"] = {"esp": {"accel_source": v}}
        else:
            raise ValueError(f"job {key!r}: unknown variant {k!r} (threshold, seed, press_force, world, "
                             f"contact, accel_source)")
    return name, kw


def run_job(key: str, out_root: Path | str, duration: float | None = None, figures: bool = False) -> dict:
    """Run one job with the in-process harness into ``out_root/KEY/`` (``task`` metric set
    always included, ``job`` = key added); ``duration`` (s) overrides the experiment's.
    Returns its metrics; raises what ``load_experiment`` / ``run_harness`` raise."""
    from umvic_ros.experiments.config import load_experiment
    from umvic_ros.experiments.harness import run_harness

    name, kw = parse_key(key)
    exp = load_experiment(name).with_options(controller=kw.pop("controller", None), duration=duration,
                                              seed=kw.pop("seed", None))
    if "task" not in exp.metrics:  # the table needs the task metric set (phri_slow.yaml lacks it)
        exp = replace(exp, metrics=exp.metrics + ("task",))
    res = run_harness(exp, Path(out_root) / key, figures=figures, **kw)
    res.metrics["job"] = key
    (Path(out_root) / key / "metrics.json").write_text(json.dumps(res.metrics, indent=1, allow_nan=False))
    return res.metrics


def _worker(args) -> tuple[str, float, str | None]:
    key, out_root, duration, figures = args
    t0 = time.monotonic()
    try:
        run_job(key, out_root, duration, figures)
        err = None
    except Exception as e:  # reported, the rest of the set goes on
        err = f"{type(e).__name__}: {e}"
    return key, time.monotonic() - t0, err


def run_jobs(keys: Iterable[str], out_root: Path | str, *, workers: int = 2, duration: float | None = None,
             figures_for: Iterable[str] = (), log=print) -> dict[str, dict]:
    """Run jobs on a pool of ``workers`` processes (fork; each job a separate in-process
    harness); ``figures_for``: the keys whose figures are drawn. Logs one line per finished job,
    ``[k/N] KEY  wall s  (elapsed, ETA)`` (ETA: the mean elapsed time per finished job times the
    jobs left, experiments/progress.py). Returns key -> {wall_s, error} (error: None, or the
    exception text: a failed job does not stop the others)."""
    import multiprocessing as mp

    from umvic_ros.experiments.progress import Progress, duration_text

    keys = list(keys)
    figs = set(figures_for)
    args = [(k, str(out_root), duration, k in figs) for k in keys]
    out: dict[str, dict] = {}
    progress = Progress(len(keys), every_s=0.0)

    def done(key: str, wall: float, err: str | None) -> None:
        out[key] = {"wall_s": round(wall, 2), "error": err}
        k = len(out)
        log(f"  [{k}/{len(keys)}] {key}  {wall:.1f} s  (elapsed {duration_text(progress.now() - progress.t0)}, "
            f"ETA {duration_text(progress.jobs_eta_s(k))})" + (f"  FAILED {err}" if err else ""))

    if workers <= 1:
        for key, wall, err in map(_worker, args):
            done(key, wall, err)
        return out
    ctx = mp.get_context("fork" if os.name == "posix" else "spawn")
    with ctx.Pool(workers, maxtasksperchild=4) as pool:
        for key, wall, err in pool.imap_unordered(_worker, args):
            done(key, wall, err)
    return out


def read_metrics(out_root: Path | str) -> dict[str, dict]:
    """key -> metrics.json of every finished job under ``out_root`` (``out_root/KEY/``);
    unreadable files are skipped."""
    out = {}
    for p in sorted(Path(out_root).glob("*/metrics.json")):
        try:
            out[p.parent.name] = json.loads(p.read_text())
        except ValueError:
            continue
    return out


def _holds(m: Mapping | None) -> bool | None:
    cl = (m or {}).get("claims") or []
    return cl[0]["holds"] if cl else None


def free_twin_peak(out_root: Path | str, twin_key: str, t_c: float | None) -> float | None:
    """Peak |law torque| (Nm) of w1 in the free-world twin's ``TAU_FILE`` over the bar run's
    impact window [t_c, t_c + ``IMPACT_WINDOW_S``]; None without t_c, the file or samples."""
    from umvic_ros.experiments.harness import TAU_FILE

    p = Path(out_root) / twin_key / TAU_FILE
    if t_c is None or not p.is_file():
        return None
    z = np.load(p)
    joints = [str(j) for j in z["joints"]]
    pk = impact_window(z["stamp"], z["tau_law"][:, joints.index(WRIST)][:, None], t_c)
    return None if pk is None else float(pk[0])


def evaluate(metrics: Mapping[str, dict], out_root: Path | str) -> dict[str, dict]:
    """The robustness results (module docstring): claim id -> {base, base_holds, variants:
    [{job, holds, measured}], flips: [jobs whose outcome differs], missing: [jobs not run],
    free_world (impact claims): {job, window_s, peak_cmd_w1_bar_Nm, peak_cmd_w1_free_Nm,
    impact_excess_Nm}}, plus ``threshold_sweep``: {rows: [{force_threshold_N, job, passed_bar,
    button_pressed, peak_contact_force_N}]}."""
    from umvic_ros.experiments.claims import TABLE

    res: dict[str, dict] = {}
    for cid, keys in VARIANTS.items():
        base = TABLE[cid][2][0]
        h0 = _holds(metrics.get(base))
        rows, flips, missing = [], [], []
        for k in keys:
            m = metrics.get(k)
            if m is None:
                missing.append(k)
                continue
            h = _holds(m)
            cl = (m.get("claims") or [{}])[0]
            rows.append({"job": k, "holds": h, "measured": cl.get("measured")})
            if h0 is not None and h is not None and h != h0:
                flips.append(k)
        res[cid] = {"base": base, "base_holds": h0, "variants": rows, "flips": flips, "missing": missing}
    for cid, twin in FREE_TWINS.items():
        base = TABLE[cid][2][0]
        m = metrics.get(base) or {}
        t_c = m.get("first_contact_time_s")
        pk = ((m.get("impact") or {}).get("peak_cmd_Nm") or {}).get(WRIST)
        free = free_twin_peak(out_root, twin, t_c)
        res.setdefault(cid, {})["free_world"] = {
            "job": twin, "window_s": [t_c, None if t_c is None else t_c + IMPACT_WINDOW_S],
            "peak_cmd_w1_bar_Nm": pk, "peak_cmd_w1_free_Nm": free,
            "impact_excess_Nm": (pk - free) if (pk is not None and free is not None) else None}
    sweep = []
    for thr, key in sorted(SWEEP.items()):
        m = metrics.get(key)
        sweep.append({"force_threshold_N": thr, "job": key,
                      "passed_bar": (m or {}).get("passed_bar"), "button_pressed": (m or {}).get("button_pressed"),
                      "peak_contact_force_N": (m or {}).get("peak_contact_force_N")})
    res["threshold_sweep"] = {"rows": sweep}
    return res
