"""
Bag analysis: ``fmtej-analyze BAG [BAG ...] --out DIR`` (issue #4).

Reads rosbag2 bags of the fmtej topics with ``rosbags`` (no rclpy): bags of the recorder node
and of ``ros2 bag record``, MCAP or sqlite3 storage. For each bag it rebuilds the time series
of the run on the controller's own samples, one row per ``fmtej/reference`` message:

* ``t`` (s): the ``fmtej/reference`` header stamps, counted from the first one;
* ``y_des`` (m): ``fmtej/reference``; ``y`` (m): ``fmtej/end_effector`` of the same stamp;
  ``e = y_des - y`` (m);
* ``tau_cmd`` (N m): the ``effort_controller/commands`` message of the same control step.
  The command has no stamp; the controller sends one per step, just before the reference,
  so it is matched by count and receive order (:func:`match_by_order`);
* ``tau_applied`` (N m), when ``joint_states`` was recorded: the shoulder effort of the first
  ``joint_states`` stamped after ``t``, the torque the actuator delivered from ``t`` on (the
  plant node and the drive publish the applied torque there);
* the ``fmtej/debug`` internals, one column per layout label (``de``, ``D1``, ``ja_eff``, ...,
  see :data:`fmtej_controller.laws.INTERNAL_NAMES`), matched like the command (the debug is
  sent just after the reference); a label that names a column above gets a ``debug_``
  prefix (``debug_e``, the controller's own error, equal to ``e`` when the match is right).

Rows without a command or an end-effector sample are dropped (and counted).
For each bag it writes ``DIR/<bag>/timeseries.csv``, ``metrics.json`` (the metric keys of
``fmtej-experiment``), ``plot.png`` and, when the law has fuzzy internals,
``fuzzy_internals.png``; with several bags also ``DIR/comparison.md`` and
``DIR/comparison.png``.
"""

import argparse
from collections.abc import Callable, Collection, Mapping, Sequence
import dataclasses
import json
import math
from pathlib import Path
import sys
from typing import Any
import warnings

from fmtej_controller.arm import PlanarArm
from fmtej_controller.laws import LawConfig
from fmtej_controller.metrics import compute_metrics, MetricsError, summary_table
from fmtej_controller.sampling import stamp_to_ns
from fmtej_controller.trajectories import PAPER_TRAJECTORIES, TaskTrajectory
from fmtej_sim.bag_integrity import Digest, mismatches, read_integrity
from fmtej_sim.experiment import write_timeseries
from fmtej_sim.scenario import METRIC_OPTIONS
import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import get_typestore, Stores

REFERENCE = 'fmtej/reference'
END_EFFECTOR = 'fmtej/end_effector'
COMMAND = 'effort_controller/commands'
DEBUG = 'fmtej/debug'
JOINT_STATES = 'joint_states'
DIAGNOSTICS = '/diagnostics'
STATE = 'fmtej/state'
GROUND_TRUTH = 'sim/ground_truth'
TOPICS = (REFERENCE, END_EFFECTOR, COMMAND, DEBUG, JOINT_STATES, DIAGNOSTICS, STATE,
          GROUND_TRUTH)
CONTROLLER_STATUS = 'fmtej_controller'     # DiagnosticStatus.name of the controller node
ALIGN_WINDOW = 51                          # rows of the command/debug offset median
STALE_JOINT_STATE_S = 0.1                  # a joint_states sample later than this is no match

_LAW_DEFAULTS = LawConfig()


class BagError(ValueError):
    """A bag that cannot be analysed; the message says what is missing or what to change."""


@dataclasses.dataclass
class BagTopics:
    """
    The messages of one bag that the analysis uses, each as (receive time ns, message).

    :param messages: our topic name (:data:`TOPICS`) -> list in bag order.
    :param counts: every topic of the bag (as recorded) -> its message count; for the topics
        read, the count read (which a damaged bag may make smaller than the metadata's).
    :param damaged: one line per topic read that is not what was recorded (empty: intact).
    """

    messages: dict
    counts: dict
    damaged: list = dataclasses.field(default_factory=list)


def bag_folder(path: str | Path) -> Path:
    """
    Return the rosbag2 folder of ``path``.

    It is the folder itself, or the folder of a storage file.
    """
    path = Path(path)
    if path.is_file() and (path.parent / 'metadata.yaml').is_file():
        return path.parent
    if not (path / 'metadata.yaml').is_file():
        raise BagError(f'{path} is not a rosbag2 bag: no metadata.yaml in it (was the '
                       'recorder stopped with SIGINT or SIGTERM, so that it closed the bag?)')
    return path


