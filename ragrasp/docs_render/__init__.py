"""Renderers of the committed docs, not run reports: the generated blocks of README.md,
docs/results/history.md and docs/performance.md, from committed report files and benchmark records.

Owns: `sync` (the marked ``<!-- docs_sync:NAME -->`` blocks: rewrite, ``--check``, ``--record``;
``python -m ragrasp.docs_render.sync``), `benchmark_records` (docs/results/benchmarks.jsonl: one
line per recorded measurement) and `benchmarks` (the performance page's tables from those records).
Reads committed files only (never a run directory's live artifacts, never a model); must not import
Prefect, flows or tasks.
"""
