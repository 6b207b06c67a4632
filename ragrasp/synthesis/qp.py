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

from ragrasp.synthesis.vec import cross3, norm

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
    """Two unit tangents (..., K, 3) orthogonal to unit normals n (..., K, 3)."""
    n = np.atleast_2d(n)
    helper = np.where(np.abs(n[..., :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = cross3(n, helper)
    t1 /= norm(t1, axis=-1, keepdims=True)
    t2 = cross3(n, t1)
    return t1, t2


def contact_basis(points, normals, center, mu: float = 0.6, mu_t: float = 0.02):
    """(F (..., K, 6, 3) parameter forces, Tq (..., K, 6, 3) parameter torques about `center`) of
    contact sets (..., K, 3): one set, or a batch of them (the fit's init filter)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    n = np.atleast_2d(np.asarray(normals, dtype=float))
    n = n / norm(n, axis=-1, keepdims=True)
    t1, t2 = tangent_basis(n)
    forces = np.stack([n + mu * t1, n - mu * t1, n + mu * t2, n - mu * t2, n, n], axis=-2)  # (..., K, 6, 3)
    arm = p - np.asarray(center, dtype=float)
    torques = cross3(arm[..., None, :], forces)
    torques[..., 4, :] += mu_t * n
    torques[..., 5, :] -= mu_t * n
    return forces, torques


def _wrench_matrix(f_basis: np.ndarray, t_basis: np.ndarray) -> np.ndarray:
    """(..., 6, 6K) wrench of each parameter (rows force, then torque) from `contact_basis`."""
    *lead, k, _, _ = f_basis.shape
    flat = (*lead, k * N_PARAMS, 3)
    return np.concatenate([np.swapaxes(f_basis.reshape(flat), -1, -2), np.swapaxes(t_basis.reshape(flat), -1, -2)],
                          axis=-2)  # fmt: skip


def _closure_coeffs(g: np.ndarray, reg: float) -> np.ndarray:
    """The force-closure optimum (w_ext = 0) of one (6, n) wrench matrix: NNLS (module docstring)."""
    n_var = g.shape[1]
    rho = 1e3
    a = np.vstack([g, rho * np.ones((1, n_var)), np.sqrt(reg) * np.eye(n_var)])
    b = np.concatenate([np.zeros(6), [rho], np.zeros(n_var)])
    x, _ = nnls(a, b, maxiter=50 * n_var)
    s = x.sum()
    return x / s if s > 0 else np.full(n_var, 1.0 / n_var)


def closure_errors(points: np.ndarray, normals: np.ndarray, mu: float, mu_t: float, reg: float = 1e-4) -> np.ndarray:
    """`solve_contact_qp(...).error` with w_ext = 0 about the origin for B contact sets (B, K, 3) -> (B,).

    Why batched: the fit's init filter solves hundreds of these tiny QPs per type, and building each
    grasp matrix alone cost five times the NNLS itself (numpy call overhead); the batch builds them in
    one pass and solves each exactly as `solve_contact_qp` does (the same numbers, tested)."""
    g = _wrench_matrix(*contact_basis(points, normals, np.zeros(3), mu, mu_t))
    return np.array([float(np.linalg.norm(gi @ _closure_coeffs(gi, reg))) for gi in g])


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
    g = _wrench_matrix(f_basis, t_basis)
    w = np.zeros(6) if w_ext is None else np.asarray(w_ext, dtype=float)
    if not np.any(w):
        x = _closure_coeffs(g, reg)
    else:
        x = _slsqp(g, w, k, reg)
    coeffs = x.reshape(k, N_PARAMS)
    net = g @ x
    forces = np.einsum("kp,kpi->ki", coeffs, f_basis)
    arm = p - np.asarray(center, dtype=float)
    torques = np.einsum("kp,kpi->ki", coeffs, t_basis) - cross3(arm, forces)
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
