"""The learning core: grasp generators, their networks, training, checkpoints, sampling, evaluation.

Rooms: `nets/` (plain torch networks: encoder, flow/, heads, denoiser, completion net),
`generators/` (the generator interface, per-kind configs, registry; nflow and the diffusion
baseline), `fit` (the one training loop), `checkpoints` (checkpoint formats, `load_model`),
`train_config` / `data` / `curves` / `training` (grasp-generator runs on a grasp store),
`completion` / `pairs` (the completion network's data and runs), `contrastive` (the encoder's
retrieval training), `sampling` / `evaluation` (trained models -> grasp store -> Table 3). The
package must not import Prefect, `tasks/` or `flows/`; `fit` imports no model, and lower rooms
never import higher ones (nets < generators < checkpoints < training < sampling < evaluation).
Kept import-free on purpose: import the sub-modules directly.
"""
