"""The AMSI / AMSIP index, batched (docs/spec.md section 1; paper eqs. 6, 9-10, 13-19).

``evaluate(arm, scene, q)`` gives, for configurations q (..., n):
V_i = c_p sigma_1 ... sigma_p of M_i = J_i N (eqs. 6, 13-15, p_i the structural rank; N the null
space of the arm's task rows J_t, :mod:`amsipd.core.task`: J_n for the position task),
E = sum V_i a_i with a_i = 1 m^-p_i (eqs. 16-17), U = sum a(s_ij) over the specified points
(eqs. 9-10) and S = E + U (eq. 19). E, U and S have no unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels as K
from .kinematics import as_batch, jacobian
from .model import ArmModel, SceneModel
from .task import task_jacobian


@dataclass(frozen=True)
class IndexResult:
    """E, U, S (...,) and V (..., K) of a batch of configurations."""

    E: np.ndarray
    U: np.ndarray
    S: np.ndarray
    V: np.ndarray

    def row(self, i=()) -> dict:
        """One configuration as a JSON-ready dict."""
        return {"E": float(self.E[i]), "U": float(self.U[i]), "S": float(self.S[i]),
                "V": [float(x) for x in self.V[i]]}


def _finite_rows(qb: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The rows the kernels may see, and the mask of them (None: all). The kernels are compiled
    with fastmath, which assumes no NaN: a non-finite configuration never reaches them (its
    results are NaN) - inside, NaN would index the band grid out of bounds."""
    ok = np.isfinite(qb).all(axis=1)
    return (qb, None) if ok.all() else (np.ascontiguousarray(qb[ok]), ok)


def _spread(values: np.ndarray, ok: np.ndarray | None, shape: tuple) -> np.ndarray:
    if ok is None:
        return values
    out = np.full(shape, np.nan)
    out[ok] = values
    return out


def evaluate(arm: ArmModel, scene: SceneModel, q, reachable=None) -> IndexResult:
    """The index at configurations q (..., n) rad. ``reachable`` (..., bool), where given, sets
    E = V = 0 for configurations whose hand does not reach its target (eq. 18). A non-finite
    configuration gives NaN."""
    qall, lead = as_batch(arm, q)
    qb, ok = _finite_rows(qall)
    N = qb.shape[0]
    E = np.empty(N)
    U = np.empty(N)
    V = np.empty((N, len(arm.amsi_frames)))
    K.index_batch(qb, arm.chain, arm.m, arm.task_code, arm.task_m, arm.amsi_frames, arm.ranks, arm.c_p,
                  arm.seg_from, arm.seg_to, arm.seg_pen_only, arm.per_link,
                  scene.polygon_m, scene.boxes_m, scene.grid, *scene.grid_origin_m,
                  scene.grid_h_m, scene.v0, scene.v, scene.dh_m, E, U, V)
    singular = np.isnan(E)
    if singular.any():
        E[singular], V[singular] = _amsi_svd(arm, qb[singular])
    n_all = qall.shape[0]
    E, U, V = _spread(E, ok, (n_all,)), _spread(U, ok, (n_all,)), _spread(V, ok, (n_all, V.shape[1]))
    if reachable is not None:
        miss = ~np.broadcast_to(np.asarray(reachable, bool), lead).reshape(-1)
        E[miss] = 0.0
        V[miss] = 0.0
    return IndexResult(E.reshape(lead), U.reshape(lead), (E + U).reshape(lead),
                       V.reshape(*lead, V.shape[-1]))


def _amsi_svd(arm: ArmModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """E and V by pseudo-inverse and SVD, for the rare configurations where J_t is singular."""
    Jn = task_jacobian(arm, q)
    N = np.eye(arm.n) - np.linalg.pinv(Jn) @ Jn
    V = np.empty((q.shape[0], len(arm.amsi_frames)))
    for i, (f, p, c) in enumerate(zip(arm.amsi_frames, arm.ranks, arm.c_p)):
        s = np.linalg.svd(jacobian(arm, q, int(f)) @ N, compute_uv=False)
        V[:, i] = c * np.prod(s[:, :p], axis=-1)
    return V.sum(axis=-1), V


def clearance(arm: ArmModel, scene: SceneModel, q) -> tuple[np.ndarray, np.ndarray]:
    """Smallest signed distance (m) of the specified points to the object (exact to a polygon or
    boxes; from the workpiece's distance field for an object map), (...,) each:
    of the links that count bands (body) and of the penetration-only hand link (hand); NaN for a
    non-finite configuration."""
    qall, lead = as_batch(arm, q)
    qb, ok = _finite_rows(qall)
    body = np.empty(qb.shape[0])
    handc = np.empty(qb.shape[0])
    K.clearance_batch(qb, arm.chain, arm.m, arm.seg_from, arm.seg_to, arm.seg_pen_only,
                      arm.per_link, scene.polygon_m, scene.boxes_m, scene.sdf_m, scene.sdf_geom,
                      body, handc)
    n_all = qall.shape[0]
    return (_spread(body, ok, (n_all,)).reshape(lead), _spread(handc, ok, (n_all,)).reshape(lead))
