"""ragrasp.studies.fingerprint: equal content in two storage roots digests equal (wall times, absolute paths
and writer metadata left out); any changed value, row or scene is reported with its file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from ragrasp.atomic import write_parquet


def _run(root: Path, gsr: float = 50.0, wall: float = 1.0, extra_row: bool = False) -> Path:
    run = root / "runs" / "tiny"
    rows = {"method": ["Base", "Base+Comp"], "gsr": [gsr, 12.5], "time_s": [wall, wall * 2],
            "note": [f"{root}/x.parquet", "ok"]}  # fmt: skip
    if extra_row:
        rows = {k: v + v[:1] for k, v in rows.items()}
    write_parquet(pa.table(rows).replace_schema_metadata({"protocol_hash": "abc", "written": str(wall)}),
                  run / "gai" / "table4.parquet")  # fmt: skip
    (run / "gai").mkdir(parents=True, exist_ok=True)
    (run / "gai" / "table4.md").write_text(f"| Base | {gsr} |\nresults in {root}/runs/tiny/gai\n")
    (run / "gai" / "index").mkdir(parents=True, exist_ok=True)
    np.save(run / "gai" / "index" / "features.npy", np.arange(6, dtype=np.float32).reshape(2, 3))
    return run


def test_same_content_in_two_roots_matches(tmp_path, capsys):
    from ragrasp.studies.fingerprint import fingerprint_run, main

    a, b = _run(tmp_path / "a", wall=1.0), _run(tmp_path / "b", wall=7.5)
    fa, fb = fingerprint_run(a), fingerprint_run(b)
    assert fa["table4"] == fb["table4"] and fa["table4.md"] == fb["table4.md"]
    assert fa["retrieval index"] == fb["retrieval index"] and fa["table2"] == {"missing": True}
    assert main([str(a), "--compare", str(b)]) == 0
    out = capsys.readouterr().out
    lines = {line.split("  ")[0]: line.split()[-1] for line in out.splitlines() if "  " in line}
    assert lines["table4"] == lines["table4.md"] == lines["retrieval index"] == "match"
    assert "DIFFER" not in out and "of 24 artifacts match" in out


@pytest.mark.parametrize("change", [dict(gsr=50.0 + 1e-9), dict(gsr=51.0), dict(extra_row=True)])
def test_a_changed_value_or_row_differs_and_names_the_file(tmp_path, capsys, change):
    from ragrasp.studies.fingerprint import fingerprint_run, main

    a, b = _run(tmp_path / "a"), _run(tmp_path / "b", **change)
    fa, fb = fingerprint_run(a), fingerprint_run(b)
    assert fa["table4"]["exact"] != fb["table4"]["exact"]
    tiny = change.get("gsr") == 50.0 + 1e-9
    assert (fa["table4"]["r6"] == fb["table4"]["r6"]) == tiny  # a last-bits change is told apart
    assert main([str(a), "--compare", str(b), "--files"]) == 1
    out = capsys.readouterr().out
    assert ("match at 6 digits" if tiny else "DIFFER") in out and "gai/table4.parquet: " in out


def test_missing_run_folder_is_a_clear_error(tmp_path, capsys):
    from ragrasp.studies.fingerprint import main

    assert main([str(tmp_path / "nope")]) == 2
    assert "not a run folder" in capsys.readouterr().err
