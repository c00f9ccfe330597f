"""Validation of UMVIC gain sets (paper eqs. 29, 31; design note section 5).

Refused (``GainError``, naming the joint and the numbers): non-finite gains, K_PM <= 0,
K_PJ <= 0 for a nominal set (V of eq. 13 must be positive definite; a contact set may use
K_PJ = 0), K_DM < 0, K_DJ < 0; and, for the conversions where the arm holds at
(I + K_PM K^-1)(g(q) - g(q_d)) = (K_PM + K_PJ) q_E ("simplified", a_v1 at all times, eq. 9; also
"full_model" and motor_pd with K_PJ = 0), a hold equilibrium that is not stable somewhere in the
workspace: with ``c = (K_PM + K_PJ) / (1 + K_PM / K)`` per joint, the quasi-static stiffness of
the closed loop about a rest pose q is ``diag(c) + G(q)`` (G = dg/dq). It must be positive
definite at every pose of the joint box: that is NECESSARY (otherwise the hold at such a q_d is
a saddle) and, over the convex joint box, SUFFICIENT for the equilibrium to be unique (the map
q -> B^-1 [(K_PM+K_PJ) q_E - B (g(q) - g(q_d))], B = I + K_PM K^-1, has a symmetric negative
definite Jacobian there, so it is injective). Checked on a cached set of poses (a 3-level grid
of every joint's range plus random poses, ``gravity_gradient_samples``).

Warned (``GainReport.warnings``), not refused:
* the paper's band (29) ``0.5 (T_M + T_M^T) > 0``, per joint ``4 K K_PM > (K_PJ - K)^2`` (for
  "switching" and "simplified"), or (31) with T_ML, ``4 K (K_PM + K) > (K_PJ - K)^2`` (for the
  linear-K alternative (30), conversion "linear_c0"): SUFFICIENT conditions of the switching
  law's GAS proof, stricter than needed (det T_M = K (K_PM + K_PJ) > 0 already gives the
  trivial solution of T_M x = 0);
* the per-joint Gershgorin bound ``c_i > max_q (-G_ii(q) + sum_{j != i} |G_ij(q)|)`` (max over
  the samples): where it holds for every joint, diag(c) + G(q) > 0 follows joint by joint with
  a margin; where it fails, the verdict rests on the sampled eigenvalue test alone, which is
  not a proof between samples (how close the samples come: docs/decisions/gain-validation.md).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from umvic_ros.control.gains.gainset import DJ, DM, GAIN_NAMES, PJ, PM, GainError, GainSet

#: conversions (the umvic.conversion option) and which equilibrium / band check applies
HOLD_EQUILIBRIUM_MODES = ("simplified", "full_model")
BAND_T_M_MODES = ("switching", "simplified")
BAND_T_ML_MODES = ("linear_c0",)


# ------------------------------------------------------------------- validation
@dataclass
class GainReport:
    """Outcome of ``validate_gains`` (returned only when nothing was refused).

    label:          "nominal", "contact", ...
    conversion:     the mode checked
    warnings:       human-readable, each naming the joint and the numbers
    band:           per joint (lo, hi) of the K_PJ band of the paper's (29) or (31) at the given
                    K_PM (NaN when the mode has no band)
    c:              per joint hold stiffness (K_PM + K_PJ) / (1 + K_PM / K) (Nm/rad): the static
                    link stiffness k of ``link_stiffness`` (K_PJ = 0 for motor_pd)
    gershgorin:     per joint max_q (-G_ii + sum_{j != i} |G_ij|) over the samples (Nm/rad)
    G_norm_max:     max_q ||G(q)||_2 over the samples (Nm/rad)
    lambda_min:     min over the samples of lambda_min(diag(c) + G(q)) (Nm/rad; NaN if not checked)
    lambda_min_q:   the pose where it occurs
    """

    label: str
    conversion: str
    warnings: list[str] = field(default_factory=list)
    band: np.ndarray | None = None
    c: np.ndarray | None = None
    gershgorin: np.ndarray | None = None
    G_norm_max: float = float("nan")
    lambda_min: float = float("nan")
    lambda_min_q: np.ndarray | None = None

    def summary(self) -> dict:
        """JSON-friendly numbers."""
        f = lambda a: None if a is None else np.asarray(a).tolist()  # noqa: E731
        return {"label": self.label, "conversion": self.conversion, "warnings": list(self.warnings),
                "band": f(self.band), "c": f(self.c), "gershgorin": f(self.gershgorin),
                "G_norm_max": self.G_norm_max, "lambda_min": self.lambda_min,
                "lambda_min_q": f(self.lambda_min_q)}


@dataclass(frozen=True)
class GravityGradientSamples:
    """G(q) at a fixed set of poses in the joint box (computed once per model): q (N, n) rad,
    G (N, n, n) Nm/rad symmetrised, gershgorin (n,) per joint max_q (-G_ii + sum_{j != i}
    |G_ij|) Nm/rad, G_norm_max = max_q ||G(q)||_2 Nm/rad."""

    q: np.ndarray  # (N, n)
    G: np.ndarray  # (N, n, n), symmetrised
    gershgorin: np.ndarray  # (n,) max_q (-G_ii + sum_{j != i} |G_ij|)
    G_norm_max: float


_SAMPLES: "weakref.WeakKeyDictionary[object, GravityGradientSamples]" = weakref.WeakKeyDictionary()


def gravity_gradient_samples(model, n_random: int = 1000, seed: int = 0) -> GravityGradientSamples:
    """G(q) = dg/dq over the joint box: a 3-level grid (q_min, mid, q_max) on every joint whose
    axis moves gravity (all, for n <= 8) plus ``n_random`` uniform poses. Cached per model."""
    try:
        return _SAMPLES[model]
    except (KeyError, TypeError):
        pass
    n = model.n
    lo, hi = np.asarray(model.q_min, float), np.asarray(model.q_max, float)
    levels = np.stack([lo, 0.5 * (lo + hi), hi])  # (3, n)
    if n <= 8:
        idx = np.indices((3,) * n).reshape(n, -1).T  # (3^n, n)
        grid = levels[idx, np.arange(n)]
    else:
        grid = levels
    rng = np.random.default_rng(seed)
    qs = np.vstack([grid, lo + (hi - lo) * rng.random((n_random, n))])
    G = np.empty((len(qs), n, n))
    for k, q in enumerate(qs):
        G[k] = model.gravity_jacobian(q)
    G = 0.5 * (G + G.transpose(0, 2, 1))
    diag = np.diagonal(G, axis1=1, axis2=2)
    gersh = (np.abs(G).sum(axis=2) - np.abs(diag) - diag).max(axis=0)
    out = GravityGradientSamples(qs, G, gersh, float(np.linalg.norm(G, 2, axis=(1, 2)).max()))
    try:
        _SAMPLES[model] = out
    except TypeError:
        pass
    return out


def check_gain_values(gains: GainSet, joint_names: Sequence[str], *, label: str = "nominal",
                      allow_zero_K_PJ: bool = False, link_terms: bool = True) -> None:
    """Refuse (``GainError`` naming the set's ``label``, the gain, the joint and the value)
    non-finite gains, K_PM <= 0, K_PJ <= 0 (< 0 if ``allow_zero_K_PJ``), K_DM < 0, K_DJ < 0.
    With ``link_terms=False`` (motor_pd) K_PJ and K_DJ are unused and only need to be finite."""
    rules = [("K_PM", PM, 0.0, True), ("K_DM", DM, 0.0, False)]
    if link_terms:
        rules += [("K_PJ", PJ, 0.0, not allow_zero_K_PJ), ("K_DJ", DJ, 0.0, False)]
    a = gains.array
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        r, i = bad[0]
        raise GainError(f"{label} gains: {GAIN_NAMES[r]} of {joint_names[i]} = {a[r, i]} is not finite")
    for name, r, lo, strict in rules:
        row = a[r]
        badi = np.flatnonzero(row <= lo if strict else row < lo)
        if badi.size:
            i = int(badi[0])
            raise GainError(f"{label} gains: {name} of {joint_names[i]} = {row[i]:g}; must be "
                            f"{'>' if strict else '>='} {lo:g}")


def validate_gains(
    gains: Mapping[str, Sequence[float]] | GainSet,
    model,
    *,
    conversion: str = "simplified",
    label: str = "nominal",
    link_terms: bool = True,
    allow_zero_K_PJ: bool | None = None,
) -> GainReport:
    """Check a gain set (model order) for the given conversion; raise ``GainError`` if unsafe,
    else return the numbers and warnings (see the module docstring for which check is
    necessary and which is the paper's sufficient condition).

    conversion: "simplified" | "full_model" (hold-equilibrium check, band of T_M warned),
                "switching" (band of T_M warned), "linear_c0" (band of T_ML warned).
    link_terms: False for motor_pd (no K_PJ/K_DJ terms; hold stiffness uses K_PJ = 0).
    allow_zero_K_PJ: default False for label "nominal", True for any other label.
    Raises ``GainError`` (the refusals of the module docstring).
    """
    names = tuple(model.joint_names)
    n = model.n
    gs = GainSet.from_mapping(gains, n, names)
    if allow_zero_K_PJ is None:
        allow_zero_K_PJ = label != "nominal"
    check_gain_values(gs, names, label=label, allow_zero_K_PJ=allow_zero_K_PJ, link_terms=link_terms)
    K = np.asarray(model.sea.K, float)
    K_PM = gs.K_PM
    K_PJ = gs.K_PJ if link_terms else np.zeros(n)
    rep = GainReport(label=label, conversion=conversion)

    # the paper's sufficient band (29) / (31), per joint: |K_PJ - K| < 2 sqrt(K * X)
    if link_terms and conversion in BAND_T_M_MODES + BAND_T_ML_MODES:
        X = K_PM if conversion in BAND_T_M_MODES else K_PM + K
        w = 2.0 * np.sqrt(K * X)
        rep.band = np.stack([K - w, K + w], axis=1)
        eq = "(29) T_M: 4 K K_PM > (K_PJ - K)^2" if conversion in BAND_T_M_MODES else \
            "(31) T_ML: 4 K (K_PM + K) > (K_PJ - K)^2"
        for i in range(n):
            if not (K[i] - w[i] < K_PJ[i] < K[i] + w[i]):
                rep.warnings.append(
                    f"{label} gains: K_PJ of {names[i]} = {K_PJ[i]:g} outside the paper's sufficient band "
                    f"{eq}: {K[i] - w[i]:.1f} < K_PJ < {K[i] + w[i]:.1f} (K = {K[i]:g}, K_PM = {K_PM[i]:g}); "
                    "sufficient, not necessary: accepted")

    samples = gravity_gradient_samples(model)
    c = link_stiffness(GainSet(np.stack([K_PM, gs.K_DM, K_PJ, gs.K_DJ])), K)
    rep.c = c
    rep.gershgorin = samples.gershgorin.copy()
    rep.G_norm_max = samples.G_norm_max
    if conversion in HOLD_EQUILIBRIUM_MODES or not link_terms:
        H = samples.G.copy()
        H[:, np.arange(n), np.arange(n)] += c
        lam, vec = np.linalg.eigh(H)
        k = int(np.argmin(lam[:, 0]))
        rep.lambda_min = float(lam[k, 0])
        rep.lambda_min_q = samples.q[k].copy()
        if rep.lambda_min <= 0.0:
            i = int(np.argmax(np.abs(vec[k][:, 0])))
            raise GainError(
                f"{label} gains: the hold equilibrium (I + K_PM K^-1)(g(q) - g(q_d)) = (K_PM + K_PJ) q_E is "
                f"unstable at q = {np.round(samples.q[k], 3).tolist()}: lambda_min(diag(c) + G(q)) = "
                f"{rep.lambda_min:.2f} Nm/rad <= 0, dominated by {names[i]} with c = (K_PM + K_PJ)/(1 + K_PM/K) "
                f"= ({K_PM[i]:g} + {K_PJ[i]:g})/(1 + {K_PM[i]:g}/{K[i]:g}) = {c[i]:.2f} Nm/rad against a gravity "
                f"gradient bound of {samples.gershgorin[i]:.2f} Nm/rad (max ||G|| = {samples.G_norm_max:.2f}); "
                f"raise K_PM or K_PJ of {names[i]}")
        for i in range(n):
            if c[i] <= samples.gershgorin[i]:
                rep.warnings.append(
                    f"{label} gains: {names[i]}: c = (K_PM + K_PJ)/(1 + K_PM/K) = {c[i]:.2f} Nm/rad <= its "
                    f"Gershgorin gravity-gradient bound {samples.gershgorin[i]:.2f} Nm/rad: uniqueness of the hold "
                    f"equilibrium rests on the sampled test (min eigenvalue {rep.lambda_min:.2f} Nm/rad)")
    return rep


def contact_gain_set(nominal: GainSet, joint_index: Sequence[int], contact: Mapping[str, Sequence[float]]) -> GainSet:
    """A copy of the nominal set with the contact values at the given model joint indices:
    ``contact`` maps gain names (``GAIN_NAMES``) to one value per index (``trigger.contact``);
    a gain it leaves out keeps its nominal values. Raises ``GainError`` for an unknown gain name,
    ValueError for a wrong number of values."""
    out = nominal.copy()
    idx = np.asarray(joint_index, dtype=int)
    for g, v in contact.items():
        if g not in GAIN_NAMES:
            raise GainError(f"contact gains: unknown gain {g!r}; known: {list(GAIN_NAMES)}")
        vals = np.asarray(v, float).reshape(-1)
        if vals.shape != idx.shape:
            raise ValueError(f"contact gains: {vals.size} values of {g} for {idx.size} joints")
        out.array[GAIN_NAMES.index(g), idx] = vals
    return out


def link_stiffness(gains: GainSet, K: np.ndarray) -> np.ndarray:
    """Static link stiffness per joint of the hold with the default reference th_d = q_d +
    K^-1 g(q_d) (design note section 8), without the gravity gradient:
    k = K (K_PM + K_PJ) / (K + K_PM) = (K_PM + K_PJ) / (1 + K_PM / K) (Nm/rad, model order; K the
    flexure stiffness, Nm/rad). With the gradient the stiffness matrix is diag(k) + G(q); K_PM in
    series with the flexure sets the floor K K_PM / (K + K_PM) that no K_PJ lowers."""
    K = np.asarray(K, float)
    return (gains.K_PM + gains.K_PJ) / (1.0 + gains.K_PM / K)
