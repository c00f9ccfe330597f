"""What the simulated robot measures, with configurable noise and quantisation.

Signals (world file section ``sensors``; std of zero-mean Gaussian noise in ``noise``, a step
in ``quantisation``; 0 = off; one seeded ``numpy.random.Generator`` per simulator):

- link q, q' and motor th, th' (the paper's theta is the motor angle referred to the link side);
- tau_s = K (th - q): what Baxter's SEA deflection sensors measure (no D term: a deflection
  sensor cannot see the flexure's damping force);
- a hand wrench (force, torque at the ``left_hand`` origin, ``base`` axes), from one of
  ``wrench_source``:
    ``joint_torque_estimate`` (default in every world): Baxter has no wrist F/T sensor; its
      endpoint wrench is estimated from the joint torques. Here, as on Baxter, from the
      *measured* signals and the *nominal* model only:  tau_e_hat = g_model(q_meas) - tau_s_meas
      (the link equation at rest, paper eq. 1, with M q'' + C q' neglected), then
      w = argmin |J_hand^T w - tau_e_hat| (damped least squares, ``wrench_dls_damping``).
      It sees contact anywhere on the arm (the bar hits the forearm or wrist), mapped as if at
      the hand, and it also shows unmodelled dynamics and payload as "force" during motion;
      ``tare_wrench()`` removes a constant offset. It is the default because the paper's
      trigger acted on Baxter's endpoint wrench, which is exactly this estimate.
    ``hand_ft``: an ideal F/T sensor between wrist and hand (contact forces on the hand body
      only, plus noise): it never sees forearm contact. For ablations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_SIGNALS = ("q", "dq", "theta", "dtheta", "tau_s", "force", "torque")


@dataclass
class Sensors:
    """One sample of what the robot measures (model joint order).

    ``SeaArmSim.sensors()`` returns fresh arrays (views into one fresh buffer per sample);
    ``SeaArmSim.sensors(fresh=False)`` returns one preallocated ``Sensors`` whose arrays the
    next call overwrites (copy what you keep)."""

    time: float
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    tau_s: np.ndarray  # K (th - q), as Baxter's SEA deflection sensors measure
    wrench: np.ndarray  # (6,) force (N), torque (Nm) at the hand, base axes, tared
    #: the five state signals as one (5 n,) buffer in ``STATE_BLOCKS`` order (q, theta, dq,
    #: dtheta, tau_s), of which q ... tau_s are views (None: built from separate arrays)
    block: np.ndarray | None = None

    def measured_state(self):
        """As ``umvic_ros.control.interface.MeasuredState`` (imported lazily)."""
        from umvic_ros.control.interface import MeasuredState

        return MeasuredState(self.q, self.dq, self.theta, self.dtheta, self.wrench)


#: Order of the simulator's internal state buffer, as blocks of n: q, theta, dq, dtheta, tau_s
#: (positions and velocities are then two contiguous copies out of MuJoCo's qpos/qvel). The
#: noise stream and the world file keep the signal order q, dq, theta, dtheta, tau_s.
STATE_BLOCKS = (0, 2, 1, 3, 4)


class Quantiser:
    """In-place x <- round(x / step) * step on the entries with step > 0 of a bound buffer.

    A contiguous run of quantised entries (the worlds quantise q and theta, adjacent in the
    internal order) takes three in-place ufuncs on a view; any other pattern a boolean mask.
    """

    def __init__(self, step: np.ndarray, buf: np.ndarray):
        """Args: step: quantisation step per entry of ``buf`` (0: not quantised); buf: the
        buffer quantised in place by each call."""
        mask = step > 0
        idx = np.flatnonzero(mask)
        self._view = self._mask = None
        if idx.size and idx[-1] - idx[0] + 1 == idx.size:
            self._view = buf[idx[0]: idx[-1] + 1]
            self._step = step[idx[0]: idx[-1] + 1].copy()
        elif idx.size:
            self._buf, self._mask, self._step = buf, mask, step[mask]

    def __call__(self) -> None:
        v = self._view
        if v is not None:  # np.rint is np.round's decimals=0 kernel, without its Python wrapper
            np.divide(v, self._step, v)
            np.rint(v, v)
            np.multiply(v, self._step, v)
        elif self._mask is not None:
            x, mask = self._buf, self._mask
            x[mask] = np.round(x[mask] / self._step) * self._step


class SensorModel:
    """Noise + quantisation of each signal, from a world's ``sensors`` section.

    Per sample (one ``SeaArmSim.sensors()`` call): x <- x + std * z, then quantisation, for the
    stacked state (q, dq, theta, dtheta, tau_s) and, separately, the (force, torque) wrench.
    z are standard normal draws in the fixed order "5 n state values, then 6 wrench values"
    (a group with all std = 0 draws nothing), so the random stream (and hence a run) depends
    only on the seed and the number of samples. The draws are taken ``BLOCK`` samples at a
    time from the generator (numpy's Generator gives the same numbers for one draw of k m
    values as for m draws of k, so this is the stream of drawing per sample), pre-scaled by
    std and permuted into the simulator's internal order once per block.
    """

    BLOCK = 256  # samples per generator call

    def __init__(self, cfg: dict, rng: np.random.Generator, n: int):
        """Args: cfg: the world's ``sensors`` section (``noise``, ``quantisation`` tables by
        signal); rng: the simulator's generator; n: joints. Raises ValueError for an unknown
        signal or a negative or non-finite value."""
        self.rng = rng
        for table, what in ((cfg["noise"], "noise"), (cfg["quantisation"], "quantisation")):
            unknown = set(table) - set(_SIGNALS)
            if unknown:
                raise ValueError(f"sensors.{what}: unknown signals {sorted(unknown)}")
            for k, v in table.items():
                v = float(v)
                if not np.isfinite(v) or v < 0:
                    raise ValueError(f"sensors.{what}.{k} must be finite and >= 0, got {v}")

        def vec(table, keys, sizes):
            return np.concatenate([np.full(sz, float(table.get(k, 0.0))) for k, sz in zip(keys, sizes)])

        sk, ss = _SIGNALS[:5], [n] * 5
        wk, ws = _SIGNALS[5:], [3, 3]
        self.n = n
        #: internal (buffer) index i holds signal-order entry perm[i]
        self.perm = np.concatenate([np.arange(b * n, (b + 1) * n) for b in STATE_BLOCKS])
        std_s = vec(cfg["noise"], sk, ss)
        self.state_step = vec(cfg["quantisation"], sk, ss)[self.perm]  # internal order
        std_w = vec(cfg["noise"], wk, ws)
        self.wrench_step = vec(cfg["quantisation"], wk, ws)
        self._std_s = std_s if std_s.any() else None
        self._std_w = std_w if std_w.any() else None
        self._width = (5 * n if self._std_s is not None else 0) + (6 if self._std_w is not None else 0)
        self._zs = self._zw = None
        self._k = self.BLOCK

    def _refill(self) -> None:
        z = self.rng.standard_normal((self.BLOCK, self._width))
        ns = 0
        if self._std_s is not None:
            ns = 5 * self.n
            self._zs = np.ascontiguousarray((z[:, :ns] * self._std_s)[:, self.perm])
        if self._std_w is not None:
            self._zw = z[:, ns:] * self._std_w
        self._k = 0

    def next_noise(self):
        """(state noise in internal order or None, wrench noise or None) of the next sample."""
        if not self._width:
            return None, None
        k = self._k
        if k == self.BLOCK:
            self._refill()
            k = 0
        self._k = k + 1
        zs, zw = self._zs, self._zw
        return (zs[k] if zs is not None else None), (zw[k] if zw is not None else None)


class WrenchSolver:
    """w minimising |J^T w - tau|^2 + lam2 |w|^2, i.e. w = (J J^T + lam2 I)^-1 J tau (Cholesky)."""

    def __init__(self, lam2: float):
        """Args: lam2: the damping lambda^2 (>= 0, ``sensors.wrench_dls_damping``); ValueError
        otherwise."""
        if not (np.isfinite(lam2) and lam2 >= 0):
            raise ValueError(f"sensors.wrench_dls_damping must be >= 0, got {lam2}")
        import mujoco

        self._L = lam2 * np.eye(6)
        self._A = np.zeros((6, 6))
        self._b = np.zeros(6)
        self._factor, self._solve = mujoco.mju_cholFactor, mujoco.mju_cholSolve

    def factor(self, J: np.ndarray) -> None:
        """Factor J J^T + lam2 I (Cholesky, kept) for ``solve_factored``."""
        self._factor_into(self._A, J)

    def solve_factored(self, out: np.ndarray, J: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """w for the J of the last ``factor`` call, written into ``out`` (6,); returns ``out``."""
        np.matmul(J, tau, self._b)
        self._solve(out, self._A, self._b)
        return out

    def _factor_into(self, A: np.ndarray, J: np.ndarray) -> None:
        np.matmul(J, J.T, A)
        np.add(A, self._L, A)
        self._factor(A, 0.0)

    def __call__(self, J: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """w as a fresh array (leaves the factor kept for ``solve_factored`` alone)."""
        A, w = np.empty((6, 6)), np.zeros(6)
        self._factor_into(A, J)
        self._solve(w, A, J @ tau)
        return w
