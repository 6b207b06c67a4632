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

from ragrasp.das.data import DasTrainingData, SuccessTable, build_training_data, retrieved_rates
from ragrasp.das.model import SelectorConfig, TypeSelectorNet
from ragrasp.das.select import (
    DasSelector,
    OracleSelector,
    RandomSelector,
    SingleLabelSelector,
    TABLE2_TAUS,
    TypeSelector,
    candidate_mask,
    retrieved_inputs,
    saturation_logit,
    select_types,
    standard_selectors,
)
from ragrasp.das.tables import fig6_table, table2, table2_markdown, types_per_object, write_fig6, write_table2
from ragrasp.das.train import load_selector, train_selector

__all__ = [
    "DasSelector",
    "DasTrainingData",
    "OracleSelector",
    "RandomSelector",
    "SelectorConfig",
    "SingleLabelSelector",
    "SuccessTable",
    "TABLE2_TAUS",
    "TypeSelector",
    "TypeSelectorNet",
    "build_training_data",
    "candidate_mask",
    "fig6_table",
    "load_selector",
    "retrieved_inputs",
    "retrieved_rates",
    "saturation_logit",
    "select_types",
    "standard_selectors",
    "table2",
    "table2_markdown",
    "train_selector",
    "types_per_object",
    "write_fig6",
    "write_table2",
]
