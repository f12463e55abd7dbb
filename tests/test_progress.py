"""Progress of long runs (fmtej_sim.progress): bars of simulated seconds, off by default."""

import pytest

from fmtej_sim import progress
from fmtej_sim.experiment import run_closed_loop
from fmtej_sim.graph import SIM_TIME_LINE
from fmtej_sim.scenario import load_scenario, parse


@pytest.fixture(autouse=True)
def quiet_afterwards():
    yield
    progress.enable(False)


def test_a_closed_loop_reports_every_simulated_second_it_ran():
    scenario = load_scenario('case2')
    scenario['duration'] = 2.5
    s = parse(scenario)
    ran = []
    run_closed_loop(s.plant, s.controller('fmtej_rig'), s.trajectory, s.q0, s.qd0,
                    s.control_period, s.duration, progress=ran.append)
    assert sum(ran) == pytest.approx(2.5, abs=1e-9)
    assert len(ran) == 3            # every 1000 ticks of 1 ms, then the rest


def test_bars_show_only_when_enabled_and_not_with_fmtej_progress_0(capsys, monkeypatch):
    with progress.bar(2.0, 'quiet') as tick:
        assert tick is None
    progress.enable()
    with progress.bar(2.0, 'not a terminal') as tick:     # capsys's stderr is a pipe
        assert tick is None
    monkeypatch.setattr(progress, '_terminal', lambda: True)
    with progress.bar(2.0, 'case2 fmtej_rig') as tick:
        tick(1.0)
        tick(1.0)
    assert 'case2 fmtej_rig: 0.0/2.0 sim s' in capsys.readouterr().err
    monkeypatch.setenv('FMTEJ_PROGRESS', '0')
    progress.enable()
    with progress.bar(2.0, 'off') as tick:
        assert tick is None


def test_the_graph_reads_the_plants_sim_time_from_its_log_line():
    line = '[INFO] [1.2] [fmtej_plant]: sim time 7.0 s of 20 s\n'
    assert SIM_TIME_LINE.findall(line * 2) == ['7.0', '7.0']
