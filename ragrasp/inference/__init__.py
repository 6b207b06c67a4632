"""Inference on a user's object (`ragrasp grasp`): no Prefect, one trained run, one object.

The public steps, in the order the command runs them (a service calls the same functions):

1. check the request: `check_object_args` (input file kind, units / size / up / camera),
   `check_request` (-k, types, τ, seed, table, verify -> `GraspRequest`), `check_outputs` (no output
   replaces an input or a file the command did not write);
2. read the object: `load_user_object` (mesh or captured cloud -> `UserObject` in our frame);
   `check_table` (a tabletop above the object);
3. the run: `resolve_run`, `run_types` + `check_run_types`, `stage3_settings` ->
   `GraspRequest.with_settings`, then `load_trained` (once per process);
4. compute: `grasp_object` -> `GraspResult`;
5. write: `write_outputs` (Parquet/NPZ, DexGraspBench folder, PNG sheet, summary), `summary_text`.

Modules: `errors` (`InputError`: every failure, one line, exit 2, nothing written), `inputs`
(+ `filecheck`: truncated files), `request`, `runs`, `pipeline`, `outputs`, `cli`. The package imports
nothing itself, so `ragrasp --help` and `ragrasp.inference.cli` stay light (torch loads in `pipeline`).
"""
