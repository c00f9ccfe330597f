"""Where the tail of ``umvic_bench step``'s ``step_us`` comes from: per-step times, per 100-step block.

    python tools/step_tail.py [--passes 7] [--n 4000]

Replays the states ``umvic_bench step`` times (bench/step.py ``record_closed_loop``: the settled
closed loop, the gains ramping in from ``reset`` over the window), takes each step's minimum over
``--passes`` passes with ``prepare`` outside the timed region (``step_min_us``: the code's own
tail, without the machine's), and prints its p50 / p99, the steps above 1.6 x p50, the block
medians, the number of gain-schedule groups and whether a ramp was held (the V.C suspension),
then the mean time per step of the schedule's and the tank's parts in a block without a hold
(steps 400-1000) and in one with it (1300-1900), each the minimum over the passes (wrapped:
~0.3 us per call of the wrapper included).
"""

from __future__ import annotations

import argparse
import gc
import time

import numpy as np

from umvic_ros.bench import step as B
from umvic_ros.model import ArmModel
from umvic_ros.params import build_controller

PARTS = {"schedule": ("update", "_groups_moving", "_advance_grouped", "_decide_grouped"),
         "law": ("step", "_tank_step", "_held_rates_correction")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--passes", type=int, default=7)
    ap.add_argument("--n", type=int, default=4000)
    a = ap.parse_args()
    model, params = ArmModel(), B.default_params()
    rep = B.record_closed_loop(model, params, a.n)
    ts, st, rf = rep.t, rep.states(), rep.refs()
    ctrl = build_controller("umvic", model, params)
    B._timed_pass(ctrl, ts[:200], st[:200], rf[:200], "none")  # warm-up, as the bench
    m = np.min([B._timed_pass(ctrl, ts, st, rf, "outside") for _ in range(a.passes)], axis=0) / 1e3
    p50, p99 = np.percentile(m, 50), np.percentile(m, 99)
    print(f"step_min_us over {a.passes} passes: p50 {p50:.1f}  p99 {p99:.1f}  p99/p50 {p99 / p50:.2f}")
    slow = np.flatnonzero(m > 1.6 * p50)
    print(f"steps above 1.6 x p50: {len(slow)}: {slow.tolist()}")
    ctrl.reset(float(ts[0]), st[0])
    gs = ctrl.gains
    groups, held = [], []
    for k in range(len(ts)):
        ctrl.prepare(float(ts[k]), rf[k])
        ctrl.step(float(ts[k]), st[k], rf[k])
        groups.append(len(gs._g_s) - 1 if gs._grouped else 0)
        held.append(bool(gs.suspended.any()))
    print("block (100 steps): p50 us, groups, steps with a held ramp")
    for b in range(len(ts) // 100):
        s = slice(100 * b, 100 * b + 100)
        print(f"  {100 * b:5d}  {np.median(m[s]):6.1f}  {max(groups[s])}  {sum(held[s]):3d}")
    spent: dict[str, float] = {}

    def wrap(cls, name):
        f = getattr(cls, name)

        def w(*args, **kw):
            t0 = time.perf_counter_ns()
            r = f(*args, **kw)
            spent[name] = spent.get(name, 0) + time.perf_counter_ns() - t0
            return r
        setattr(cls, name, w)

    for n in PARTS["schedule"]:
        wrap(type(gs), n)
    for n in PARTS["law"]:
        wrap(type(ctrl), n)

    def block(k0: int, k1: int) -> dict:
        best: dict[str, float] = {}
        gc.disable()
        for _ in range(a.passes):
            ctrl.reset(float(ts[0]), st[0])
            for k in range(k1):
                if k == k0:
                    spent.clear()
                ctrl.prepare(float(ts[k]), rf[k])
                ctrl.step(float(ts[k]), st[k], rf[k])
            for n, v in spent.items():
                best[n] = min(best.get(n, float("inf")), v / (k1 - k0) / 1e3)
        gc.enable()
        return best

    free, hold = block(400, 1000), block(1300, 1900)
    print("part, us per step: steps 400-1000 (no hold) / 1300-1900 (held)")
    for n in PARTS["law"] + PARTS["schedule"]:
        print(f"  {n:24s} {free.get(n, 0.0):6.1f} / {hold.get(n, 0.0):6.1f}")


if __name__ == "__main__":
    main()
