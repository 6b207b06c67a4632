"""ragrasp.bench.learning's part timers: a part timed inside another is not counted twice, and the
shares of a stage add up to one (the rest is 'other')."""

from __future__ import annotations

import time

from ragrasp.bench.learning import Timers


def test_nested_parts_are_counted_once_and_shares_sum_to_one():
    timers = Timers()
    inner = timers.wrap("encoder", lambda: time.sleep(0.05))

    def outer():
        time.sleep(0.03)
        inner()

    t0 = time.perf_counter()
    timers.wrap("completion", outer)()
    time.sleep(0.02)
    total = time.perf_counter() - t0
    assert 0.045 <= timers.seconds["encoder"] < 0.2
    assert 0.025 <= timers.seconds["completion"] < 0.075  # its own 30 ms; with the inner 50 ms it would be >= 80
    shares = timers.shares(total)
    assert set(shares) == {"completion", "encoder", "other"} and abs(sum(shares.values()) - 1) < 1e-3
    assert shares["other"] > 0  # the 20 ms outside every part
