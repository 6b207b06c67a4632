"""MLP heads of the grasp model: pre-grasp / grasp wrist poses and the joints of all three poses.

The flow (or the diffusion baseline) generates the **squeeze wrist pose** (R_s, t_s). Everything
else of the grasp trajectory comes from one residual MLP (DexLearn's "MLPRTJ", spec
``learning_models.md`` §3.4) reading [c, vec(R_s) row-major (9), t_s (3)], where c = [object feature
f, grasp-type embedding]. Its 90 outputs are laid out as in the spec::

    [ t of pregrasp, grasp (2 x 3 = 6) | R of pregrasp, grasp (2 x 9 = 18) | joints of pregrasp,
      grasp, squeeze (3 x 22 = 66) ]

and trained with an elementwise SmoothL1 (beta = 1) against the same layout: ``trans`` = mean over
the first 6, ``rot`` = mean over the next 18, ``joint`` = mean over the last 66. Training uses the
ground-truth squeeze pose as input (teacher forcing); sampling uses the generated one.

Frames (``frame``):

* ``"world"`` -- the spec's layout: raw world-frame translations [m] and raw 3x3 rotation entries.
* ``"squeeze"`` (default, a deviation) -- the pre-grasp and grasp wrist poses are predicted
  *relative to the squeeze wrist*: dt_k = R_s^T (t_k - t_s) and dR_k = R_s^T R_k - I, so an all-zero
  output means "same wrist pose as the squeeze pose" (exactly Dexonomy's grasp = squeeze wrist, and
  close to any retracted pre-grasp). Why: the conditioner MLPs start with a near-zero output layer
  (spec pitfall 3); in the world layout the heads must first learn to copy their own 12 inputs,
  which on CPU-sized training budgets dominates the head loss. The targets stay metres, rotation
  entries and radians, as in the spec.

The squeeze translation enters the MLP multiplied by ``trans_input_scale`` (10, objects are
~0.1 m, so it is of order 1 like the rotation entries). At sampling time predicted matrices are
projected to SO(3) with the proper SVD in float64 (R = U diag(1, 1, det(U V^T)) V^T) and the joints
are clamped to the hand's joint limits.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ragrasp.hand.constants import N_JOINTS, POSE_DIM
from ragrasp.models.nets.flow.so3 import matrix_to_quat, quat_to_matrix
from ragrasp.models.nets.flow.transforms import ConditionerMLP

__all__ = [
    "HEAD_OUT_DIM",
    "HeadLosses",
    "PoseHeads",
    "canonical_quat",
    "pose_to_rt",
    "proper_svd",
    "rt_to_pose",
]

N_TRAJ = 3  # pregrasp, grasp, squeeze
HEAD_OUT_DIM = (N_TRAJ - 1) * 3 + (N_TRAJ - 1) * 9 + N_TRAJ * N_JOINTS  # 90 for Shadow
_T_END, _R_END = (N_TRAJ - 1) * 3, (N_TRAJ - 1) * 12


class HeadLosses(NamedTuple):
    trans: Tensor
    rot: Tensor
    joint: Tensor


def proper_svd(A: Tensor) -> Tensor:
    """Nearest rotation (..., 3, 3) to A (..., 3, 3), computed in float64, returned in float64."""
    U, _, Vh = torch.linalg.svd(A.to(torch.float64))
    d = torch.sign(torch.linalg.det(U @ Vh))
    d = torch.where(d == 0, torch.ones_like(d), d)
    D = torch.ones(A.shape[:-2] + (3,), dtype=torch.float64, device=A.device)
    D = torch.cat((D[..., :2], d[..., None]), dim=-1)
    return (U * D[..., None, :]) @ Vh


def canonical_quat(q: Tensor) -> Tensor:
    """Unit quaternion (..., 4) with w >= 0 (q and -q are the same rotation)."""
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def pose_to_rt(pose: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """29-vectors (..., 29) -> (R (..., 3, 3), t (..., 3), joints (..., 22))."""
    return quat_to_matrix(pose[..., 3:7]), pose[..., :3], pose[..., 7:]


def rt_to_pose(R: Tensor, t: Tensor, joints: Tensor) -> Tensor:
    """(R (..., 3, 3), t (..., 3), joints (..., 22)) -> float64 29-vectors with unit w >= 0 quaternions."""
    R, t, joints = R.to(torch.float64), t.to(torch.float64), joints.to(torch.float64)
    q = canonical_quat(matrix_to_quat(R))
    # numpy's broadcast: torch.broadcast_shapes imports sympy on first use (~0.7 s of `ragrasp grasp`)
    shape = torch.Size(np.broadcast_shapes(t.shape[:-1], q.shape[:-1], joints.shape[:-1]))
    return torch.cat((t.expand(shape + (3,)), q.expand(shape + (4,)), joints.expand(shape + (N_JOINTS,))), dim=-1)


class PoseHeads(nn.Module):
    """[c, vec R_s, t_s] -> pre-grasp / grasp wrist poses and the 3 x 22 joints (module docstring).

    ``context`` (..., D) broadcasts against the per-sample inputs R_s (..., 3, 3), t_s (..., 3), so one
    context row can serve many samples (the context half of the first layer runs once per row).
    """

    def __init__(
        self,
        context_dim: int,
        hidden: int = 64,
        n_blocks: int = 2,
        frame: Literal["squeeze", "world"] = "squeeze",
        trans_input_scale: float = 10.0,
        smooth_l1_beta: float = 1.0,
        clamp_joints: bool = True,
    ):
        super().__init__()
        if frame not in ("squeeze", "world"):
            raise ValueError(f"frame must be 'squeeze' or 'world', got {frame!r}")
        self.frame, self.trans_input_scale, self.beta, self.clamp_joints = frame, trans_input_scale, smooth_l1_beta, clamp_joints
        self.net = ConditionerMLP(context_dim, 12, HEAD_OUT_DIM, hidden, n_blocks)
        self._limits: tuple[Tensor, Tensor] | None = None

    def raw(self, context: Tensor, R_s: Tensor, t_s: Tensor) -> Tensor:
        """The 90 raw outputs (..., 90)."""
        extra = torch.cat((R_s.flatten(-2), t_s * self.trans_input_scale), dim=-1)
        return self.net(context, extra)

    def targets(self, R_s: Tensor, t_s: Tensor, pregrasp: Tensor, grasp: Tensor, squeeze: Tensor) -> Tensor:
        """Ground truth in the output layout (..., 90) for the given squeeze wrist pose."""
        ts, Rs, qs = [], [], []
        for pose in (pregrasp, grasp):
            R, t, _ = pose_to_rt(pose)
            if self.frame == "squeeze":
                Rt = R_s.transpose(-1, -2)
                t = (Rt @ (t - t_s)[..., None])[..., 0]
                R = Rt @ R - torch.eye(3, dtype=R.dtype, device=R.device)
            ts.append(t)
            Rs.append(R.flatten(-2))
        joints = [p[..., 7:] for p in (pregrasp, grasp, squeeze)]
        return torch.cat(ts + Rs + joints, dim=-1)

    def loss(self, context: Tensor, R_s: Tensor, t_s: Tensor, pregrasp: Tensor, grasp: Tensor, squeeze: Tensor) -> HeadLosses:
        """SmoothL1 losses (means over their blocks and the batch), teacher-forced on (R_s, t_s)."""
        pred = self.raw(context, R_s, t_s)
        target = self.targets(R_s, t_s, pregrasp, grasp, squeeze).to(pred.dtype)
        err = F.smooth_l1_loss(pred, target, reduction="none", beta=self.beta)
        return HeadLosses(err[..., :_T_END].mean(), err[..., _T_END:_R_END].mean(), err[..., _R_END:].mean())

    def _joint_limits(self, like: Tensor) -> tuple[Tensor, Tensor]:
        if self._limits is None:
            from ragrasp.hand.limits import joint_limits

            lo, hi = joint_limits()
            self._limits = (torch.as_tensor(lo), torch.as_tensor(hi))
        return self._limits[0].to(like), self._limits[1].to(like)

    def predict(self, context: Tensor, R_s: Tensor, t_s: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(pregrasp, grasp, squeeze) float64 29-vectors (..., 29) for squeeze wrist poses (R_s, t_s)."""
        out = self.raw(context, R_s.to(context.dtype), t_s.to(context.dtype)).to(torch.float64)
        R_s64, t_s64 = R_s.to(torch.float64), t_s.to(torch.float64)
        joints = out[..., _R_END:].unflatten(-1, (N_TRAJ, N_JOINTS))
        if self.clamp_joints:
            lo, hi = self._joint_limits(joints)
            joints = torch.minimum(torch.maximum(joints, lo), hi)
        poses = []
        for k in range(N_TRAJ - 1):
            t = out[..., 3 * k : 3 * k + 3]
            A = out[..., _T_END + 9 * k : _T_END + 9 * k + 9].unflatten(-1, (3, 3))
            if self.frame == "squeeze":
                t = t_s64 + (R_s64 @ t[..., None])[..., 0]
                A = R_s64 @ (A + torch.eye(3, dtype=A.dtype, device=A.device))
            poses.append(rt_to_pose(proper_svd(A), t, joints[..., k, :]))
        poses.append(rt_to_pose(R_s64, t_s64, joints[..., N_TRAJ - 1, :]))
        assert poses[0].shape[-1] == POSE_DIM
        return poses[0], poses[1], poses[2]
