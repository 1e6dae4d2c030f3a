"""core.filter.stamp_resets without ROS: the ukf node's reset_on_time_jump and
reset_after_rejected decisions, alone and driving a real OrientationUKF."""
from __future__ import annotations

from ukf_orientation.core.filter.params import FilterParams
from ukf_orientation.core.filter.stamp_resets import StampResetPolicy
from ukf_orientation.core.filter.ukf import OrientationUKF, StepResult

REST = ((0.0, 0.0, 9.81), (0.0, 0.0, 0.0))


def test_a_jump_back_beyond_the_threshold_resets_a_smaller_one_does_not():
    p = StampResetPolicy(time_jump=1.0, after_rejected=100)
    assert p.check(5.0, None) is None                 # not initialised: nothing to reset
    assert p.check(9.5, 10.0) is None                 # 0.5 s back: the filter rejects it
    assert p.check(9.0, 10.0) is None                 # exactly the threshold: not beyond
    why = p.check(8.9, 10.0)
    assert why is not None and "time jumped back by 1.100 s" in why
    assert "reset_on_time_jump 1 s" in why


def test_a_run_of_non_advancing_stamps_resets_once_it_reaches_the_count():
    p = StampResetPolicy(time_jump=10.0, after_rejected=3)
    for _ in range(3):
        assert p.check(9.9, 10.0) is None
        p.record(StepResult.REJECTED_DT)
    assert p.rejected_in_a_row == 3
    assert p.check(10.5, 10.0) is None                # this one advances: no reset
    why = p.check(10.0, 10.0)                          # equal stamp: does not advance
    assert why is not None and "3 samples in a row did not advance past 10.000000" in why
    assert p.rejected_in_a_row == 0                   # the count starts over


def test_record_counts_only_non_advancing_stamps_and_a_taken_sample_ends_the_run():
    p = StampResetPolicy(after_rejected=5)
    p.record(StepResult.REJECTED_DT)
    p.record(StepResult.REJECTED_NONFINITE)            # changes nothing
    p.record(StepResult.REJECTED_DT)
    assert p.rejected_in_a_row == 2
    for taken in (StepResult.UPDATED, StepResult.GAP, StepResult.RESET,
                  StepResult.INITIALIZED):
        p.record(StepResult.REJECTED_DT)
        p.record(taken)
        assert p.rejected_in_a_row == 0, taken
    p.record(StepResult.REJECTED_DT)
    p.reset()
    assert p.rejected_in_a_row == 0


def test_zero_after_rejected_never_resets_and_thresholds_change_at_run_time():
    p = StampResetPolicy(time_jump=1.0, after_rejected=0)
    for _ in range(1000):
        p.record(StepResult.REJECTED_DT)
    assert p.check(10.0, 10.0) is None
    p.after_rejected = 10
    assert p.check(10.0, 10.0) is not None
    p.time_jump = 100.0
    assert p.check(50.0, 100.0) is None and p.check(-0.5, 100.0) is not None


def test_the_policy_lets_a_filter_follow_a_short_looping_stream():
    """A 0.3 s stream looped: never a jump of more than 1 s, so only the run of rejected
    stamps gets the filter going again; without the policy it rejects every later loop."""
    stamps = [0.01 * k for k in range(30)] * 4
    results = {}
    for after in (0, 10):
        ukf = OrientationUKF(FilterParams())
        policy = StampResetPolicy(time_jump=1.0, after_rejected=after)
        resets = taken = 0
        for t in stamps:
            if policy.check(t, ukf.stamp) is not None:
                ukf.reset()
                resets += 1
            r = ukf.update(t, *REST)
            policy.record(r)
            taken += r is not StepResult.REJECTED_DT
        results[after] = (resets, taken)
    assert results[0] == (0, 30)                      # only the first loop
    resets, taken = results[10]
    assert resets == 3 and taken == 30 + 3 * (30 - 10), results


def test_reset_points_are_where_the_node_resets():
    """The offline commands' view of a stream (reset_points) is what the node does with it
    sample by sample: the same policy object deciding before each update, the filter's own
    stamp rule after it (random stamps with jumps back, repeats, non-finite samples)."""
    import numpy as np

    from ukf_orientation.core.filter.stamp_resets import reset_points
    from ukf_orientation.core.filter.ukf import OrientationUKF

    rng = np.random.default_rng(3)
    for trial in range(12):
        n = 250
        steps = rng.choice([0.01, 0.0, -0.005, -2.0, -0.5], size=n, p=[0.8, 0.07, 0.07, 0.03, 0.03])
        ts = 100.0 + np.cumsum(steps)
        usable = rng.random(n) > 0.05
        policy = StampResetPolicy(time_jump=1.0, after_rejected=4)
        f = OrientationUKF()
        node = []
        for i, t in enumerate(ts):
            why = policy.check(float(t), f.stamp)
            if why is not None:
                node.append((i, why))
                f.reset()
            accel = (0.0, 0.0, 9.81) if usable[i] else (np.nan, 0.0, 9.81)
            policy.record(f.update(float(t), accel, (0.0, 0.0, 0.0)))
        offline = reset_points(ts, usable, StampResetPolicy(time_jump=1.0, after_rejected=4))
        assert offline == node, trial
    assert reset_points(np.arange(10.0)) == []
