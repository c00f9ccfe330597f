"""Guards + limiter (the per-state glue around the law): numpy as in runtime/ now, plain Python
floats, numba; per call us (median of interleaved rounds, one process) and bit-identity."""
import time, math, sys, numpy as np
from umvic_ros.model import ArmModel
from umvic_ros.runtime.inputs import Bounds, guard_state
from umvic_ros.runtime.safety import TorqueLimiter
m = ArmModel(); n = m.n
b = Bounds(m.q_min - 0.1, m.q_max + 0.1, 1.5 * np.asarray(m.dq_max), 2.0 * np.asarray(m.sea.tau_max) / np.asarray(m.sea.K))
rng = np.random.default_rng(0)
q = 0.5 * (m.q_min + m.q_max); dq = rng.normal(0, .1, n); th = q + 1e-3
lim = np.asarray(m.sea.tau_max, float)
count = lambda *a: None
def g_numpy(): return guard_state(q, dq, th, b, m.joint_names, count, (1.5, 2.0))
lo, hi, vl, dl = (x.tolist() for x in (b.q_lo, b.q_hi, b.vlim, b.dlim))
def g_py():
    ql, dql, tl = q.tolist(), dq.tolist(), th.tolist()
    for i in range(n):
        x = ql[i]
        if x < lo[i] or x > hi[i] or abs(dql[i]) > vl[i] or abs(tl[i] - x) > dl[i]:
            return "bad"
    return None
import numba
@numba.njit(cache=True)
def _g(q, dq, th, lo, hi, vl, dl):
    for i in range(q.shape[0]):
        if q[i] < lo[i] or q[i] > hi[i]: return 1
    for i in range(q.shape[0]):
        if abs(dq[i]) > vl[i]: return 2
    for i in range(q.shape[0]):
        if abs(th[i] - q[i]) > dl[i]: return 3
    return 0
def g_nb(): return _g(q, dq, th, b.q_lo, b.q_hi, b.vlim, b.dlim)
L = TorqueLimiter(lim, 2000.0, 5e-4); L.tau_prev = np.zeros(n)
tau = rng.normal(0, 20, n)
def l_numpy():
    L.tau_prev[:] = 0.0
    return L.limit(tau, 5e-4)
@numba.njit(cache=True)
def _lim(tau, lim, prev, step, out):
    sat = 0; rl = 0
    for i in range(tau.shape[0]):
        x = tau[i]
        c = x
        if c < -lim[i]: c = -lim[i]
        if c > lim[i]: c = lim[i]
        if c != x: sat = 1
        lo = prev[i] - step; hi = prev[i] + step
        r = c
        if r < lo: r = lo
        if r > hi: r = hi
        if r != c: rl = 1
        if r < -lim[i]: r = -lim[i]
        if r > lim[i]: r = lim[i]
        out[i] = r
    return sat * 2 + rl
out = np.empty(n); prev = np.zeros(n)
def l_nb():
    _lim(tau, lim, prev, 2000.0 * 5e-4, out); return out
limL, nlimL = lim.tolist(), (-lim).tolist()
def l_py():
    st = 1.0; p = [0.0] * n; res = []
    for i, x in enumerate(tau.tolist()):
        c = min(max(x, nlimL[i]), limL[i]); r = min(max(c, p[i] - st), p[i] + st); res.append(min(max(r, nlimL[i]), limL[i]))
    return res
g_nb(); l_nb()
assert np.array_equal(l_numpy(), l_nb()) and np.array_equal(l_numpy(), np.array(l_py()))
fns = {"guards numpy (runtime now)": g_numpy, "guards python floats": g_py, "guards numba": g_nb,
       "limit numpy (runtime now)": l_numpy, "limit python floats": l_py, "limit numba": l_nb}
res = {k: [] for k in fns}
N = 3000
for r in range(7):
    for k, f in fns.items():
        t0 = time.perf_counter_ns()
        for _ in range(N): f()
        res[k].append((time.perf_counter_ns() - t0) / N / 1e3)
for k, v in res.items():
    print(f"{k:30s} {np.median(v):6.2f} us")
t0 = time.perf_counter(); import importlib; print("numba", numba.__version__)