def match_topic(recorded: Collection[str], name: str,
                namespace: str | None = None) -> str | None:
    """
    Return the recorded topic that is our topic ``name``, or ``None``.

    :param recorded: topic names in the bag (absolute, e.g. ``'/fmtej/reference'``).
    :param name: one of :data:`TOPICS` (relative, or absolute for ``/diagnostics``).
    :param namespace: namespace the graph ran in (e.g. ``'rig1'``); ``None`` accepts the root
        namespace or any single namespace.
    :raises BagError: when several namespaces hold the topic and none was chosen.
    """
    if name.startswith('/'):
        return name if name in recorded else None
    if namespace is not None:
        full = '/' + '/'.join(p for p in (namespace.strip('/'), name) if p)
        return full if full in recorded else None
    if '/' + name in recorded:
        return '/' + name
    found = sorted(t for t in recorded if t.endswith('/' + name))
    if len(found) > 1:
        raise BagError(f'several topics end in {name}: {", ".join(found)}; choose one with '
                       '--namespace')
    return found[0] if found else None


def read_bag(path: str | Path, namespace: str | None = None,
             allow_damaged: bool = False) -> BagTopics:
    """
    Read the messages of our topics from one bag.

    It checks that they are what was recorded: as many as the metadata lists and, for a bag of
    fmtej's recorder, the same bytes (:mod:`fmtej_sim.bag_integrity`).

    :param path: bag folder (or its storage file).
    :param namespace: see :func:`match_topic`.
    :param allow_damaged: analyse what a damaged bag still holds (listed in
        :attr:`BagTopics.damaged`) instead of refusing it.
    :returns: :class:`BagTopics`.
    :raises BagError: a bag that cannot be read, or a damaged one unless ``allow_damaged``.
    """
    folder = bag_folder(path)
    # Bags carry their message definitions; the Jazzy store is only for bags that do not.
    reader = AnyReader([folder], default_typestore=get_typestore(Stores.ROS2_JAZZY))
    try:
        with reader:
            recorded = {c.topic for c in reader.connections}
            ours = {}
            for name in TOPICS:
                topic = match_topic(recorded, name, namespace)
                if topic is not None:
                    ours[topic] = name
            messages: dict[str, list[tuple[int, Any]]] = {name: [] for name in TOPICS}
            counts: dict[str, int] = {}
            for conn in reader.connections:
                counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
            wanted = [c for c in reader.connections if c.topic in ours]
            digests = {c.topic: Digest() for c in wanted}
            undecodable: dict[str, list[str]] = {}     # topic -> the decoder's errors
            stopped = None               # why the storage could not be read to its end
            try:
                for conn, stamp, raw in reader.messages(connections=wanted):
                    digests[conn.topic].add(raw)
                    try:
                        msg = reader.deserialize(raw, conn.msgtype)
                    except Exception as exc:   # noqa: BLE001 (any decoder error: damage)
                        undecodable.setdefault(conn.topic, []).append(repr(exc))
                        continue
                    messages[ours[conn.topic]].append((int(stamp), msg))
            except Exception as exc:     # noqa: BLE001 (a damaged record, wherever it is)
                stopped = repr(exc)
    except AnyReaderError as exc:
        raise BagError(f'{folder}: cannot read the bag: {exc}') from None
    try:
        integrity = read_integrity(folder)
    except ValueError as exc:
        raise BagError(str(exc)) from None
    # Per topic the first thing wrong: fewer messages than the metadata lists, else bytes
    # other than the recorder's, else messages that do not decode.
    problems = {topic: f'{topic}: {digest.count} of the {counts[topic]} messages the metadata '
                'lists are readable' for topic, digest in digests.items()
                if digest.count != counts[topic]}
    for topic, line in mismatches(integrity or {}, digests).items():
        problems.setdefault(topic, line)
    for topic, errors in undecodable.items():
        problems.setdefault(topic, f'{topic}: {len(errors)} messages cannot be decoded '
                            f'({errors[0]})')
    damaged = list(problems.values())
    if stopped is not None:
        damaged.insert(0, f'the storage cannot be read past a damaged record ({stopped})')
    if damaged and not allow_damaged:
        raise BagError(f'{folder}: the bag is damaged: ' + '; '.join(damaged)
                       + '. Analysing what is left would misreport the run; pass '
                       '--allow-damaged to do it anyway.')
    counts.update({topic: digest.count for topic, digest in digests.items()})
    return BagTopics(messages=messages, counts=counts, damaged=damaged)


def _stamp_ns(msg):
    return stamp_to_ns(msg.header.stamp)


