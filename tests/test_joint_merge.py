"""The whole arm's joint state from its sources (fmtej_controller.joint_merge)."""

import math

import pytest

from fmtej_controller.joint_merge import JointMerge


def test_the_merge_waits_for_every_joint_and_takes_each_ones_newest_sample():
    merge = JointMerge(['shoulder', 'elbow'], max_age_s=0.5)
    merge.store(['shoulder'], [0.1], [0.2], [0.3], 1_000, now=10.0)
    assert merge.merged(10.0) == ([], 'no elbow sample yet')
    # The camera's shoulder has its own name and is not the arm's shoulder.
    merge.store(['shoulder_vision', 'elbow'], [9.9, 1.2], [], [], 2_000, now=10.1)
    samples, why = merge.merged(10.1)
    assert why == '' and [s.position for s in samples] == [0.1, 1.2]
    assert samples[0].effort == 0.3 and math.isnan(samples[1].velocity)
    assert max(s.stamp_ns for s in samples) == 2_000
    merge.store(['shoulder'], [0.15], [0.0], [0.0], 3_000, now=10.2)
    assert [s.position for s in merge.merged(10.2)[0]] == [0.15, 1.2]


def test_a_stale_joint_stops_the_merge_and_bad_names_are_refused():
    merge = JointMerge(['shoulder', 'elbow'], max_age_s=0.5)
    merge.store(['shoulder', 'elbow'], [0.0, 0.0], [0.0, 0.0], [], 0, now=0.0)
    assert merge.merged(0.4)[1] == ''
    assert merge.merged(0.7) == ([], 'the shoulder sample is 0.70 s old')
    with pytest.raises(ValueError, match='distinct'):
        JointMerge(['a', 'a'])
