"""A lockstep graph never loses a step and never blames the wrong node (issue #24, item 3).

The plant steps on only with the controller's answer to its tick: a run is either the offline
run, step for step, or it stops with an error naming the node that did not answer, a non-zero
exit status and the counts in metrics.json. Checked with the machine made slow (the whole graph
on one core beside a busy process, as ``../shared/scripts/on-one-core -b`` does) and with a node
stopped (SIGSTOP) for longer than the plant's ``lockstep_timeout_s``.
Runs inside scripts/test.sh's private loopback-only network namespace.
"""

import contextlib
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip('rclpy')

from fmtej_sim import graph  # noqa: E402
from fmtej_sim.analyze import analyze_bag, plant_arm  # noqa: E402
from fmtej_sim.experiment import simulate  # noqa: E402
from fmtej_sim.scenario import apply_override, load_scenario, parse  # noqa: E402

SCENARIO = ('case1', 'table5', 'fmtej')
STOP_S = 6.0        # how long a node is stopped (s of wall time)
TIMEOUT_S = 5.0     # the plant's lockstep_timeout_s in these runs: shorter than STOP_S
HOLD_LIMIT_S = 60.0  # the longest a node is held stopped waiting for the plant to give up


def _scenario(duration):
    scenario = load_scenario(SCENARIO[0])
    apply_override(scenario, f'plant={SCENARIO[1]}')
    scenario['duration'] = duration
    return parse(scenario)


def _offline(duration):
    return simulate(_scenario(duration), SCENARIO[2])[1]


def _run(out, duration, **kwargs):
    """A lockstep graph of the scenario; its analysis record."""
    bag = graph.run_graph(_scenario(duration), SCENARIO[2], out, log=lambda _: None, **kwargs)
    return analyze_bag(bag, out / 'analysis', 'bag', trajectory_name=SCENARIO[0],
                       plots=False, arm=plant_arm(out / 'params.yaml'))[1]


def _pid(out, executable):
    """The pid of the graph's ``executable`` node (its command line names the run's params)."""
    params = str(out / 'params.yaml')
    for entry in Path('/proc').iterdir():
        try:
            argv = (entry / 'cmdline').read_bytes().decode(errors='replace').split('\0')
        except (OSError, ValueError):
            continue
        if params in argv and any(a.endswith(executable) for a in argv):
            return int(entry.name)
    return None


@contextlib.contextmanager
def _stopped_at(out, executable, sim_time_s, until=None):
    """Stop the graph's node ``executable`` once the plant reports ``sim_time_s`` of sim time,
    for STOP_S or, with ``until``, until the plant's log holds ``until`` (at most
    HOLD_LIMIT_S); yields a list that holds the wall time of the stop once it happened."""
    stopped = []
    log = out / 'plant.log'

    def stop():
        end = time.monotonic() + 120.0
        while time.monotonic() < end:
            if log.exists() and f'sim time {sim_time_s:.1f} s of' in log.read_text():
                pid = _pid(out, executable)
                if pid is not None:
                    os.kill(pid, signal.SIGSTOP)
                    stopped.append(time.monotonic())
                    if until is None:
                        time.sleep(STOP_S)
                    else:
                        while (time.monotonic() - stopped[0] < HOLD_LIMIT_S
                               and until not in log.read_text()):
                            time.sleep(0.05)
                    os.kill(pid, signal.SIGCONT)
                return
            time.sleep(0.02)

    thread = threading.Thread(target=stop, daemon=True)
    thread.start()
    try:
        yield stopped
    finally:
        thread.join(timeout=HOLD_LIMIT_S + 130.0)