def match_by_order(source_recv: np.ndarray, ref_recv: np.ndarray, after: bool,
                   window: int = ALIGN_WINDOW) -> np.ndarray:
    """
    Return the message of a stamp-less topic that belongs to each reference, by count and order.

    The controller sends one command just before and one debug just after each reference. The
    bag's receive times keep that order most of the time, but not always: a recorder that
    falls behind takes a few messages of one topic in a row. So the receive order only gives
    each reference a candidate, and the offset between the two message counts, which is
    constant while the controller runs (and steps when it skips references, e.g. while a
    measurement is missing), is taken as the running median of the candidates' offsets.

    :param source_recv: receive times of the topic's messages (ns), sorted, shape (S,).
    :param ref_recv: receive times of the references (ns), increasing, shape (N,).
    :param after: True for a message sent just after its reference (the first received at
        or after it), False for one sent just before (the last received at or before it).
    :param window: rows of the running median (odd).
    :returns: index into ``source_recv`` for each reference, shape (N,), -1 where none.
    """
    rows = np.arange(ref_recv.size)
    if after:
        candidate = np.searchsorted(source_recv, ref_recv, side='left')
    else:
        candidate = np.searchsorted(source_recv, ref_recv, side='right') - 1
    offset = np.where((candidate >= 0) & (candidate < source_recv.size),
                      (candidate - rows).astype(float), math.nan)
    half = min(window, ref_recv.size) // 2
    padded = np.pad(offset, half, mode='constant', constant_values=math.nan)
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    with warnings.catch_warnings():   # an all-NaN window (no candidate near) gives NaN
        warnings.simplefilter('ignore', RuntimeWarning)
        offset = np.nanmedian(windows, axis=1)
    index = np.full(rows.size, -1, dtype=np.int64)
    known = np.isfinite(offset)
    index[known] = rows[known] + np.round(offset[known]).astype(np.int64)
    index[(index < 0) | (index >= source_recv.size)] = -1
    return index


