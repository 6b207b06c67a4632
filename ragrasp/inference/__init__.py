"""Inference on a user's object (`ragrasp grasp`): no Prefect, one trained run, one object.

The public steps, in the order the command runs them (a service calls the same functions):

1. check the request: `check_object_args` (input file kind, units / size / up / camera),
   `check_request` (-k, types, τ, seed, table, verify -> `GraspRequest`), `check_outputs` (no output
   replaces an input or a file the command did not write);
2. read the object: `load_user_object` (mesh or captured cloud -> `UserObject` in our frame);
   `check_table` (a tabletop above the object);
3. the models: `resolve_source` (``--bundle``, ``--run``, the best run in storage, else the shipped
   bundle: a `TrainedRun` or a `ragrasp.inference.bundle` `Bundle`), `source_types` + `check_run_types`,
   `source_settings` -> `GraspRequest.with_settings`, then `load_source` (once per process; for a run
   folder that is `resolve_run` / `run_types` / `stage3_settings` / `load_trained`);
4. compute: `grasp_object` -> `GraspResult`;
5. write: `write_outputs` (Parquet/NPZ, DexGraspBench folder, PNG sheet, summary), `summary_text`.

Modules: `errors` (`InputError`: every failure, one line, exit 2, nothing written), `inputs`
(+ `filecheck`: truncated files), `request`, `runs`, `sources`, `pipeline`, `outputs`, `cli`. The names above are
importable from the package; each loads its module on first use (PEP 562), so `ragrasp --help` and
the argument checks of `ragrasp.inference.cli` never import torch (only `pipeline` does).
"""

from ragrasp.lazy import lazy_exports

_WHERE = {
    "InputError": "errors", "UserObject": "inputs", "check_object_args": "inputs", "check_table": "inputs",
    "input_kind": "inputs", "load_user_object": "inputs", "GraspRequest": "request", "check_request": "request",
    "check_run_types": "request", "Stage3Settings": "runs", "TrainedRun": "runs", "find_runs": "runs",
    "resolve_run": "runs", "run_types": "runs", "stage3_settings": "runs", "check_outputs": "outputs",
    "summary_text": "outputs", "write_outputs": "outputs", "GraspResult": "pipeline", "LoadedRun": "pipeline",
    "grasp_object": "pipeline", "load_trained": "pipeline", "resolve_source": "sources", "source_types": "sources",
    "source_settings": "sources", "load_source": "sources",
}  # fmt: skip
__getattr__, __dir__, __all__ = lazy_exports(__name__, _WHERE)
