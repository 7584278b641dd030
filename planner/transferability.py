"""The transferability measure T of a template grasp and the fit of its weights.

Eq. (3) of the paper: ``T(g) = w0 q0(g) + w1 q1(g) + w2 q2(g)`` with ``q0`` the
collision rate, ``q1`` the mean epsilon and ``q2`` the force-closure rate of the
grasp's transfers (:mod:`planner.transfer`).

The weights come from a correlation analysis between ``(q0, q1, q2)`` and the
transfer success rate ``sc`` over many grasps (one global set over every
category part, as the paper did). The three measures are collinear: a grasp
that rarely collides is mostly in force closure, and a grasp in force closure
has a positive epsilon. Ordinary least squares on collinear columns trades
their weights against each other and flips signs: on the demo's 125 grasps it
gave epsilon a weight of -3.1 although epsilon correlates positively with
``sc`` (+0.33), so of two equally transferable grasps T ranked the less robust
one higher, and Subplex, maximising T, moved grasps towards lower epsilon.

So the fit is least squares under the correlations' signs:

1. ``r_i``, the Pearson correlation of ``q_i`` with ``sc``, gives each measure
   its direction ``s_i = sign(r_i)`` (a measure with ``r_i = 0``, e.g. constant
   over the data, gets weight 0);
2. non-negative least squares (``scipy.optimize.nnls``) of the centred ``sc``
   on the centred, sign-aligned ``s_i q_i`` gives ``v_i >= 0``;
3. ``w_i = s_i v_i``: a weight is 0 or has the sign of its measure's
   correlation with ``sc``, never the opposite. The intercept
   ``b = mean(sc) - mean(q) . w`` shifts T by a constant and is kept only for
   reporting, since it changes no ranking.

The fit quality is ``R^2`` of ``sc`` by ``b + w . q``. Confidence intervals
of the weights come from a seeded bootstrap (:data:`FIT`: resamples of the
grasps with replacement, the whole procedure refitted on each, percentile
interval). A fit is refused (:class:`WeightsFitError`) on fewer than
:data:`MIN_FIT_GRASPS` grasps, on a constant ``sc`` (nothing to correlate with)
or when no measure correlates with ``sc``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_FIT_GRASPS = 20
"""Fewest grasps a weights fit accepts: five per fitted number (three weights and
the intercept). Below it a bootstrap resample is often degenerate and one odd
grasp decides a weight."""


@dataclass(frozen=True)
class FitSettings:
    """Bootstrap of the weights' confidence intervals."""

    resamples: int = 1000
    """Bootstrap resamples (each refits the weights on N grasps drawn with replacement)."""
    confidence: float = 0.95
    """Coverage of the percentile interval."""
    seed: int = 0
    """Seed of the resampling (``numpy.random.default_rng(seed)``)."""


FIT = FitSettings()

METHOD = "sign-constrained least squares: NNLS of sc on sign(corr(q_i, sc)) q_i"
"""How the weights were fitted (stored with them)."""


class WeightsFitError(ValueError):
    """The data cannot give weights (too few grasps, constant sc, no correlation)."""


@dataclass(frozen=True)
class WeightsFit:
    """Weights of eq. (3) with the quality of their fit.

    Attributes:
        w: (3,) float64 weights of ``q0, q1, q2``; each is 0 or has the sign of
            ``correlations[i]``.
        intercept: the least-squares intercept ``b`` (not part of T).
        r2: coefficient of determination of ``sc`` by ``b + w . q``.
        n_samples: grasps the fit used.
        correlations: (3,) float64 Pearson correlation of each ``q_i`` with
            ``sc`` (0 where a column is constant).
        interval: ((lo, hi),) * 3 bootstrap confidence interval of each weight.
        resamples: bootstrap resamples that gave a fit (degenerate ones skipped).
        confidence: coverage of ``interval``.
        seed: seed of the bootstrap.
    """

    w: tuple[float, float, float]
    intercept: float
    r2: float
    n_samples: int
    correlations: tuple[float, float, float]
    interval: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    resamples: int
    confidence: float
    seed: int

    def to_json_dict(self) -> dict:
        return {"w": list(self.w), "intercept": self.intercept, "r2": self.r2,
                "n_samples": self.n_samples, "correlations": list(self.correlations),
                "interval": [list(x) for x in self.interval], "resamples": self.resamples,
                "confidence": self.confidence, "seed": self.seed, "method": METHOD}


