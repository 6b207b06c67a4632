"""Fixtures for tests and smoke runs (real data written to real stores, not mocks).

Owns `synthetic_fixture` (`fixtures`: a small, learnable synthetic grasp store with partial views;
imports only the stores and the hand model) and `model_fingerprint` (a command that records tiny
training runs' losses and samples to compare two checkouts; it sits on top of
`ragrasp.models.training` and is not imported here), and `make_fixture` (a command that writes the
offline peer-format fixture of the `tiny_import` profile: tiny's objects as meshes and its Stage 0
grasps as DexGraspBench files; it runs synthesis, so it lives here and not in `ragrasp.dataset`,
which synthesis imports). Must not import Prefect.
"""
