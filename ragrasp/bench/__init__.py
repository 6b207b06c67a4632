"""Benchmark commands (`python -m ragrasp.bench.<name>`), never tests: each prints its figures and,
as its last line, one JSON object, with ratios against a baseline measured in the same run.

Owns: evaluator, sampler, synthesis, completion, grasp (inference), gai and das benchmarks. May
import any library package; must not import Prefect, `flows` or `tasks` (the pipeline benchmarks run
the flows in a subprocess).
"""
