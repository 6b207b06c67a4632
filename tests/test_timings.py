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



def _burner(cpu_s: float):
    """A bare interpreter burning `cpu_s` CPU seconds (no imports, so it starts fast on a busy box)."""
    import subprocess
    import sys

    code = f"import time\nt = time.process_time()\nwhile time.process_time() - t < {cpu_s}: pass"
    return subprocess.Popen([sys.executable, "-c", code])


def test_stage_records_count_the_cpu_of_reaped_and_live_worker_processes(tmp_path):
    import time

    import psutil

    from ragrasp.reports.timings import utilisation

    clock = StageClock(tmp_path, "p")
    with clock.stage("two workers"):
        procs = [_burner(0.6) for _ in range(2)]
        for p in procs:
            p.wait()  # reaped: their time is in this process's children_* fields
    with clock.stage("live worker"):
        live = _burner(60.0)  # still running when the stage ends
        while sum(psutil.Process(live.pid).cpu_times()[:2]) < 0.3:
            time.sleep(0.05)
    live.terminate()
    live.wait()
    rec = read_timings(tmp_path)[-1]
    assert rec["cores"] >= 1
    assert rec["stages_cpu_s"]["two workers"] >= 1.2  # 2 x 0.6 s burnt in the children
    assert rec["stages_cpu_s"]["live worker"] >= 0.3  # the live child counted while it still ran
    u = utilisation(rec)
    assert u["two workers"] == round(rec["stages_cpu_s"]["two workers"] / (rec["stages_s"]["two workers"] * rec["cores"]), 3)
    section = "\n".join(_timing_section(tmp_path))
    assert "Core utilisation per stage" in section and f"| {rec['cores']} | {u['two workers']:.2f} |" in section
    assert utilisation({"stages_s": {"a": 1.0}, "total_s": 1.0}) == {}  # records from before the field


def test_every_record_names_its_machine_and_the_report_shows_it(tmp_path):
    """Issue #34 item 5: CPU model, BLAS library / kernel / threads and torch's CPU kernel / threads in
    every run's record, so figures that differ across machines can be traced to the machine."""
    import re

    import torch
    from threadpoolctl import threadpool_info

    clock = StageClock(tmp_path, "p")
    with clock.stage("stage 0"):
        pass
    m = read_timings(tmp_path)[0]["machine"]
    assert m["cpu_model"] and m["cpu_model"] != "unknown"
    assert m["torch"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert m["torch"]["num_threads"] == torch.get_num_threads()
    want = re.search(r"BLAS_INFO=([^,\s]+)", torch.__config__.show())  # torch's own (static) BLAS: mkl on x86 wheels
    assert m["torch"]["blas"] == (want.group(1) if want else None)
    blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
    assert [t["internal_api"] for t in m["threadpools"] if t["user_api"] == "blas"] == [i["internal_api"] for i in blas]
    assert all(t["architecture"] in m["blas"] for t in m["threadpools"] if t["user_api"] == "blas")
    section = "\n".join(_timing_section(tmp_path))
    assert "Machine of each run" in section and m["cpu_model"] in section and m["blas"] in section
    assert m["torch"]["cpu_capability"] in section
