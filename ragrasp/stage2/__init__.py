"""Stage II at inference: type plans for test scenes from a trained selector (DAS or a baseline),
the glue between the DAS library (`ragrasp.das`, model-free) and GAI sampling (`ragrasp.gai`).

Owns: turning selectors' per-grasp type draws into per-scene GAI sampling plans, the oracle's
success table. The one held-out measurement of a head-1 variant chosen on validation is a study
(`ragrasp.studies.stage2_held_out`). Must not import Prefect, flows or tasks.
"""
