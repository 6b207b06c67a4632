"""MuJoCo simulation: scene building, the DexGraspBench-style grasp evaluator, metrics, rendering."""
