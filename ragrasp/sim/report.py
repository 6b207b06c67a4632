"""Markdown rendering of evaluation metrics (for artifacts, reports and the CLI)."""

from __future__ import annotations

import pyarrow as pa

_LABELS = {
    "n_grasps": "grasps", "n_scenes": "object x scale scenes", "gsr": "GSR", "osr": "OSR",
    "mean_pd": "PD [mm]", "mean_spd": "SPD [mm]", "mean_contact_num": "contact number",
    "mean_contact_dist": "contact distance [mm]", "mean_cdc": "CDC [mm]", "mean_delta_pos": "delta pos [mm]",
    "mean_delta_angle": "delta angle [deg]", "diversity": "D (PC1 ratio, lower = more diverse)",
}  # fmt: skip
_MM = {"mean_pd", "mean_spd", "mean_contact_dist", "mean_cdc", "mean_delta_pos"}


def format_value(key: str, value: float) -> str:
    if key in ("n_grasps", "n_scenes"):
        return str(int(value))
    if key in ("gsr", "osr"):
        return f"{100 * value:.1f} %"
    return f"{value * 1000:.2f}" if key in _MM else f"{value:.3f}"


def metrics_markdown(title: str, agg: dict, scenes: pa.Table | None = None, max_rows: int = 30) -> str:
    lines = [f"# {title}", "", "| metric | value |", "|---|---|"]
    lines += [f"| {_LABELS.get(k, k)} | {format_value(k, v)} |" for k, v in agg.items()]
    if scenes is not None and scenes.num_rows:
        lines += ["", "| scene | grasps | successes |", "|---|---|---|"]
        for row in scenes.to_pylist()[:max_rows]:
            lines.append(f"| {row['scene_id']} | {row['n_grasps']} | {row['n_success']} |")
        if scenes.num_rows > max_rows:
            lines.append(f"| ... {scenes.num_rows - max_rows} more | | |")
    return "\n".join(lines) + "\n"
