import pytest

from pbn_safety.config import SafetyConfig
from pbn_safety.late_periods import LatePeriods


def run(rule: LatePeriods, pattern) -> tuple[int, str] | None:
    """(index, reason) of the first period whose step() said halt, or None."""
    for i, late in enumerate(pattern):
        why = rule.step(bool(late))
        if why:
            return i, why
    return None


def test_late_periods_in_a_row_halt_at_max_run():
    got = run(LatePeriods(20), [0] * 30 + [1] * 25)
    assert got is not None and got[0] == 30 + 19 and "missed 20 consecutive" in got[1]


def test_a_chain_answering_under_the_fraction_halts_within_one_window():
    """Late 11 of every 20 periods, at most 2 in a row (a flood's pattern): the run rule never
    fires, the fraction rule does once a whole window is counted."""
    pattern = ([1, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1] * 10)  # 11 of 20 late
    got = run(LatePeriods(20, 0.5), pattern)
    assert got is not None and got[0] == 19, got
    assert "missed 11 of the last 20" in got[1] and "max_late_fraction = 0.5" in got[1]
    assert run(LatePeriods(20, 1.0), pattern) is None  # 1: no such halt


def test_exactly_the_fraction_late_keeps_running():
    pattern = [1, 0] * 200  # half of every window late: not more than half
    rule = LatePeriods(50, 0.5)
    assert run(rule, pattern) is None
    assert rule.late == 200 and rule.run_max == 1


def test_the_window_counts_only_periods_since_the_reset():
    """After a resume the old late periods do not count: the window fills afresh."""
    rule = LatePeriods(10, 0.5)
    assert run(rule, [1, 1, 1, 1, 0, 1, 0]) is None
    rule.reset()
    assert run(rule, [0] * 5 + [1, 0, 1, 0, 1]) is None  # 3 of the 10 since the reset
    assert rule.late == 8  # (the whole run's count stays)


def test_zero_max_run_switches_both_rules_off():
    rule = LatePeriods(0, 0.5)
    assert run(rule, [1] * 1000) is None and rule.late == 1000 and rule.run_max == 1000


@pytest.mark.parametrize("bad", [(-1, 0.5), (10, 0.0), (10, 1.5)])
def test_bad_limits_are_refused(bad):
    with pytest.raises(ValueError):
        LatePeriods(*bad)


def test_the_shipped_defaults_halt_a_chain_answering_under_half_its_periods():
    s = SafetyConfig()
    assert (s.max_late_periods, s.max_late_fraction) == (50, 0.5)
    got = run(LatePeriods(s.max_late_periods, s.max_late_fraction), [1, 1, 0] * 100)  # 2/3 late
    assert got is not None and got[0] < 2 * s.max_late_periods
