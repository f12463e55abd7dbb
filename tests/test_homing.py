"""Shoulder homing's pure rules (fmtej_controller.homing): the reference, the file, the check."""

import datetime
import math

import pytest

from fmtej_controller import homing


def test_the_offset_makes_the_encoder_read_the_reference():
    offset = homing.home_offset(0.25, 2.32)
    assert offset + 2.32 == pytest.approx(0.25)
    with pytest.raises(homing.HomingError, match='non-finite'):
        homing.home_offset(math.nan, 1.0)


def test_the_vision_reference_is_the_mean_of_recent_still_samples():
    samples = [(9.0, 5.0)] + [(10.0 - 0.05 * k, 0.400 + 0.001 * (k % 2)) for k in range(8)]
    # The old sample (9.0 s, 5 rad) is outside the 0.5 s window and does not count.
    assert homing.vision_reference(samples, now=10.0) == pytest.approx(0.4005)


def test_the_vision_reference_refuses_too_few_or_moving_samples():
    few = [(10.0, 0.4), (9.9, 0.4)]
    with pytest.raises(homing.HomingError, match='needs 5 camera samples.*got 2'):
        homing.vision_reference(few, now=10.0)
    moving = [(10.0 - 0.05 * k, 0.4 + 0.01 * k) for k in range(8)]
    with pytest.raises(homing.HomingError, match='moved by 0.0700 rad'):
        homing.vision_reference(moving, now=10.0)


def test_a_home_file_round_trips_and_a_missing_one_is_none(tmp_path):
    path = tmp_path / 'deep' / 'home.yaml'
    assert homing.load_home(path) is None
    record = homing.new_record(-0.68, 'vision', 0.4,
                               datetime.datetime(2026, 12, 15, tzinfo=datetime.timezone.utc))
    homing.save_home(path, record)
    assert homing.load_home(path) == record
    assert record.homed_at == '2026-12-15T00:00:00+00:00'
    assert not (tmp_path / 'deep' / 'home.yaml.tmp').exists()


@pytest.mark.parametrize('text', ['offset_rad: [oops\n', 'source: vision\n', '3\n',
                                  'offset_rad: .nan\nsource: vision\nreference_rad: 0\n'
                                  'homed_at: x\n'])
def test_a_damaged_home_file_raises_rather_than_reading_as_zero(tmp_path, text):
    path = tmp_path / 'home.yaml'
    path.write_text(text)
    with pytest.raises(homing.HomingError, match='home again'):
        homing.load_home(path)


def test_an_unwritable_home_file_says_which_parameter_to_change(tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('')
    with pytest.raises(homing.HomingError, match='set home_file'):
        homing.save_home(blocker / 'home.yaml', homing.new_record(0.0, 'mechanical', 0.0))


def test_the_default_file_lives_under_ros_home(monkeypatch, tmp_path):
    monkeypatch.setenv('ROS_HOME', str(tmp_path))
    assert homing.default_home_file() == tmp_path / 'fmtej' / 'shoulder_home.yaml'
    monkeypatch.delenv('ROS_HOME')
    assert str(homing.default_home_file()).endswith('.ros/fmtej/shoulder_home.yaml')


def test_the_check_flags_an_encoder_that_disagrees_with_the_camera():
    assert homing.home_mismatch(0.40, 0.42, 0.05) is None
    why = homing.home_mismatch(0.10, 0.40, 0.05)
    assert why is not None and '-0.300 rad' in why and '~/home' in why


def test_an_unknown_source_is_refused_by_name():
    with pytest.raises(homing.HomingError, match='home_source'):
        homing.new_record(0.0, 'laser', 0.0)
