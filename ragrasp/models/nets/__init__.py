"""Neural networks of the learning core, plain torch modules with no training or I/O.

Owns the object encoder (`encoder`, with its retrieval metrics and the SupCon loss), the
conditional Moebius flow on SO(3) x R^3 (`flow/`), the pose heads (`heads`), the diffusion
baseline's denoiser (`denoiser`) and the point-cloud completion network (`completion`). Must not
import the generators (`ragrasp.models.generators`), the training loop, checkpoints, the stores or
anything above them; only torch, numpy and `ragrasp.hand` (joint limits, pose layout).
"""
