"""Grasp synthesis (Stage 0). For now: a close-until-contact power-grasp heuristic that provides the
built-in grasp set of the `tiny` pipeline and evaluator smoke tests."""
