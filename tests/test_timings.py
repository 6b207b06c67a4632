"""Stage timings survive an interrupted run: the record is rewritten after every stage."""

import json

import pytest

from ragrasp.reports.run_report import _timing_section
from ragrasp.reports.timings import StageClock, from_empty_minutes, read_timings


def test_an_interrupted_run_keeps_its_finished_stages_and_counts_towards_from_empty_time(tmp_path):
    first = StageClock(tmp_path, "p")
    with first.stage("stage 0"):
        pass
    with pytest.raises(RuntimeError):
        with first.stage("training"):
            raise RuntimeError("killed")  # the run dies here and never calls save()
    runs = read_timings(tmp_path)
    assert len(runs) == 1 and runs[0]["complete"] is False and set(runs[0]["stages_s"]) == {"stage 0", "training"}
    assert from_empty_minutes(runs) != from_empty_minutes(runs)  # NaN: no complete run yet

    second = StageClock(tmp_path, "p")  # the resumed run
    with second.stage("stage 0"):
        pass
    assert len(read_timings(tmp_path)) == 2  # its own record replaced after each stage, the first one kept
    second.save()
    runs = read_timings(tmp_path)
    assert [r["complete"] for r in runs] == [False, True] and runs[0]["run_id"] != runs[1]["run_id"]
    assert from_empty_minutes(runs) == round((runs[0]["total_s"] + runs[1]["total_s"]) / 60, 2)
    section = "\n".join(_timing_section(tmp_path))
    assert section.count("*interrupted*") == 2  # the header's legend and the first run's row
    # a history written before records had `complete` reads as complete runs
    (tmp_path / "timings.json").write_text(json.dumps([{"stages_s": {}, "total_s": 120.0, "started": "x", "commit": "c"}]))
    assert from_empty_minutes(read_timings(tmp_path)) == 2.0