def transferability(q: np.ndarray, w: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """T of every grasp.

    Args:
        q: (N, 3) or (3,) float, columns ``q0, q1, q2``.
        w: (3,) float weights.

    Returns:
        (N,) float64, or a float for a single ``q``.
    """
    qa = np.asarray(q, dtype=np.float64)
    out = qa @ np.asarray(w, dtype=np.float64)
    return float(out) if qa.ndim == 1 else out


def correlations(q: np.ndarray, sc: np.ndarray) -> np.ndarray:
    """(3,) Pearson correlation of each column of ``q`` (N, 3) with ``sc`` (N,); 0 if constant."""
    dq = q - q.mean(axis=0)
    dy = sc - sc.mean()
    norm = np.sqrt((dq**2).sum(axis=0) * (dy**2).sum())
    out = np.zeros(q.shape[1])
    # ptp, not the norm: a mean's rounding leaves a constant column tiny residuals
    ok = (np.ptp(q, axis=0) > 0) & (np.ptp(sc) > 0) & (norm > 0)
    out[ok] = (dq[:, ok] * dy[:, None]).sum(axis=0) / norm[ok]
    return out


def _sign_constrained(q: np.ndarray, sc: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """``(w (3,), correlations (3,))`` of the module's procedure; None when degenerate."""
    from scipy.optimize import nnls

    r = correlations(q, sc)
    s = np.sign(r)
    if not s.any():
        return None
    dq = (q - q.mean(axis=0)) * s
    v, _ = nnls(dq, sc - sc.mean())
    w = s * v + 0.0  # + 0.0: no -0.0 for a zero weight of a negative correlation
    return (w, r) if w.any() else None


def _check(q: np.ndarray, sc: np.ndarray) -> None:
    """Raise :class:`WeightsFitError` (or ``ValueError``) for data that cannot give weights."""
    if len(q) != len(sc):
        raise ValueError(f"q has {len(q)} rows but sc has {len(sc)}")
    if not (np.isfinite(q).all() and np.isfinite(sc).all()):
        raise ValueError("q and sc must be finite")
    if len(sc) < MIN_FIT_GRASPS:
        raise WeightsFitError(f"the weights fit needs at least {MIN_FIT_GRASPS} grasps "
                              f"(MIN_FIT_GRASPS), got {len(sc)}: plan more grasps per "
                              "instance or label more objects")
    if np.ptp(sc) == 0:
        raise WeightsFitError(f"every one of the {len(sc)} grasps has the same success rate "
                              f"sc = {sc[0]:g}: nothing to correlate the measures with")


def fit_weights(q: np.ndarray, sc: np.ndarray, *, settings: FitSettings = FIT) -> WeightsFit:
    """Sign-constrained weights of ``q`` (N, 3) against ``sc`` (N,) (module docstring).

    Deterministic: the same data and settings give the same weights and intervals.

    Raises:
        WeightsFitError: fewer than :data:`MIN_FIT_GRASPS` grasps, a constant
            ``sc``, or no measure correlated with ``sc``.
        ValueError: mismatched or non-finite data.
    """
    qa = np.asarray(q, dtype=np.float64).reshape(-1, 3)
    y = np.asarray(sc, dtype=np.float64).ravel()
    _check(qa, y)
    fit = _sign_constrained(qa, y)
    if fit is None:
        raise WeightsFitError(f"no measure correlates with sc over the {len(y)} grasps "
                              "(every q_i constant or uncorrelated): the fit is degenerate")
    w, r = fit
    b = float(y.mean() - qa.mean(axis=0) @ w)
    ss_tot = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - float(((y - b - qa @ w) ** 2).sum()) / ss_tot
    boot = bootstrap(qa, y, settings)
    if len(boot) == 0:
        raise WeightsFitError(f"the fit is degenerate on every one of {settings.resamples} "
                              f"bootstrap resamples of the {len(y)} grasps")
    tail = 50.0 * (1.0 - settings.confidence)
    lo, hi = np.percentile(boot, [tail, 100.0 - tail], axis=0)
    return WeightsFit(tuple(float(x) for x in w), b, float(r2), int(len(y)),
                      tuple(float(x) for x in r),
                      tuple((float(a), float(c)) for a, c in zip(lo, hi, strict=True)),
                      int(len(boot)), float(settings.confidence), int(settings.seed))


def bootstrap(q: np.ndarray, sc: np.ndarray, settings: FitSettings = FIT) -> np.ndarray:
    """(B, 3) weights refitted on resamples of the grasps drawn with replacement.

    Resamples on which the fit is degenerate (a constant ``sc`` drawn) are
    skipped, so ``B <= settings.resamples``.
    """
    rng = np.random.default_rng(settings.seed)
    n = len(sc)
    out = []
    for _ in range(settings.resamples):
        i = rng.integers(0, n, n)
        fit = _sign_constrained(q[i], sc[i])
        if fit is not None:
            out.append(fit[0])
    return np.array(out).reshape(-1, 3)