def rebuild_series(topics: BagTopics, arm: PlanarArm | None = None,
                   trajectory: TaskTrajectory | None = None
                   ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """
    Return the time series of one run, as the columns of ``fmtej-experiment``'s timeseries.csv.

    From ``fmtej/state`` (the controller node's stamped per-step message,
    :func:`state_series`); on a simulated graph whose plant ``arm`` is known, on the plant's
    steps with the true error (:func:`truth_series`); from the separate reference, end-effector,
    command and debug topics of older bags otherwise (:func:`legacy_series`).

    :param topics: :class:`BagTopics` of one bag.
    :param arm: the plant's :class:`fmtej_controller.arm.PlanarArm`, for the true error.
    :param trajectory: the run's reference (needed with ``arm``).
    :returns: (columns, info), see the functions above.
    """
    if topics.messages[STATE]:
        cols, info = state_series(topics)
        if arm is not None and trajectory is not None and topics.messages[GROUND_TRUTH]:
            return truth_series(topics, cols, info, arm, trajectory)
        return cols, info
    return legacy_series(topics)


def _controller_status(topics):
    """Return (controller name, its last status) from the bag's /diagnostics."""
    controller, status = '', ''
    for _, m in topics.messages[DIAGNOSTICS]:
        for s in m.status:
            if s.name == CONTROLLER_STATUS:
                status = s.message
                controller = next((v.value for v in s.values if v.key == 'controller'),
                                  controller)
    return controller, status


def state_series(topics: BagTopics) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """
    One row per control step, from the controller's ``fmtej/state`` messages.

    Each message carries the step's command, reference, end-effector, node time and internals
    (:data:`fmtej_controller.controller_settings.STATE_NAMES`), stamped with the shoulder sample
    the step answered; ``tau_applied`` is the shoulder effort of the ``joint_states`` sample of
    that very stamp (what the actuator delivered when it was read). ``t`` counts from the first
    step's node time. Rows of answers without a law step (a hold's, in lockstep: no reference)
    are dropped and counted.

    :returns: (columns, info) as :func:`legacy_series`; info also has ``step_time0_s``, the
        node time of the first row (s).
    """
    rows = []
    for recv, m in topics.messages[STATE]:
        names = list(m.name)
        rows.append((recv, _stamp_ns(m), dict(zip(names, m.position))))
    rows.sort(key=lambda r: r[2].get('step_time', math.nan))
    keep = [r for r in rows if math.isfinite(r[2].get('y_des', math.nan))
            and math.isfinite(r[2].get('y', math.nan))]
    if len(keep) < 2:
        raise BagError(f'fewer than 2 control steps in {STATE}; record it while the '
                       'controller runs')
    step_time = np.array([r[2]['step_time'] for r in keep])
    t0 = float(step_time[0])
    cols = {'t': step_time - t0, 'y': np.array([r[2]['y'] for r in keep]),
            'y_des': np.array([r[2]['y_des'] for r in keep])}
    cols['e'] = cols['y_des'] - cols['y']
    cols['tau_cmd'] = np.array([r[2]['tau_cmd'] for r in keep])
    effort = {_stamp_ns(m): float(m.effort[list(m.name).index('shoulder')])
              for _, m in topics.messages[JOINT_STATES]
              if 'shoulder' in m.name and len(m.effort) == len(m.name)}
    if effort:
        cols['tau_applied'] = np.array([effort.get(r[1], math.nan) for r in keep])
    labels = [k for k in keep[0][2] if k not in ('tau_cmd', 'y_des', 'y', 'step_time')]
    for label in labels:
        cols[f'debug_{label}' if label in cols else label] = np.array(
            [r[2].get(label, math.nan) for r in keep])
    controller, status = _controller_status(topics)
    recv = np.array([r[0] for r in keep], dtype=np.int64)
    info = {'start_stamp_s': keep[0][1] * 1e-9, 'step_time0_s': t0, 'samples': len(keep),
            'receive_span_s': float(recv.max() - recv.min()) * 1e-9,
            'dropped_duplicate_stamps': 0,
            'dropped_without_end_effector': len(rows) - len(keep),
            'dropped_without_command': 0, 'controller': controller, 'last_status': status}
    return cols, info


def truth_series(topics: BagTopics, state: Mapping[str, np.ndarray], info: Mapping[str, Any],
                 arm: PlanarArm, trajectory: TaskTrajectory
                 ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """
    One row per plant step of a simulated graph, with the true error, as offline.

    ``t`` is the plant's time (the ``sim/ground_truth`` stamps); ``y`` the task coordinate of
    the true joint angles through ``arm`` (the plant's); ``y_des`` the ``trajectory`` at t (the
    graph's controller starts its reference at sim time 0, ``reference_at_zero``); ``e_true``
    their difference; ``tau_applied`` the torque the plant applied; ``tau_cmd`` and the law's
    internals the last control step's at or before t (a zero-order hold), ``stepped`` 1 where
    a step happened at t. So a graph's metrics are computed exactly as ``fmtej-experiment``'s.

    :param state: the columns of :func:`state_series`; ``info`` its info (updated).
    """
    from fmtej_controller.arm import kinematics_lists
    truth = sorted((_stamp_ns(m), m) for _, m in topics.messages[GROUND_TRUTH])
    stamps = np.array([s for s, _ in truth], dtype=np.int64)
    keep = np.concatenate(([True], np.diff(stamps) > 0))
    truth = [truth[i] for i in np.flatnonzero(keep)]
    t = np.array([s for s, _ in truth]) * 1e-9
    q = np.array([list(m.position) for _, m in truth])
    qd = np.array([list(m.velocity) for _, m in truth])
    row = arm.task_rows[0]
    y = np.array([kinematics_lists(arm, list(qi))[row] for qi in q])
    y_des = np.array([trajectory.sample(float(ti))[0][0] for ti in t])
    cols = {'t': t}
    for i in range(q.shape[1]):
        cols[f'q{i + 1}'] = q[:, i]
    for i in range(qd.shape[1]):
        cols[f'qd{i + 1}'] = qd[:, i]
    cols.update(y=y, y_des=y_des, e_true=y_des - y)
    # The plant reports at t the torque it applied over the step that ended at t; the row of
    # t carries the torque of the step that starts there (as fmtej-experiment logs it), so
    # the last row, whose next step the bag does not hold, is dropped.
    applied = np.array([float(m.effort[0]) for _, m in truth])
    cols = {k: v[:-1] for k, v in cols.items()}
    cols['tau_applied'] = applied[1:]
    t = cols['t']
    steps = state['t'] + info['step_time0_s']
    k = np.searchsorted(steps, t + 1e-9, side='right') - 1      # the last step at or before t
    held = k >= 0
    skip = {'t', 'y', 'y_des', 'tau_applied'}
    for name, values in state.items():
        if name in skip:
            continue
        column = name if name not in cols else f'law_{name}'
        cols[column] = np.where(held, values[np.maximum(k, 0)], math.nan)
    stepped = np.zeros(t.size)
    law = np.isfinite(state['y_des'])
    exact = np.searchsorted(t, steps[law] - 1e-7)      # the plant step at the law step's time
    steps = steps[law]
    ok = (exact < t.size)
    ok[ok] &= np.abs(t[exact[ok]] - steps[ok]) < 1e-6
    stepped[exact[ok]] = 1.0
    cols['stepped'] = stepped
    cols['tau_cmd'] = np.where(held, cols['tau_cmd'], 0.0)   # before the first step: none
    info = dict(info, samples=int(t.size), truth_samples=int(t.size),
                law_steps=int(np.count_nonzero(stepped)))
    return cols, info


def legacy_series(topics: BagTopics) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """
    Return the time series of a bag of the separate controller topics (before fmtej/state).

    :param topics: :class:`BagTopics` of one bag.
    :returns: (columns, info): columns maps names (see the module docstring) to float arrays
        of N samples; info holds the stamp of ``t = 0`` (s), receive times (s, bag clock),
        the controller's name and last status from ``/diagnostics``, and the counts of rows
        dropped and why.
    :raises BagError: when the reference, the end effector or the command is missing.
    """
    msgs = topics.messages
    for name in (REFERENCE, END_EFFECTOR, COMMAND):
        if not msgs[name]:
            raise BagError(f'the bag has no {name} messages; record {", ".join(TOPICS)} '
                           '(the recorder node does by default)')
    ref = sorted((_stamp_ns(m), recv, float(m.point.y)) for recv, m in msgs[REFERENCE])
    stamps = np.array([r[0] for r in ref], dtype=np.int64)
    unique = np.concatenate(([True], np.diff(stamps) > 0))
    duplicates = int(np.count_nonzero(~unique))
    stamps = stamps[unique]
    ref_recv = np.array([r[1] for r in ref], dtype=np.int64)[unique]
    y_des = np.array([r[2] for r in ref])[unique]

    end_effector = {_stamp_ns(m): float(m.point.y) for _, m in msgs[END_EFFECTOR]}
    y = np.array([end_effector.get(int(s), math.nan) for s in stamps])

    cmd_recv = np.array([recv for recv, _ in msgs[COMMAND]], dtype=np.int64)
    cmd = np.array([float(m.data[0]) if len(m.data) else math.nan for _, m in msgs[COMMAND]])
    order = np.argsort(cmd_recv, kind='stable')
    k = match_by_order(cmd_recv[order], ref_recv, after=False)
    tau_cmd = np.where(k >= 0, cmd[order][k], math.nan)

    keep = np.isfinite(y) & np.isfinite(tau_cmd)
    if np.count_nonzero(keep) < 2:
        raise BagError('fewer than 2 samples have a reference, an end effector and a command; '
                       'record the controller while it runs')
    t0 = int(stamps[keep][0])
    cols = {'t': (stamps[keep] - t0) * 1e-9, 'y': y[keep], 'y_des': y_des[keep]}
    cols['e'] = cols['y_des'] - cols['y']
    cols['tau_cmd'] = tau_cmd[keep]

    applied = sorted((_stamp_ns(m), float(m.effort[list(m.name).index('shoulder')]))
                     for _, m in msgs[JOINT_STATES]
                     if 'shoulder' in m.name and len(m.effort) == len(m.name))
    if applied:
        js_stamp = np.array([a[0] for a in applied], dtype=np.int64)
        js_effort = np.array([a[1] for a in applied])
        j = np.searchsorted(js_stamp, stamps[keep], side='right')
        ok = j < js_stamp.size
        ok[ok] &= js_stamp[j[ok]] - stamps[keep][ok] <= STALE_JOINT_STATE_S * 1e9
        cols['tau_applied'] = np.where(ok, js_effort[np.minimum(j, js_stamp.size - 1)],
                                       math.nan)

    if msgs[DEBUG]:
        dbg_recv = np.array([recv for recv, _ in msgs[DEBUG]], dtype=np.int64)
        order = np.argsort(dbg_recv, kind='stable')
        dbg = [msgs[DEBUG][i][1] for i in order]
        # Against every reference, dropped rows too: each one had its own debug.
        k = match_by_order(dbg_recv[order], ref_recv, after=True)[keep]
        for label in dict.fromkeys(d.label for m in dbg for d in m.layout.dim):
            values = np.array([_labelled(m, label) for m in dbg])
            cols[f'debug_{label}' if label in cols else label] = np.where(
                k >= 0, values[k], math.nan)

    controller, status = _controller_status(topics)
    recv = ref_recv[keep]
    info = {'start_stamp_s': t0 * 1e-9, 'samples': int(cols['t'].size),
            'receive_span_s': float(recv[-1] - recv[0]) * 1e-9,
            'dropped_duplicate_stamps': duplicates,
            'dropped_without_end_effector': int(np.count_nonzero(~np.isfinite(y))),
            'dropped_without_command': int(np.count_nonzero(np.isfinite(y)
                                                            & ~np.isfinite(tau_cmd))),
            'controller': controller, 'last_status': status}
    return cols, info


def _labelled(msg, label):
    """Return the value of ``msg`` (Float64MultiArray) under layout ``label``; NaN if absent."""
    offset = int(msg.layout.data_offset)
    for dim in msg.layout.dim:
        if dim.label == label:
            return float(msg.data[offset]) if offset < len(msg.data) else math.nan
        offset += int(dim.size)
    return math.nan


def bag_metrics(cols: Mapping[str, np.ndarray], info: Mapping[str, Any],
                trajectory: TaskTrajectory | None = None,
                options: Mapping[str, float] | None = None, torque_limit: float | None = None,
                ja_min: float | None = None) -> tuple[dict[str, Any], str]:
    """
    Return the metrics of one bag, under the keys ``fmtej-experiment`` writes.

    :param cols: columns of :func:`rebuild_series`.
    :param info: its info dict.
    :param trajectory: the run's :class:`fmtej_controller.trajectories.TaskTrajectory`, for the
        step metrics (overshoot, settling); ``None`` leaves those ``None``.
    :param options: :func:`fmtej_controller.metrics.compute_metrics` options (s, %, m);
        default :data:`fmtej_sim.scenario.METRIC_OPTIONS`.
    :param torque_limit: actuator limit (N m); default the law's default.
    :param ja_min: |Ja~| (m) below which the controller counts a step as degenerate; default
        the law's default.
    :returns: (metrics, torque source): the torque is ``tau_applied`` when every row has it,
        else ``tau_cmd``; it gives the energy, peak torque and saturation. The error is the true
        one (``e_true``) where the series has it (:func:`truth_series`), else the controller's
        ``e``. The torque-quality
        metrics (``torque_std_nm``, ``torque_chatter_nm_per_s``, ``torque_at_limit_fraction``,
        ``time_at_limit_after_transient_s``) are always those of the command ``tau_cmd``.
        Beyond :func:`compute_metrics`: the |Ja~| figures from the debug
        ``ja_eff`` (``None`` when not recorded); ``wall_time_s``, the span of the bag's
        receive times of the references (s), and ``real_time_factor`` = ``duration_s`` /
        ``wall_time_s`` (1 when the recorder ran on sim time); ``last_status``, the
        controller's last ``/diagnostics`` message; ``law_steps``, the control steps (rows).
    """
    options = dict(METRIC_OPTIONS, **(options or {}))
    torque_limit = _LAW_DEFAULTS.torque_limit if torque_limit is None else torque_limit
    ja_min = _LAW_DEFAULTS.ja_min if ja_min is None else ja_min
    source = 'tau_cmd'
    if 'tau_applied' in cols and np.all(np.isfinite(cols['tau_applied'])):
        source = 'tau_applied'
    step_initial = step_final = None
    if trajectory is not None:
        step_initial, step_final = trajectory.initial_value()[0], trajectory.final_value()[0]
    error = cols['e_true'] if 'e_true' in cols else cols['e']
    metrics = compute_metrics(cols['t'], error, cols[source], y=cols['y'],
                              y_des=cols['y_des'], step_initial=step_initial,
                              step_final=step_final, torque_limit=torque_limit,
                              tau_cmd=cols['tau_cmd'], **options)
    ja = np.abs(cols['ja_eff']) if 'ja_eff' in cols else np.array([])
    ja = ja[np.isfinite(ja)]
    metrics['min_abs_ja_eff_m'] = float(np.min(ja)) if ja.size else None
    metrics['final_abs_ja_eff_m'] = float(ja[-1]) if ja.size else None
    metrics['degenerate_fraction'] = float(np.mean(ja < ja_min)) if ja.size else None
    wall = info['receive_span_s']
    metrics['wall_time_s'] = wall
    metrics['real_time_factor'] = metrics['duration_s'] / wall if wall > 0 else None
    metrics['last_status'] = info['last_status']
    metrics['law_steps'] = int(info.get('law_steps', len(cols['t'])))
    return metrics, source


def plant_arm(params_file: str | Path) -> PlanarArm:
    """
    Return the plant's arm of a graph run, from its ``params.yaml`` (fmtej-graph writes it).

    It is built from the ``fmtej_plant`` node's preset and plant_overrides.
    """
    import yaml

    from fmtej_sim.presets import build_plant
    from fmtej_sim.scenario import plant_fields
    try:
        section = yaml.safe_load(Path(params_file).read_text())['fmtej_plant']['ros__parameters']
        overrides = yaml.safe_load(section.get('plant_overrides') or '{}') or {}
        return build_plant(plant_fields({'plant': {'preset': section.get('preset', 'rig'),
                                                   **overrides}})).arm
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise BagError(f'{params_file}: no fmtej_plant parameters to build the arm from '
                       f'({exc})') from None


def analyze_bag(path: str | Path, out_dir: str | Path, name: str,
                trajectory_name: str | None = None, options: Mapping[str, float] | None = None,
                torque_limit: float | None = None, ja_min: float | None = None,
                namespace: str | None = None, plots: bool = True,
                arm: PlanarArm | None = None,
                allow_damaged: bool = False,
                record_short: bool = False) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """
    Analyse one bag and write ``out_dir/name/``: timeseries.csv, metrics.json, plots.

    :param path: bag folder (or its storage file).
    :param name: the bag's label and subfolder.
    :param trajectory_name: a key of :data:`PAPER_TRAJECTORIES` (the controller node's
        ``trajectory`` parameter) for the step metrics, or ``None``.
    :param options: metric options, see :func:`bag_metrics`; so are ``torque_limit`` (N m)
        and ``ja_min`` (m).
    :param namespace: see :func:`match_topic`.
    :param arm: the plant's arm of a simulated run (:func:`plant_arm`): with the trajectory and
        ``sim/ground_truth`` in the bag, the series is on the plant's steps with the true error.
    :param record_short: a bag too short for the metric windows still gets its metrics.json
        (``metrics`` null, the ``error``, the series' law steps and the topic counts) before
        the BagError: what a run stopped early by a fault leaves.
    :returns: (columns, the metrics.json record).
    :raises BagError: a bag that cannot be read or is too short for the metric windows.
    """
    topics = read_bag(path, namespace, allow_damaged)
    trajectory = None if trajectory_name is None else PAPER_TRAJECTORIES[trajectory_name]()
    cols, info = rebuild_series(topics, arm, trajectory)
    options = dict(METRIC_OPTIONS, **(options or {}))
    torque_limit = _LAW_DEFAULTS.torque_limit if torque_limit is None else torque_limit
    folder = Path(out_dir) / name
    head = {'bag': str(path), 'controller': info['controller'] or name,
            'trajectory': trajectory_name}
    tail = {'series': {k: v for k, v in info.items() if k not in ('controller', 'last_status')},
            'topics': topics.counts, 'damaged': topics.damaged}
    try:
        metrics, source = bag_metrics(cols, info, trajectory, options, torque_limit, ja_min)
    except MetricsError as exc:
        if record_short:
            folder.mkdir(parents=True, exist_ok=True)
            short = {**head, 'metrics': None, 'error': str(exc), **tail}
            (folder / 'metrics.json').write_text(json.dumps(short, indent=2) + '\n')
        raise BagError(f'{path}: {exc}') from None
    folder.mkdir(parents=True, exist_ok=True)
    write_timeseries(folder / 'timeseries.csv', cols)
    record: dict[str, Any]
    record = {**head, 'metrics': metrics,
              'analysis': {'torque_source': source, 'torque_limit_nm': torque_limit,
                           'ja_min_m': _LAW_DEFAULTS.ja_min if ja_min is None else ja_min,
                           **options},
              **tail}
    (folder / 'metrics.json').write_text(json.dumps(record, indent=2) + '\n')
    if plots:
        from fmtej_sim import plots as plotting   # matplotlib only when plotting
        title = f'{name}: {record["controller"]}'
        plotting.plot_controller(cols, folder, record['controller'], title,
                                 torque_window_s=metrics['torque_window_start_s'])
        if 'D1' in cols and np.isfinite(cols['D1']).any():
            plotting.plot_fuzzy_internals(cols, folder / 'fuzzy_internals.png', title)
    return cols, record


def bag_names(paths: Sequence[str | Path]) -> list[str]:
    """One label per bag: its folder name, with the parent folder added where two collide."""
    names = [bag_folder(p).resolve().name for p in paths]
    out = []
    for path, name in zip(paths, names):
        if names.count(name) > 1:
            folder = bag_folder(path).resolve()
            name = f'{folder.parent.name}_{folder.name}'
        out.append(name)
    if len(set(out)) != len(out):
        raise BagError(f'two bags have the same name: {", ".join(map(str, paths))}; pass each '
                       'bag once')
    return out


def analyze(paths: Sequence[str | Path], out_dir: str | Path, plots: bool = True,
            log: Callable[[str], object] = print, **kwargs: Any) -> dict[str, dict[str, Any]]:
    """
    Analyse every bag; with several, also write the comparison. Returns name -> record.

    :param kwargs: passed to :func:`analyze_bag`.
    """
    out_dir = Path(out_dir)
    runs, records = {}, {}
    for path, name in zip(paths, bag_names(paths)):
        runs[name], records[name] = analyze_bag(path, out_dir, name, plots=plots, **kwargs)
        m = records[name]['metrics']
        log(f"{name:16s} {records[name]['controller']:8s} "
            f"ss error {m['steady_state_error_m'] * 1e3:8.3f} mm  "
            f"rms {m['rms_error_m'] * 1e3:8.3f} mm  torque std {m['torque_std_nm']:.4f} N m  "
            f"{m['duration_s']:.2f} s, {records[name]['series']['samples']} samples, "
            f"{m['law_steps']} law steps  -> {out_dir / name}")
        for line in records[name]['damaged']:
            log(f'{name}: DAMAGED bag, analysed as it is: {line}')
    if len(paths) > 1:
        lines = ['# Bag comparison', '',
                 'Each row is one bag: metrics of `fmtej-analyze` on the controller samples '
                 '(task coordinate y).', '']
        lines += [f"- `{name}`: {r['bag']} (controller {r['controller']}, torque from "
                  f"{r['analysis']['torque_source']})" for name, r in records.items()]
        lines += ['', summary_table({n: r['metrics'] for n, r in records.items()}), '']
        (out_dir / 'comparison.md').write_text('\n'.join(lines))
        if plots:
            from fmtej_sim import plots as plotting
            limit = next(iter(records.values()))['analysis']['torque_limit_nm']
            starts = {r['metrics']['torque_window_start_s'] for r in records.values()}
            plotting.plot_error_and_torque(runs, out_dir / 'comparison.png', 'bag comparison',
                                           torque_limit=limit,
                                           torque_window_s=min(starts))
        log(f"wrote {out_dir / 'comparison.md'}")
    return records


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='fmtej-analyze',
        description='Rebuild the time series of fmtej runs from rosbag2 bags (the recorder '
                    "node's or ros2 bag record's) and write the metrics, plots and, for several "
                    'bags, a comparison.')
    parser.add_argument('bags', nargs='+', metavar='BAG', help='rosbag2 bag folder')
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--trajectory', choices=sorted(PAPER_TRAJECTORIES),
                        help="the controller's trajectory, for the step metrics (overshoot, "
                             'settling); default: tracking metrics only')
    parser.add_argument('--torque-limit', type=float,
                        help=f'actuator limit, N m (default {_LAW_DEFAULTS.torque_limit:g})')
    parser.add_argument('--ja-min', type=float,
                        help=f'|Ja~| below which a step is degenerate, m (default '
                             f'{_LAW_DEFAULTS.ja_min:g})')
    parser.add_argument('--transient', type=float, default=METRIC_OPTIONS['transient_s'],
                        help='end of the transient after the first sample, s')
    parser.add_argument('--final-window', type=float,
                        default=METRIC_OPTIONS['final_window_s'],
                        help='window of the steady-state error at the end, s')
    parser.add_argument('--torque-window', type=float,
                        default=METRIC_OPTIONS['torque_window_s'],
                        help='start of the torque-quality window (std, chatter, time at the '
                             'limit of the commanded torque) after the first sample, s; a bag '
                             'not longer than it uses the final window')
    parser.add_argument('--namespace', help='namespace the graph ran in, if not the root')
    parser.add_argument('--params', metavar='PARAMS.yaml',
                        help="a simulated graph's params.yaml (fmtej-graph writes it): with "
                        '--trajectory and sim/ground_truth in the bag, the series is on the '
                        "plant's steps and the error the true one, as fmtej-experiment's")
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    parser.add_argument('--allow-damaged', action='store_true',
                        help='analyse what a damaged bag still holds (fewer messages than its '
                        'metadata lists, or bytes other than the recorder wrote) instead of '
                        'refusing it; metrics.json lists the damage')
    parser.add_argument('--record-short', action='store_true',
                        help='a bag too short for the metric windows still gets its '
                        'metrics.json (metrics null, the error, the law steps); the exit '
                        'status stays 2')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    options = {'transient_s': args.transient, 'final_window_s': args.final_window,
               'torque_window_s': args.torque_window}
    try:
        arm = plant_arm(args.params) if args.params else None
        analyze(args.bags, args.out, plots=not args.no_plots,
                trajectory_name=args.trajectory, options=options,
                torque_limit=args.torque_limit, ja_min=args.ja_min, namespace=args.namespace,
                arm=arm, allow_damaged=args.allow_damaged, record_short=args.record_short)
    except (BagError, FileNotFoundError) as exc:
        print(f'fmtej-analyze: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
