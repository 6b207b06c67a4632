"""Rigid 6-DoF fit of a template's contacts onto the object (Dexonomy init stage, on the CPU).

Dexonomy optimises the object pose against a fixed hand template with Adam on a warp mesh
query; here the equivalent hand pose is fitted with Gauss-Newton on analytic signed distances,
vectorized over every init at once:

    loss = mean_c 1000 sdf(x_c)^2 + || n_obj(x_c) + R m_c ||^2,   x_c = R h_c + t

(h_c, m_c: template contact point and outward pad normal in the wrist frame). Inits are surface
points x rolls x template variants: the init's anchor contact is put on the point with its
pad normal against the surface normal, rolled about it. Filters (Dexonomy): max contact
distance <= 3.2 cm (d^2 < 1e-3), max normal error <= 32 deg (||dn||^2 < 0.3), and no hand
skeleton point deeper than its radius + tolerance inside the object. Survivors are thinned by
farthest-point sampling over their object-frame contact sets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ragrasp.synthesis.config import FitConfig
from ragrasp.synthesis.qp import closure_errors
from ragrasp.synthesis.sdf import ObjectSDF
from ragrasp.synthesis.templates import GraspTemplate
from ragrasp.synthesis.vec import cross3, norm

W_DIST = 1000.0


@dataclass
class FitResult:
    """Fitted inits of one type (all arrays over the fitted inits, best loss first)."""

    rot: np.ndarray  # (N, 3, 3) wrist rotation in the object frame
    pos: np.ndarray  # (N, 3) wrist position
    variant: np.ndarray  # (N,) template variant index
    loss: np.ndarray  # (N,)
    max_d2: np.ndarray  # (N,)
    max_dn2: np.ndarray  # (N,)
    mean_dn2: np.ndarray  # (N,)
    penetration: np.ndarray  # (N,) skeleton penetration [m]; nan where not checked
    qp_error: np.ndarray  # (N,) init QP error on the fitted object contacts; nan where not checked
    contacts: np.ndarray  # (N, C, 3) contact points in the object frame
    n_inits: int  # inits fitted before pruning
    n_pruned: int  # dropped by the early pruning

    def passed(self, cfg: FitConfig) -> np.ndarray:
        return self.loss_ok(cfg) & (self.penetration <= cfg.skeleton_tol) & (self.qp_error < cfg.qp_tol)

    def loss_ok(self, cfg: FitConfig) -> np.ndarray:
        return (self.max_d2 < cfg.max_d2) & (self.max_dn2 < cfg.max_dn2) & (self.mean_dn2 < cfg.mean_dn2)


def _frame(n: np.ndarray) -> np.ndarray:
    """(N, 3, 3) orthonormal frames whose first column is n."""
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    u = cross3(n, helper)
    u /= norm(u, axis=1, keepdims=True)
    w = cross3(n, u)
    return np.stack([n, u, w], axis=2)


def initial_poses(points, normals, anchor_h, anchor_m, rolls) -> tuple[np.ndarray, np.ndarray]:
    """Wrist (R, t) putting hand point anchor_h (normal anchor_m) on surface points (normal n).

    points/normals (P, 3), anchor_h/anchor_m (P, 3) per point, rolls (K,) -> (P*K, 3, 3), (P*K, 3).
    """
    p = np.repeat(points, len(rolls), axis=0)
    n = np.repeat(normals, len(rolls), axis=0)
    h = np.repeat(anchor_h, len(rolls), axis=0)
    m = np.repeat(anchor_m, len(rolls), axis=0)
    psi = np.tile(rolls, len(points))
    obj = _frame(-n)  # hand normal must point against the object normal
    c, s = np.cos(psi), np.sin(psi)
    roll = np.zeros((len(psi), 3, 3))
    roll[:, 0, 0] = 1.0
    roll[:, 1, 1], roll[:, 1, 2], roll[:, 2, 1], roll[:, 2, 2] = c, -s, s, c
    hand = _frame(m)
    rot = obj @ roll @ np.transpose(hand, (0, 2, 1))
    t = p - np.einsum("nij,nj->ni", rot, h)
    return rot, t


def _residuals(sdf: ObjectSDF, rot, t, h, m):
    """Per-init contact world points, sdf query, rotated pad normals."""
    rt = np.transpose(rot, (0, 2, 1))
    x = np.matmul(h[None], rt) + t[:, None, :]
    q = sdf.query(x.reshape(-1, 3))
    n_init, n_c = x.shape[:2]
    d = q.dist.reshape(n_init, n_c)
    nrm = q.normal.reshape(n_init, n_c, 3)
    rm = np.matmul(m[None], rt)
    return x, d, nrm, rm


def gauss_newton(sdf: ObjectSDF, rot, t, h, m, cfg: FitConfig, iterations: int, keep_best: bool = False):
    """Vectorized damped Gauss-Newton on the fit loss; returns the final (rot, t), or with
    `keep_best` the lowest-loss pose seen per init (a plain GN step can overshoot on edged or
    curved surfaces; the synthesizer keeps the final iterate, which measured better downstream)."""
    rot, t = rot.copy(), t.copy()
    best_rot, best_t = rot.copy(), t.copy()
    best = np.full(len(rot), np.inf)
    sw = np.sqrt(W_DIST)
    for it in range(iterations + 1):
        x, d, nrm, rm = _residuals(sdf, rot, t, h, m)
        r_n = nrm + rm  # (N, C, 3)
        loss = np.mean(W_DIST * d**2 + np.sum(r_n**2, axis=2), axis=1)
        better = loss < best
        best[better] = loss[better]
        best_rot[better] = rot[better]
        best_t[better] = t[better]
        if it == iterations:
            break
        o = x.mean(axis=1, keepdims=True)
        arm = x - o
        # distance rows: sw * [ (arm x n)^T , n^T ]
        j_d = sw * np.concatenate([cross3(arm, nrm), nrm], axis=2)  # (N, C, 6)
        r_d = sw * d  # (N, C)
        # normal rows: r = n + R m, d(Rm)/dw = -[Rm]x, so (J^T J)_ww = sum |Rm|^2 I - Rm Rm^T
        # and (J^T r)_w = sum Rm x r (closed forms of the stacked rows)
        j_dt = np.transpose(j_d, (0, 2, 1))
        hess = np.matmul(j_dt, j_d)
        hess[:, :3, :3] += rm.shape[1] * np.eye(3) - np.matmul(np.transpose(rm, (0, 2, 1)), rm)
        grad = np.matmul(j_dt, r_d[..., None])[..., 0]
        grad[:, :3] += cross3(rm, r_n).sum(axis=1)
        hess += (cfg.damping + 1e-3 * np.trace(hess, axis1=1, axis2=2)[:, None, None] / 6) * np.eye(6)
        step = -np.linalg.solve(hess, grad[..., None])[..., 0]
        w, dt = step[:, :3], step[:, 3:]
        wn = norm(w, axis=1, keepdims=True)
        w = w * np.minimum(1.0, cfg.max_step_r / np.maximum(wn, 1e-12))
        tn = norm(dt, axis=1, keepdims=True)
        dt = dt * np.minimum(1.0, cfg.max_step_t / np.maximum(tn, 1e-12))
        dr = Rotation.from_rotvec(w).as_matrix()
        oc = o[:, 0, :]
        t = oc + np.einsum("nij,nj->ni", dr, t - oc) + dt
        rot = dr @ rot
    return (best_rot, best_t) if keep_best else (rot, t)


def fit_type(sdf: ObjectSDF, variants: tuple[GraspTemplate, ...], points: np.ndarray, normals: np.ndarray,
             rng: np.random.Generator, cfg: FitConfig | None = None, want: int = 40) -> FitResult:
    """Fit every variant from every (surface point, roll); check skeleton collisions of the best.

    `want`: stop the (costly) skeleton check once this many inits passed every filter.
    """
    cfg = cfg or FitConfig()
    rolls = np.arange(cfg.n_rolls) * 2 * np.pi / cfg.n_rolls
    rots, ts, var, losses = [], [], [], []
    n_inits = n_pruned = 0
    state = []
    for vi, tmpl in enumerate(variants):
        h, m = tmpl.hand_contacts
        anchor = rng.integers(len(h), size=len(points))
        rot, t = initial_poses(points, normals, h[anchor], m[anchor], rolls)
        n_inits += len(rot)
        rot, t = gauss_newton(sdf, rot, t, h, m, cfg, cfg.prune_after)
        _, d, nrm, rm = _residuals(sdf, rot, t, h, m)
        loss = np.mean(W_DIST * d**2 + np.sum((nrm + rm) ** 2, axis=2), axis=1)
        state.append((vi, rot, t, loss))
    # prune across variants by loss, then finish the survivors
    all_loss = np.concatenate([s[3] for s in state])
    cut = np.quantile(all_loss, cfg.prune_keep) if len(all_loss) else np.inf
    for vi, rot, t, loss in state:
        keep = loss <= cut
        n_pruned += int((~keep).sum())
        if not keep.any():
            continue
        h, m = variants[vi].hand_contacts
        rot, t = gauss_newton(sdf, rot[keep], t[keep], h, m, cfg, cfg.iterations - cfg.prune_after)
        rots.append(rot)
        ts.append(t)
        var.append(np.full(len(rot), vi))
    if not rots:
        return _empty(variants, n_inits, n_pruned)
    rot, t, var = np.concatenate(rots), np.concatenate(ts), np.concatenate(var)
    n_c = len(variants[0].contacts)
    loss = np.empty(len(rot))
    md2 = np.empty(len(rot))
    mdn2 = np.empty(len(rot))
    adn2 = np.empty(len(rot))
    cpts = np.empty((len(rot), n_c, 3))
    for vi, tmpl in enumerate(variants):
        sel = var == vi
        if not sel.any():
            continue
        h, m = tmpl.hand_contacts
        x, d, nrm, rm = _residuals(sdf, rot[sel], t[sel], h, m)
        dn2 = np.sum((nrm + rm) ** 2, axis=2)
        loss[sel] = np.mean(W_DIST * d**2 + dn2, axis=1)
        md2[sel] = np.max(d**2, axis=1)
        mdn2[sel] = np.max(dn2, axis=1)
        adn2[sel] = np.mean(dn2, axis=1)
        cpts[sel] = x
    order = np.argsort(loss, kind="stable")
    rot, t, var, loss, md2, mdn2, adn2, cpts = (a[order] for a in (rot, t, var, loss, md2, mdn2, adn2, cpts))
    pen = np.full(len(rot), np.nan)
    qpe = np.full(len(rot), np.nan)
    ok_loss = np.flatnonzero((md2 < cfg.max_d2) & (mdn2 < cfg.max_dn2) & (adn2 < cfg.mean_dn2))
    n_ok = 0
    for s in range(0, len(ok_loss), cfg.check_batch):
        idx = ok_loss[s : s + cfg.check_batch]
        pen[idx] = skeleton_penetration(sdf, variants, var[idx], rot[idx], t[idx])
        free = idx[pen[idx] <= cfg.skeleton_tol]
        if len(free):
            q = sdf.query(cpts[free].reshape(-1, 3))
            shape = (len(free), n_c, 3)
            qpe[free] = closure_errors(q.closest.reshape(shape), -q.normal.reshape(shape), cfg.qp_mu, cfg.qp_mu_t)
        n_ok += int(np.sum(qpe[idx] < cfg.qp_tol))
        if n_ok >= want:
            break
    return FitResult(rot, t, var, loss, md2, mdn2, adn2, pen, qpe, cpts, n_inits, n_pruned)


def skeleton_penetration(sdf: ObjectSDF, variants, var, rot, t) -> np.ndarray:
    """Max over skeleton points of (radius - object distance) [m] per pose (> 0: penetrating)."""
    out = np.empty(len(rot))
    for vi in np.unique(var):
        sel = np.flatnonzero(var == vi)
        pts, rad, _ = variants[vi].hand_skeleton
        x = np.matmul(pts[None], np.transpose(rot[sel], (0, 2, 1))) + t[sel, None, :]
        d = sdf.query(x.reshape(-1, 3)).dist.reshape(len(sel), len(pts))
        out[sel] = np.max(rad[None, :] - d, axis=1)
    return out


def _empty(variants, n_inits, n_pruned) -> FitResult:
    n_c = len(variants[0].contacts)
    z = np.zeros(0)
    return FitResult(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, int), z, z, z, z, z, z,
                     np.zeros((0, n_c, 3)), n_inits, n_pruned)  # fmt: skip


def farthest_point_selection(features: np.ndarray, k: int) -> np.ndarray:
    """Indices of k rows chosen by FPS, starting from row 0 (the best loss)."""
    n = len(features)
    if n <= k:
        return np.arange(n)
    chosen = [0]
    dist = norm(features - features[0], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(dist))
        chosen.append(i)
        dist = np.minimum(dist, norm(features - features[i], axis=1))
    return np.array(chosen)


def fit_loss(sdf: ObjectSDF, tmpl: GraspTemplate, rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The fit loss of wrist poses (N, 3, 3), (N, 3) for one template (for tests / diagnostics)."""
    h, m = tmpl.hand_contacts
    _, d, nrm, rm = _residuals(sdf, rot, t, h, m)
    return np.mean(W_DIST * d**2 + np.sum((nrm + rm) ** 2, axis=2), axis=1)
