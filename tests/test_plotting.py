"""Figures drawn from several threads at once (Prefect's thread task runners do that: two trainings
ending together each write their loss curves)."""

from concurrent.futures import ThreadPoolExecutor

from ragrasp.models.curves import write_curves


def _history(n: int = 20) -> list[dict]:
    return [{"step": i, "split": "train" if i % 5 else "val", "loss": 1.0 / (i + 1), "nll": 0.5, "trans": 10.0 ** -(i % 4),
             "rot": 0.1 * (i + 1), "joint": 1e-3 * (i + 1)} for i in range(n)]  # fmt: skip


def test_loss_curves_from_many_threads_at_once_all_get_written(tmp_path):
    """Without the plotting lock, concurrent log-scale tick labels raised pyparsing's ParseException
    inside matplotlib's mathtext parser (the chain test's two training tasks, CI Dec 21)."""
    outs = [tmp_path / f"run{i}" for i in range(12)]
    for d in outs:
        d.mkdir()
    with ThreadPoolExecutor(max_workers=6) as pool:
        done = list(pool.map(lambda d: write_curves(_history(), d, title=f"{d.name} 10^{{-1}}"), outs))
    assert [png.stat().st_size > 0 for _, png in done] == [True] * len(outs)
