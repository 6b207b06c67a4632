"""Fixtures for tests and smoke runs (real data written to real stores, not mocks).

Owns `synthetic_fixture` (a small, learnable synthetic grasp store with partial views). May import
the stores and the hand model; must not import Prefect, the training loop or the models.
"""

from ragrasp.testing.fixtures import synthetic_fixture

__all__ = ["synthetic_fixture"]
