"""RateSlots: one record per 1/rate slot, at exactly the rate on average whatever the jitter."""

from __future__ import annotations

import random

from agent.records.slots import RateSlots


def test_one_per_slot_at_the_rate_despite_jitter():
    rng = random.Random(3)
    slots = RateSlots(10.0)
    ticks = [100.0 + k * 0.02 + rng.uniform(-0.004, 0.004) for k in range(5000)]  # 100 s of 50 Hz ticks
    kept = [t for t in ticks if slots.due(t)]
    assert abs(len(kept) - 1000) <= 1
    assert len({int(t * 10.0) for t in kept}) == len(kept)  # never two in one slot


def test_no_rate_keeps_everything():
    for s in (RateSlots(None), RateSlots(0.0)):
        assert all(s.due(t) for t in (1.0, 1.0, 1.001))