def test_a_stopped_plant_is_not_a_missing_answer(tmp_path):
    """The plant itself stopped for longer than the timeout: the answer waiting in its queue
    is taken, nothing times out, and the run is the offline one."""
    duration = 3.0
    with _stopped_at(tmp_path, 'plant_node', 1.0) as stopped:
        record = _run(tmp_path, duration, lockstep_timeout_s=TIMEOUT_S)
    assert stopped, 'the plant was never stopped'
    offline = _offline(duration)
    assert record['metrics']['law_steps'] == offline['law_steps']
    assert record['metrics']['rms_error_m'] == pytest.approx(offline['rms_error_m'],
                                                             rel=1e-9, abs=1e-15)
    counts = graph.lockstep_counts((tmp_path / 'plant.log').read_text())
    assert counts == {'ticks': offline['law_steps'], 'answers': offline['law_steps'],
                      'timeouts': 0}, counts


def test_a_controller_that_does_not_answer_stops_the_run_loudly(tmp_path, capsys):
    """The controller stopped for longer than the plant's timeout: the plant does not step on
    with a stale command; it stops the run with an error naming the controller, fmtej-graph
    exits 3, and metrics.json counts the timeout. The controller stays stopped until the plant
    has given up: the timeout counts only the time the plant itself ran (a stall of the plant
    longer than a second, its log's 'did not run' warning, is not the controller's), so no
    fixed length of stop is sure to outlast it."""
    out = tmp_path / 'run'
    with _stopped_at(out, 'controller_node', 2.0, until='the controller did not answer') \
            as stopped:
        status = graph.main(['--scenario', SCENARIO[0], '--plant', SCENARIO[1],
                             '--controller', SCENARIO[2], '--duration', '6',
                             '--lockstep-timeout', str(TIMEOUT_S), '--out', str(out)])
    assert stopped, 'the controller was never stopped'
    err = capsys.readouterr().err
    assert status == 3, err
    assert 'the controller did not answer' in err, err
    plant_log = (out / 'plant.log').read_text()
    assert 'reached stop_after_s' not in plant_log
    counts = graph.lockstep_counts(plant_log)
    assert counts is not None and counts['timeouts'] == 1, plant_log[-2000:]
    assert counts['answers'] == counts['ticks'] - 1         # the tick nobody answered
    # The controller resumed right after the timeout: its late answer is not taken.
    assert 'came after' not in plant_log.split('did not answer')[-1], plant_log[-2000:]
    record = json.loads((out / 'analysis' / 'bag' / 'metrics.json').read_text())
    assert record['lockstep'] == counts
    # The bag holds the run up to the stop, every law step of it: ~2 s, not 6 (on a slow
    # machine too short for the metric windows: then metrics is null and the error says why).
    assert counts['answers'] == record['series']['law_steps']
    assert (record['metrics'] is None) == ('error' in record), record.get('error')
    assert 1500 < counts['answers'] < 3500, counts


@pytest.fixture
def one_busy_core():
    """This process and its children on one core beside a busy process on that core (the
    lab's slower computer, as ``on-one-core -b`` makes it)."""
    before = os.sched_getaffinity(0)
    core = max(before)
    busy = subprocess.Popen([sys.executable, '-c', 'while True: pass'],
                            preexec_fn=lambda: os.sched_setaffinity(0, {core}))
    os.sched_setaffinity(0, {core})
    try:
        yield core
    finally:
        os.sched_setaffinity(0, before)
        busy.kill()
        busy.wait()


def test_lockstep_on_one_busy_core_equals_the_offline_run_every_time(tmp_path, one_busy_core):
    """Repeated on one core shared with a busy process: every run has the offline run's law
    steps, and its metrics to the last bit."""
    duration, runs = 2.5, 2
    offline = _offline(duration)
    for k in range(runs):
        start = time.monotonic()
        record = _run(tmp_path / f'run{k}', duration)
        m = record['metrics']
        print(f'run {k} on core {one_busy_core} beside a busy process: '
              f'{time.monotonic() - start:.1f} s of wall time, {m["law_steps"]} law steps '
              f'(offline {offline["law_steps"]})')
        assert m['law_steps'] == offline['law_steps'], k
        for key in ('rms_error_m', 'steady_state_error_m', 'torque_std_nm'):
            assert m[key] == pytest.approx(offline[key], rel=1e-9, abs=1e-15), (k, key)
