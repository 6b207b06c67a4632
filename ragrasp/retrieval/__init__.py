"""Retrieval for RAGrasp's GAI (paper eqs. 9-11): global features of the training scenes' completed
clouds, squared-L2 distances, per-query rankings and the retrieved successful grasps.

Owns: the retrieval index (features + scene ids) and `retrieve` over a D^succ store. Must not import
Prefect, the flows, or the type selector (DAS reads the index, never the other way round).
"""
