"""Old import path of the diffusion baseline (now `ragrasp.models.generators.diffusion`; its
networks in `ragrasp.models.nets.denoiser`)."""

from ragrasp.models.generators.diffusion import GraspDiffusionModel  # noqa: F401
from ragrasp.models.nets.denoiser import Denoiser, cosine_betas, sinusoidal_embedding  # noqa: F401

__all__ = ["Denoiser", "GraspDiffusionModel", "cosine_betas", "sinusoidal_embedding"]
