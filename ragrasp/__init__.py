"""ragrasp: retrieval-augmented dexterous grasp generation for the Shadow Hand, proven in MuJoCo.

The package is plain library code (no Prefect import); `tasks/` and `flows/` wrap it.
"""

__version__ = "0.1.0"
