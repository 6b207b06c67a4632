"""DAS, RAGrasp's Diversity-Aware grasp-type Selection (paper §3.4, Table 2, Fig. 6): the library.

Owns:
  * ``data``      the Stage I ledger -> per-scene x per-type `SuccessTable`; leave-self-out training
                  rows ``[f_i, s^retr_i]`` (`build_training_data`) and test-time retrieved rates
                  (`retrieved_rates`, k nearest distinct objects, 1/d-weighted, NaN-aware);
  * ``model``     `TypeSelectorNet`: shared residual MLP backbone, head 1 multi-label (BCE with
                  logits), head 2 single-label (CE); kind "single" = the Dexonomy-style classifier
                  on the global feature alone; standardisation and NaN fill stored as buffers;
  * ``train``     `train_selector` (seeded, batch = f(seed, step), atomic checkpoints, exact resume,
                  loss curves) and `load_selector`; head-1 targets are each type's success rate over the
                  object's best (``relative``; ``soft`` rates and thresholded rates are the alternatives);
  * ``select``    the selection rule `select_types` (head 1 >= τ -> uniform per grasp, else head-2
                  argmax; τ semantics incl. τ = 1.0 documented there), `retrieved_inputs` (test-time
                  s^retr as the net was trained) and the baselines `SingleLabelSelector`,
                  `RandomSelector`, `OracleSelector`, `DasSelector` (`standard_selectors`: Table 2's set);
  * ``tables``    Table 2 (Parquet + Markdown, object-bootstrap 95 % CIs, types / object) and Fig. 6
                  (GSR and D against τ, Parquet + PNG);
  * ``validate``  settings and τ chosen on a validation split of the *training* objects (no simulation,
                  no held-out data): `operating_points` gives Table 2's "Ours(div)" / "Ours(succ)" τ;
                  ``python -m ragrasp.studies.das_validate`` compares head-1 target variants on a finished run.

Studies of the method (synthetic ledgers with a known truth, the head-1 target experiment) live in
`ragrasp.studies` (``das_synthetic``, ``das_experiment``); this package never imports them.

Must not import: Prefect, ``flows``, ``tasks``, nor the grasp-model training / sampling code (the
pipeline wires this library in, never the other way round). It reads ``ragrasp.retrieval``
(the index), ``ragrasp.sim.intervals`` / ``ragrasp.sim.metrics`` (table metrics),
``ragrasp.dataset.schema`` (type ids) and ``ragrasp.atomic``.
"""

from ragrasp.lazy import lazy_exports

_WHERE = {
    "DasTrainingData": "data", "SuccessTable": "data", "build_training_data": "data", "retrieved_rates": "data",
    "SelectorConfig": "model", "TypeSelectorNet": "model", "DasSelector": "select", "OracleSelector": "select",
    "RandomSelector": "select", "SingleLabelSelector": "select", "TABLE2_TAUS": "select", "TypeSelector": "select",
    "candidate_mask": "select", "retrieved_inputs": "select", "saturation_logit": "select", "select_types": "select",
    "standard_selectors": "select", "fig6_table": "tables", "table2": "tables", "table2_markdown": "tables",
    "types_per_object": "tables", "write_fig6": "tables", "write_table2": "tables", "load_selector": "train",
    "train_selector": "train",
}  # fmt: skip
__getattr__, __dir__, __all__ = lazy_exports(__name__, _WHERE)
