"""Report task: the run's Markdown/PNG/Parquet summary, also published as a Prefect artifact."""

from __future__ import annotations

from pathlib import Path

from prefect import task
from prefect.artifacts import create_markdown_artifact

from ragrasp.reports.run_report import write_run_report


@task(name="report-run")
def report_run(run_dir: Path, out_dir: Path, title: str) -> Path:
    page = write_run_report(run_dir, out_dir, title)
    key = "".join(c if c.isalnum() else "-" for c in run_dir.name.lower()).strip("-")
    create_markdown_artifact(key=f"{key}-run-report", markdown=page.read_text(), description=title)
    return page
