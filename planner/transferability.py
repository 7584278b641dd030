"""The transferability measure T of a template grasp and the fit of its weights.

Eq. (3) of the paper: ``T(g) = w0 q0(g) + w1 q1(g) + w2 q2(g)`` with ``q0`` the
collision rate, ``q1`` the mean epsilon and ``q2`` the force-closure rate of the
grasp's transfers (:mod:`planner.transfer`).

The weights come from a correlation analysis between ``(q0, q1, q2)`` and the
transfer success rate ``sc`` over many grasps: here an ordinary least-squares
fit ``sc ~ b + w0 q0 + w1 q1 + w2 q2`` over every grasp of every category part
(one global set, as the paper did). The fitted ``w`` is the linear combination
of the three measures that correlates best with ``sc`` (its Pearson
correlation with ``sc`` is ``sqrt(R^2)``); the intercept ``b`` shifts T by a
constant and is kept only for reporting, since it changes no ranking. The fit
quality is ``R^2``; the per-measure Pearson correlations are reported too. No
sign is imposed: a negative weight on the collision rate comes out of the data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WeightsFit:
    """Weights of eq. (3) with the quality of their fit.

    Attributes:
        w: (3,) float64 weights of ``q0, q1, q2``.
        intercept: the least-squares intercept ``b`` (not part of T).
        r2: coefficient of determination of ``sc`` by ``b + w . q``.
        n_samples: grasps the fit used.
        correlations: (3,) float64 Pearson correlation of each ``q_i`` with
            ``sc`` (0 where a column is constant).
    """

    w: tuple[float, float, float]
    intercept: float
    r2: float
    n_samples: int
    correlations: tuple[float, float, float]

    def to_json_dict(self) -> dict:
        return {"w": list(self.w), "intercept": self.intercept, "r2": self.r2,
                "n_samples": self.n_samples, "correlations": list(self.correlations),
                "method": "ordinary least squares sc ~ b + w.q"}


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


def fit_weights(q: np.ndarray, sc: np.ndarray) -> WeightsFit:
    """Least-squares weights of ``q`` (N, 3) against ``sc`` (N,) (module docstring).

    Deterministic: the same data gives the same weights. A column that is
    constant over the data cannot be told from the intercept; ``lstsq`` then
    returns the minimum-norm solution, which gives it weight 0 share of the
    constant. Raises ``ValueError`` for fewer than 2 samples or non-finite data.
    """
    qa = np.asarray(q, dtype=np.float64).reshape(-1, 3)
    y = np.asarray(sc, dtype=np.float64).ravel()
    if len(qa) != len(y):
        raise ValueError(f"q has {len(qa)} rows but sc has {len(y)}")
    if len(y) < 2:
        raise ValueError("the weights fit needs at least 2 grasps")
    if not (np.isfinite(qa).all() and np.isfinite(y).all()):
        raise ValueError("q and sc must be finite")
    # Centre the data so that the intercept absorbs the means and lstsq's
    # minimum-norm choice only concerns the weights.
    qm, ym = qa.mean(axis=0), y.mean()
    w, *_ = np.linalg.lstsq(qa - qm, y - ym, rcond=None)
    b = float(ym - qm @ w)
    resid = y - (b + qa @ w)
    ss_tot = float(((y - ym) ** 2).sum())
    r2 = 1.0 - float((resid**2).sum()) / ss_tot if ss_tot > 0 else 0.0
    sq = qa.std(axis=0)
    sy = y.std()
    corr = np.zeros(3)
    ok = (sq > 0) & (sy > 0)
    corr[ok] = ((qa[:, ok] - qm[ok]) * (y - ym)[:, None]).mean(axis=0) / (sq[ok] * sy)
    return WeightsFit(tuple(float(x) for x in w), b, float(r2), int(len(y)),
                      tuple(float(x) for x in corr))
