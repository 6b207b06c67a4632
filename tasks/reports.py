"""Report task: the run's Markdown/PNG/Parquet summary and the static HTML report
(`storage/reports/<run>/index.html`), the same content also published as Prefect artifacts."""

from __future__ import annotations

import math
from pathlib import Path

from prefect import task
from prefect.artifacts import create_link_artifact, create_markdown_artifact, create_table_artifact

from ragrasp.objects.config import ObjectSetConfig
from ragrasp.reports.html_report import report_dir, write_html_report
from ragrasp.reports.run_report import write_run_report


def _clean(rows: list[dict]) -> list[dict]:
    """Prefect table artifacts are JSON: NaN becomes None, other values pass through."""
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]


@task(name="report-run")
def report_run(run_dir: Path, out_dir: Path, title: str, objects_cfg: ObjectSetConfig | None = None) -> Path:
    page = write_run_report(run_dir, out_dir, title)
    key = "".join(c if c.isalnum() else "-" for c in run_dir.name.lower()).strip("-")
    create_markdown_artifact(key=f"{key}-run-report", markdown=page.read_text(), description=title)
    lookup = None
    if objects_cfg is not None:
        from tasks.objects import object_set

        lookup = object_set(objects_cfg).get
    html = write_html_report(run_dir, report_dir(run_dir), title, lookup=lookup)
    for name, rows in html.tables.items():
        if rows:
            create_table_artifact(key=f"{key}-report-{name.replace('_', '-')}", table=_clean(rows),
                                  description=f"{title}: {name}")  # fmt: skip
    create_link_artifact(key=f"{key}-html-report", link=html.page.resolve().as_uri(), link_text=str(html.page),
                         description=f"{title}: static HTML report ({len(html.images)} images, sections: "
                                     + ", ".join(html.sections) + ")")  # fmt: skip
    print(f"html report: {html.page}")
    return page
