"""RAGrasp's generative-augmented initialisation (GAI, paper §3.3): the pieces between a trained flow
and its retrieval-initialised samples.

Owns: completion training on the *training* split (`completion_stage`), the conditioning clouds and
global features of scenes (`conditioning`), Stage I data collection into the model-generated success
set D^succ with its attempt ledger (`collect`), retrieval of successful grasps from a grasp bank
(`retrieve`), GAI sampling (`sampler`) and the paper's GAI ablation / Fig. 5 report (`ablation`).
Must not import Prefect, `flows`, `tasks` or the DAS type selector (`ragrasp.das` may import this
package, never the other way round).
"""
