"""The test set, read on a finished run: neither a run report nor a speed benchmark.

Owns: `read` (``python -m ragrasp.testset.read --profile P``): runs the test-set flow in a
subprocess, computes Table 4's rows, the paired differences and Table 2's selectors over the
profile's ``test_objects`` and appends one line per read to the test ledger. Imports the library
(config, gai, das, sim); the library never imports it. Must not import Prefect, flows or tasks
(the flow runs in a subprocess).
"""
