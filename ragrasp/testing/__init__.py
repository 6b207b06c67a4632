"""Fixtures for tests and smoke runs (real data written to real stores, not mocks).

Owns `synthetic_fixture` (`fixtures`: a small, learnable synthetic grasp store with partial views;
imports only the stores and the hand model) and `model_fingerprint` (a command that records tiny
training runs' losses and samples to compare two checkouts; it sits on top of
`ragrasp.models.training` and is not imported here). Must not import Prefect.
"""
