"""Where a recording goes (fmtej_sim.bag_paths, issue #15 item 5): a path with {time} gets a
new folder each run, one without it is taken as given."""

from datetime import datetime

from fmtej_sim.bag_paths import DEFAULT_BAG_PATH, new_bag_path

NOW = datetime(2026, 12, 15, 19, 5, 7)


def test_time_fills_in_as_ros2_bag_record_names_its_folders(tmp_path):
    assert new_bag_path(str(tmp_path / 'run_{time}'), NOW) == str(tmp_path /
                                                                  'run_2026_12_15-19_05_07')
    assert DEFAULT_BAG_PATH == 'fmtej_bag_{time}'


def test_a_second_run_in_the_same_second_gets_a_folder_of_its_own(tmp_path):
    first = new_bag_path(str(tmp_path / 'run_{time}'), NOW)
    (tmp_path / 'run_2026_12_15-19_05_07').mkdir()
    second = new_bag_path(str(tmp_path / 'run_{time}'), NOW)
    assert second == first + '_2'
    (tmp_path / 'run_2026_12_15-19_05_07_2').mkdir()
    assert new_bag_path(str(tmp_path / 'run_{time}'), NOW) == first + '_3'


def test_a_path_without_time_is_taken_as_given(tmp_path):
    (tmp_path / 'bag').mkdir()
    assert new_bag_path(str(tmp_path / 'bag'), NOW) == str(tmp_path / 'bag')
