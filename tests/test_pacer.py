"""The simulator's real-time schedule (capsule_sim/pacing.py) driven by a fake clock: the exact
sleeps it asks for, the lateness bins (10 us) it records, the re-anchoring when more than
LATE_REANCHOR behind, and an rtf change. Times are binary fractions, so every value below is
exact in floating point and can be checked by hand."""
from __future__ import annotations

import pytest

from capsule_sim.pacing import LATE_REANCHOR, Pacer


class FakeClock:
    """Wall time that moves only when told to: by `advance` (work done) or by the pacer's sleep
    (which oversleeps by `oversleep`, as a real sleep does)."""

    def __init__(self, now: float = 1000.0, oversleep: float = 0.0) -> None:
        self.now, self.oversleep = now, oversleep
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, delay: float) -> None:
        self.sleeps.append(delay)
        self.now += delay + self.oversleep

    def advance(self, dt: float) -> None:
        self.now += dt


def pacer(rtf: float = 1.0, oversleep: float = 0.0) -> tuple[Pacer, FakeClock]:
    clock = FakeClock(oversleep=oversleep)
    return Pacer(rtf, clock=clock, sleep=clock.sleep), clock


def test_first_deadline_anchors_without_sleeping_then_sleeps_the_model_time_step():
    p, clock = pacer()
    assert p.pace(0.5) is False
    assert clock.sleeps == [] and p.lateness.sum() == 0      # the anchor is no deadline
    assert p.anchor == (1000.0, 0.5)
    clock.advance(0.125)                                      # work done between two messages
    p.pace(0.75)                                              # due 0.25 s after the anchor
    assert clock.sleeps == [0.125]
    assert clock.now == 1000.25
    assert p.lateness[0] == 1 and p.lateness.sum() == 1


@pytest.mark.parametrize("rtf, sleep", [(1.0, 0.5), (2.0, 0.25), (0.5, 1.0)])
def test_sleep_is_model_time_over_real_time_factor(rtf, sleep):
    p, clock = pacer(rtf)
    p.pace(0.0)
    p.pace(0.5)
    assert clock.sleeps == [sleep]


def test_oversleep_lands_in_its_10_us_bin():
    # 2**-14 s = 61.04 us late: bin 6
    p, clock = pacer(oversleep=2.0 ** -14)
    p.pace(0.0)
    p.pace(0.25)
    p.pace(0.5)
    assert clock.sleeps == [0.25, 0.25 - 2.0 ** -14]           # the schedule, not the last wake-up, sets the next
    assert p.lateness[6] == 2 and p.lateness.sum() == 2


def test_late_within_limit_keeps_the_schedule():
    p, clock = pacer()
    p.pace(0.0)
    clock.advance(0.25 + 2.0 ** -5)                           # 31.25 ms behind the 0.25 s deadline
    assert p.pace(0.25) is False
    assert clock.sleeps == [] and p.lateness[3125] == 1
    p.pace(0.5)                                               # catches up on the old anchor
    assert clock.sleeps == [0.25 - 2.0 ** -5]
    assert p.anchor == (1000.0, 0.0)


def test_later_than_late_reanchor_restarts_the_schedule_from_now():
    assert LATE_REANCHOR == 0.1
    p, clock = pacer()
    p.pace(0.0)
    clock.advance(0.25 + 0.125)                              # 125 ms behind: more than LATE_REANCHOR
    assert p.pace(0.25) is True
    assert p.anchor == (1000.375, 0.25)
    assert p.lateness[10000] == 1                              # beyond 100 ms: the last bin
    p.pace(0.5)                                               # 0.25 s after the new anchor, no burst
    assert clock.sleeps == [0.25]
    assert p.lateness[0] == 1


def test_rtf_change_reanchors_and_applies_from_the_next_deadline():
    p, clock = pacer(1.0)
    p.pace(0.0)
    p.pace(0.5)
    clock.advance(2.0)                                        # as a pause: far behind, but
    p.set_rtf(4.0)                                            # a restart is no lateness
    assert p.pace(0.75) is False
    assert p.anchor == (1002.5, 0.75)
    p.pace(1.75)
    assert clock.sleeps == [0.5, 0.25]
    assert p.lateness.sum() == 2 and p.lateness[0] == 2


def test_summary_reads_percentiles_off_the_histogram():
    p, clock = pacer()
    assert p.summary() is None
    p.pace(0.0)
    p.pace(0.25)                                              # on time: bin 0
    p.pace(0.5)                                               # on time: bin 0
    clock.advance(0.25 + 2.0 ** -14)
    p.pace(0.75)                                              # 61 us late: bin 6
    clock.advance(0.25 + 0.125)
    p.pace(1.0)                                               # 125 ms late: the last bin
    # 4 deadlines: the 2nd (p50) is in bin 0; the 3.96th (p99) and the worst in bin 10000
    assert p.summary() == "lateness p50 0.00 ms, p99 100.00 ms, max 100.00 ms+ over 4 deadlines"
