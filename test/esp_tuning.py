"""ESP closed-loop runs on the reference plant (test/plant.py): helpers for test_esp.py and the
free-motion tuning of config/controllers/esp.yaml. Not a test module (no test_ prefix).

    cd /work/main && .venv/bin/python test/esp_tuning.py --speed slow --seconds 20
    .venv/bin/python test/esp_tuning.py --speed fast --seconds 10 --set K_P=1.0 ...

Reference (the UMVIC tracking runs' shape): s1 and e1 sinusoids with a C^4 envelope that starts
at rest at the start pose, w1 ramped to a constant offset (C^4 smoothstep); the other joints
hold. |g_s1(q_d)| is checked <= 40 Nm along the whole run. The node's clamp is applied:
np.clip(tau, -tau_max, tau_max), and saturated samples are counted per joint.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from plant import SpongPlant  # noqa: E402

from umvic_ros.control.interface import MeasuredState, Reference
from umvic_ros.params import build_controller  # noqa: E402
from umvic_ros.model import ArmModel  # noqa: E402

#: start pose (rad): |g_s1| <= 40 Nm over the references below
Q0 = np.array([0.0, -0.7, 0.0, 1.7, 0.0, 0.6, 0.0])
#: per speed: (amplitude s1, e1 [rad], frequency [Hz], w1 ramp [rad], envelope/ramp time [s])
SPEEDS = {"slow": (0.25, 0.35, 0.1, 0.4, 3.0), "fast": (0.25, 0.35, 0.4, 0.4, 2.0)}

_S9 = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_S9D = [_S9.deriv(k) for k in range(5)]


def smooth9(x: float) -> np.ndarray:
    """C^4 smoothstep (9th order) and its derivatives 0..4 w.r.t. x, clamped outside [0, 1]."""
    if x <= 0.0:
        return np.zeros(5)
    if x >= 1.0:
        return np.array([1.0, 0, 0, 0, 0])
    return np.array([p(x) for p in _S9D])


class SinusoidRamp:
    """q_d(t) = q0 + env(t) A sin(w t) on s1, e1; q0 + R smooth9(t / T) on w1; derivatives to 4."""

    def __init__(self, q0, amp_s1, amp_e1, f_hz, ramp_w1, T, t0=0.0):
        self.q0 = np.array(q0, dtype=float)
        self.A = np.zeros(7)
        self.A[1], self.A[3] = amp_s1, amp_e1
        self.w = 2 * np.pi * f_hz
        self.R = np.zeros(7)
        self.R[5] = ramp_w1
        self.T, self.t0 = T, t0

    def sample(self, t: float) -> Reference:
        tau = t - self.t0
        e = smooth9(tau / self.T) / self.T ** np.arange(5)  # env and its time derivatives
        wt = self.w * tau
        s = np.array([np.sin(wt + k * np.pi / 2) * self.w**k for k in range(5)])  # sin^(k)
        binom = [[1], [1, 1], [1, 2, 1], [1, 3, 3, 1], [1, 4, 6, 4, 1]]
        d = [sum(binom[k][j] * e[j] * s[k - j] for j in range(k + 1)) for k in range(5)]
        out = [self.A * d[k] + self.R * e[k] for k in range(5)]
        out[0] = out[0] + self.q0
        return Reference(*out)


def make_reference(speed: str, q0=Q0) -> SinusoidRamp:
    a1, a2, f, r, T = SPEEDS[speed]
    return SinusoidRamp(q0, a1, a2, f, r, T)


class Sensors:
    """Noise + quantisation as a world's ``sensors`` section (config/worlds/free.yaml): std of
    Gaussian noise and quantisation step per signal q, dq, theta, dtheta; seeded."""

    def __init__(self, noise: dict, quantisation: dict, seed: int = 0):
        self.noise, self.quant = noise, quantisation
        self.rng = np.random.default_rng(seed)

    @classmethod
    def from_world(cls, world: str = "free", seed: int = 0) -> "Sensors":
        import yaml

        from umvic_ros.paths import config_path

        with open(config_path("worlds", f"{world}.yaml")) as f:
            s = yaml.safe_load(f)["sensors"]
        return cls(s["noise"], s["quantisation"], seed)

    def measure(self, x):
        out = []
        for k in ("q", "dq", "theta", "dtheta"):
            v = getattr(x, k).copy()
            if self.noise.get(k, 0.0) > 0.0:
                v += self.rng.normal(scale=self.noise[k], size=v.shape)
            if self.quant.get(k, 0.0) > 0.0:
                v = np.round(v / self.quant[k]) * self.quant[k]
            out.append(v)
        return MeasuredState(*out)


def world_start_pose(model, world: str = "free") -> np.ndarray:
    import yaml

    from umvic_ros.paths import config_path

    with open(config_path("worlds", f"{world}.yaml")) as f:
        sp = yaml.safe_load(f)["start_pose"]
    return np.array([sp[j] for j in model.joint_names], dtype=float)


def config_reference(model, q0, period_scale: float = 1.0):
    """The shipped trajectory of config/umvic.yaml (homing, settle, s1/e1 sinusoids, w1 ramp),
    started at q0; ``period_scale`` < 1 makes it faster (periods and ramp durations scaled)."""
    import yaml

    from umvic_ros.params import load_config
    from umvic_ros.control.trajectory import make_trajectory
    from umvic_ros.paths import config_path

    with open(config_path("umvic.yaml")) as f:
        data = yaml.safe_load(f)
    p = data["umvic_controller"]["ros__parameters"]
    tr = p["trajectory"]
    tr["period"] = [v * period_scale for v in tr["period"]]
    tr["ramp_duration"] = [v * period_scale for v in tr["ramp_duration"]]
    cfg = load_config(p, model)
    return make_trajectory(cfg.trajectory, cfg.model, q0, 0.0, check="homing")


def run(model, ctrl, ref, seconds, plant=None, x0=None, clamp=True, dt=5e-4, substeps=2, keep=(), sensors=None):
    """Lockstep closed loop. Returns dict: err (steps x n), tau, sat counts, step times, records."""
    plant = plant or SpongPlant(model, dt=dt, substeps=substeps)
    x = x0 if x0 is not None else plant.at_rest(ref.sample(0.0).q)
    meas = sensors.measure if sensors is not None else (lambda y: y.measured())
    N = int(round(seconds / plant.dt))
    n = model.n
    err = np.zeros((N, n))
    taus = np.zeros((N, n))
    sat = np.zeros(n, dtype=int)
    times = np.zeros(N)
    rec = {k: [] for k in keep}
    tmax = model.sea.tau_max
    ctrl.reset(0.0, meas(x))
    gs1 = 0.0
    for k in range(N):
        t = k * plant.dt
        r = ref.sample(t)
        gs1 = max(gs1, abs(model.gravity(r.q)[1])) if k % 50 == 0 else gs1
        c0 = time.perf_counter()
        out = ctrl.step(t, meas(x), r)
        times[k] = time.perf_counter() - c0
        tau = out.tau
        if clamp:
            sat += np.abs(tau) > tmax
            tau = np.clip(tau, -tmax, tmax)
        taus[k] = tau
        err[k] = x.q - r.q  # true link position
        for key in keep:
            v = out.record[key]
            rec[key].append(np.copy(v))
        if not np.all(np.isfinite(tau)) or np.abs(err[k]).max() > 2.0:
            raise FloatingPointError(f"diverged at t = {t:.3f}: err {err[k]}")
        x = plant.step(x, tau)
    return {"err": err, "tau": taus, "sat": sat, "times": times, "rec": {k: np.array(v) for k, v in rec.items()},
            "x": x, "gs1_max": gs1, "dt": plant.dt}


def summary(res, skip=0.0):
    i0 = int(skip / res["dt"])
    e = res["err"][i0:]
    rms = np.sqrt(np.mean(e**2, axis=0))
    return rms, np.abs(e).max(axis=0)


def timing(model, params, states, refs, repeats: int = 5):
    """Step time (us) of ``esp`` on replayed (state, reference) pairs: p50/p99/max of the best of
    ``repeats`` passes (the least disturbed by other load). Not a timed test: prints figures."""
    best = None
    for _ in range(repeats):
        ctrl = build_controller("esp", model, params)
        ctrl.reset(0.0, states[0])
        us = np.zeros(len(states))
        for k, (st, r) in enumerate(zip(states, refs)):
            c0 = time.perf_counter()
            ctrl.step(k * 5e-4, st, r)
            us[k] = (time.perf_counter() - c0) * 1e6
        if best is None or np.percentile(us, 50) < np.percentile(best, 50):
            best = us
    return {"p50": float(np.percentile(best, 50)), "p99": float(np.percentile(best, 99)), "max": float(best.max())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--traj", choices=("config", "test"), default="config",
                    help="config: config/umvic.yaml's trajectory from the free world's start pose; test: SinusoidRamp")
    ap.add_argument("--speed", choices=sorted(SPEEDS), default="slow",
                    help="slow: as configured; fast: periods and ramp durations x --fast-scale")
    ap.add_argument("--fast-scale", type=float, default=0.4)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--skip", type=float, default=0.0, help="s excluded from the RMS (e.g. the homing move)")
    ap.add_argument("--sensors", choices=("ideal", "free"), default="free", help="free: config/worlds/free.yaml noise")
    ap.add_argument("--substeps", type=int, default=2)
    ap.add_argument("--set", nargs="*", default=[], help="esp KEY=VALUE (per-joint scale factor for K_P/K_D/D_q)")
    ap.add_argument("--timing", type=int, default=0, help="after the run: time N replayed steps (5 passes)")
    args = ap.parse_args(argv)
    model = ArmModel()
    from umvic_ros.control.esp import EspConfig

    base = EspConfig(model, {})
    esp = {}
    for kv in args.set:
        k, v = kv.split("=")
        if k in ("K_P", "K_D", "D_q"):
            f = [float(x) for x in v.split(",")]
            esp[k] = (getattr(base, k) * (np.array(f) if len(f) > 1 else f[0])).tolist()
        elif v in ("true", "false"):
            esp[k] = v == "true"
        else:
            try:
                esp[k] = float(v)
            except ValueError:
                esp[k] = v
    ctrl = build_controller("esp", model, {"esp": esp})
    if args.traj == "config":
        q0 = world_start_pose(model)
        ref = config_reference(model, q0, 1.0 if args.speed == "slow" else args.fast_scale)
    else:
        ref = make_reference(args.speed)
    sensors = Sensors.from_world("free") if args.sensors == "free" else None
    states, refs = [], []
    if args.timing:
        class _Rec:  # record the (state, reference) pairs the controller saw
            def __init__(self, c):
                self.c = c

            def reset(self, t, st):
                self.c.reset(t, st)

            def step(self, t, st, r):
                if len(states) < args.timing:
                    states.append(st)
                    refs.append(Reference(*(np.copy(getattr(r, k)) for k in ("q", "dq", "ddq", "d3q", "d4q"))))
                return self.c.step(t, st, r)

        ctrl = _Rec(ctrl)
    res = run(model, ctrl, ref, args.seconds, substeps=args.substeps, sensors=sensors)
    rms, mx = summary(res, skip=args.skip)
    us = res["times"] * 1e6
    names = model.joint_names
    dtau = np.sqrt(np.mean(np.diff(res["tau"], axis=0) ** 2, axis=0))
    print(f"esp traj={args.traj} {args.speed} {args.seconds:g}s sensors={args.sensors} skip={args.skip:g}s "
          f"set={args.set}  max|g_s1(q_d)| = {res['gs1_max']:.1f} Nm")
    print("  rms err [rad]: " + " ".join(f"{j[5:]}={v:.2e}" for j, v in zip(names, rms)))
    print("  max err [rad]: " + " ".join(f"{j[5:]}={v:.2e}" for j, v in zip(names, mx)))
    print(f"  saturated samples: {res['sat'].tolist()} of {len(us)}; max|tau| "
          f"{np.abs(res['tau']).max(axis=0).round(1).tolist()}")
    print(f"  rms dtau/step [Nm]: {dtau.round(3).tolist()}")
    print(f"  step time in the run p50 {np.percentile(us, 50):.0f} us  p99 {np.percentile(us, 99):.0f} us")
    if args.timing:
        for label, p in (("model", {"esp": esp}), ("filtered", {"esp": {**esp, "accel_source": "filtered"}})):
            tm = timing(model, p, states, refs)
            print(f"  replayed {len(states)} steps, accel_source={label}: step_us p50 {tm['p50']:.1f} "
                  f"p99 {tm['p99']:.1f} max {tm['max']:.0f}")


if __name__ == "__main__":
    main()
