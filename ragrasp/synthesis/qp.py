"""The small contact-force QP of Dexonomy (`qp_single.py`), solved with scipy.

Per contact k (position p_k, unit normal n_k pointing *into the object*, i.e. the direction of
the force the hand applies), 6 non-negative parameters: 4 friction-pyramid edges
n + mu t1, n - mu t1, n + mu t2, n - mu t2 and 2 torsional terms (force n, torque +-mu_t n).
Each parameter carries a unit normal force, so a contact's normal force is the sum of its 6.

    min || G x + w_ext ||^2   s.t.  x >= 0,  sum_k-block(x) <= 1 per contact,  sum(x) >= 1

G maps the parameters to object wrenches [force; torque] about `center` (torque in N m, not
normalised by object size, as in Dexonomy). The error is || G x + w_ext ||.

With w_ext = 0 (force closure) the objective is homogeneous, so the optimum has sum(x) = 1
exactly and the per-contact caps are implied: the problem is a simplex-constrained least
squares, solved exactly by NNLS with a heavily weighted row sum(x) = 1. A non-zero w_ext goes
to SLSQP with the full constraint set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize, nnls

N_PARAMS = 6  # per contact


@dataclass(frozen=True)
class QPResult:
    coeffs: np.ndarray  # (K, 6) non-negative parameters
    forces: np.ndarray  # (K, 3) contact force on the object (world frame)
    torques: np.ndarray  # (K, 3) torsional moment on the object at each contact
    normal_force: np.ndarray  # (K,) normal force per contact (sum of its parameters)
    error: float  # || G x + w_ext ||
    wrench: np.ndarray  # (6,) resulting net wrench G x


def tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (K, 3) orthogonal to unit normals n (K, 3)."""
    n = np.atleast_2d(n)
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return t1, t2


def contact_basis(points, normals, center, mu: float = 0.6, mu_t: float = 0.02):
    """(F (K, 6, 3) parameter forces, Tq (K, 6, 3) parameter torques about `center`)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    n = np.atleast_2d(np.asarray(normals, dtype=float))
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    t1, t2 = tangent_basis(n)
    forces = np.stack([n + mu * t1, n - mu * t1, n + mu * t2, n - mu * t2, n, n], axis=1)  # (K, 6, 3)
    arm = p - np.asarray(center, dtype=float)
    torques = np.cross(arm[:, None, :], forces)
    torques[:, 4] += mu_t * n
    torques[:, 5] -= mu_t * n
    return forces, torques


def grasp_matrix(points, normals, center, mu: float = 0.6, mu_t: float = 0.02) -> np.ndarray:
    """(6, 6K) wrench of each parameter: rows force (3) then torque (3)."""
    f, t = contact_basis(points, normals, center, mu, mu_t)
    k = len(f)
    return np.concatenate([f.reshape(k * N_PARAMS, 3).T, t.reshape(k * N_PARAMS, 3).T], axis=0)


def solve_contact_qp(points, normals, center=(0.0, 0.0, 0.0), mu: float = 0.6, mu_t: float = 0.02,
                     w_ext=None, reg: float = 1e-4) -> QPResult:
    """Solve the QP (module docstring) for K >= 1 contacts; normals point into the object.

    `reg` adds reg * ||x||^2: among (near-)optimal force sets it picks the most evenly spread
    one (a pure least-squares vertex solution loads as few contacts as possible).
    """
    p = np.atleast_2d(np.asarray(points, dtype=float))
    k = len(p)
    if k == 0:
        raise ValueError("solve_contact_qp needs at least one contact")
    f_basis, t_basis = contact_basis(p, normals, center, mu, mu_t)
    g = np.concatenate([f_basis.reshape(k * N_PARAMS, 3).T, t_basis.reshape(k * N_PARAMS, 3).T], axis=0)
    w = np.zeros(6) if w_ext is None else np.asarray(w_ext, dtype=float)
    n_var = k * N_PARAMS
    if not np.any(w):
        rho = 1e3
        a = np.vstack([g, rho * np.ones((1, n_var)), np.sqrt(reg) * np.eye(n_var)])
        b = np.concatenate([np.zeros(6), [rho], np.zeros(n_var)])
        x, _ = nnls(a, b, maxiter=50 * n_var)
        s = x.sum()
        x = x / s if s > 0 else np.full(n_var, 1.0 / n_var)
    else:
        x = _slsqp(g, w, k, reg)
    coeffs = x.reshape(k, N_PARAMS)
    net = g @ x
    forces = np.einsum("kp,kpi->ki", coeffs, f_basis)
    arm = p - np.asarray(center, dtype=float)
    torques = np.einsum("kp,kpi->ki", coeffs, t_basis) - np.cross(arm, forces)
    return QPResult(coeffs, forces, torques, coeffs.sum(axis=1), float(np.linalg.norm(net + w)), net)


def _slsqp(g: np.ndarray, w: np.ndarray, k: int, reg: float) -> np.ndarray:
    n_var = k * N_PARAMS
    blocks = np.kron(np.eye(k), np.ones((1, N_PARAMS)))
    cons = [
        {"type": "ineq", "fun": lambda x: 1.0 - blocks @ x, "jac": lambda x: -blocks},
        {"type": "ineq", "fun": lambda x: np.array([x.sum() - 1.0]), "jac": lambda x: np.ones((1, n_var))},
    ]
    x0 = np.full(n_var, 1.0 / n_var)
    res = minimize(lambda x: float(np.sum((g @ x + w) ** 2) + reg * x @ x), x0,
                   jac=lambda x: 2 * g.T @ (g @ x + w) + 2 * reg * x,
                   bounds=[(0.0, 1.0)] * n_var, constraints=cons, method="SLSQP",
                   options={"maxiter": 200, "ftol": 1e-12})  # fmt: skip
    return np.clip(res.x, 0.0, None)
