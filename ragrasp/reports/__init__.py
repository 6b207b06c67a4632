"""Run reports: the Markdown (+ PNG + Parquet) summary of one pipeline run, built only from the
artifacts the stages wrote under the run directory (never from numbers typed by hand).

Owns: stage timings of a run and the report writer. Must not import Prefect, flows or tasks; reads
files, imports no model code. The README / docs renderers are not run reports: `ragrasp.docs_render`;
nor is the test-set reader: `ragrasp.testset`.
"""
