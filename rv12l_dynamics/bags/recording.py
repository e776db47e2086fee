"""A recording of what a live torque_node published, read back as a replay's series.

`ros2 bag record` (or playback.Recorder) of `torque_node/feedforward`,
`torque_node/torque_terms` and `/diagnostics` holds the node's own account of a seam:
the desired positions and velocities it computed for, the torques it commanded, their eq. 2
breakdown and the jump warnings it raised. This module turns such a bag into the
ReplaySummary that report.write_report draws, so that a live run and an offline replay
are shown the same way. No rclpy.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
import time
from typing import Any

import numpy as np

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.engine.jumps import JumpEvent, JumpKind, Severity
from rv12l_dynamics.engine.messages import TORQUE_TERMS, stamp_s
from rv12l_dynamics.bags.replay import (
    DIAGNOSTICS, FLOAT_ARRAY, INPUTS, JOINT_STATE, SUMMARY_KEY, ReplaySeries, bag_custom_data, ReplaySummary, resolve_name,
    split_by_type)

FEEDFORWARD = 'feedforward'
TERMS = 'torque_terms'


class RecordingError(Rv12lError):
    """A bag that does not hold a recording of torque_node's outputs."""


def is_recording(bag: str | Path, namespace: str = '') -> bool:
    """Whether the bag holds torque_node's ~/feedforward (a recording, not an input bag)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    want = resolve_name(f'~/{FEEDFORWARD}', namespace)
    try:
        with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            return any(c.topic == want and c.msgtype == JOINT_STATE for c in reader.connections)
    except Exception:  # noqa: BLE001 - not readable as a bag: let the replay path say why
        return False


def _number(text: str) -> float:
    """'12.5 N m' -> 12.5 (a KeyValue with its unit)."""
    try:
        return float(text.split()[0])
    except (ValueError, IndexError):
        return float('nan')


def event_from_values(values: dict[str, str]) -> JumpEvent | None:
    """The jump event a diagnostic status carries in its KeyValues (diagnostics.event_values)."""
    try:
        unit = values['event.magnitude'].partition(' ')[2]
        return JumpEvent(
            t_s=float(values['event.t_s']), index=int(values['event.index']),
            joint=values['event.joint'] or None, kind=JumpKind(values['event.kind']),
            cause=values['event.cause'], magnitude=_number(values['event.magnitude']),
            threshold=_number(values['event.threshold']), unit=unit,
            severity=Severity[values['event.severity']])
    except (KeyError, ValueError):
        return None


def replay_record(bag: str | Path) -> tuple[dict | None, str | None]:
    """The account `rv12l replay` wrote into its output bag's metadata (replay.summary_record),
    or None for a bag without one (a live recording); and a warning if it cannot be read."""
    import json

    raw = bag_custom_data(bag).get(SUMMARY_KEY)
    try:
        return (None if raw is None else json.loads(raw)), None
    except ValueError as err:
        return None, f'the replay summary in {bag}/metadata.yaml cannot be read ({err}): counted from the messages'


def _terms_joints(msg: Any) -> tuple[str, ...] | None:
    """The joint order a ~/torque_terms message declares in its layout ('joint:a,b,...'), if any."""
    for dim in msg.layout.dim:
        if dim.label.startswith('joint:'):
            return tuple(dim.label[len('joint:'):].split(','))
    return None


class _Skipped:
    """Messages left out of the series, counted per reason; the first of each reason described."""

    def __init__(self) -> None:
        self.count: Counter = Counter()
        self.first: dict[str, str] = {}

    def add(self, reason: str, where: str) -> None:
        self.count[reason] += 1
        self.first.setdefault(reason, where)

    def warnings(self, topic: str) -> list[str]:
        return [f'{n} {topic} message{"s" if n > 1 else ""} {reason}: skipped (first at {self.first[reason]})'
                for reason, n in self.count.items()]


def summary_from_recording(bag: str | Path, namespace: str = '') -> ReplaySummary:
    """Read torque_node's recorded outputs; the series is in the first feedforward message's
    joint order, every message matched to it by joint name (not by position).

    Times are the feedforward header stamps (the node's clock at each cycle); the torque
    terms are paired with the feedforward message of the same cycle by order, as the node
    publishes both every cycle (so the terms after a skipped feedforward message are
    skipped with it). Events are the distinct ones the node put on /diagnostics.
    A feedforward message whose joints are not those of the first, or whose position,
    velocity or effort does not have one value per joint, is skipped and counted (one
    warning line per reason), with its torque terms. Non-finite commanded torques are kept
    in the series as they are, counted per joint in `nonfinite_torques` (with a warning
    line), and left out of the peaks.

    A replay's output bag carries the replay's own account (replay.summary_record): its t0,
    events, cycle counts, inputs and clamped cycles are taken from it, so that the report says
    what the replay said. Without it (a live recording) t0 is the first feedforward stamp,
    the events are those of /diagnostics, and a cycle is beyond the effort limits where the
    commanded torque differs from the sum of its eq. 2 terms (the node clamped it).
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = Path(bag)
    started = time.monotonic()
    topics = {resolve_name(f'~/{FEEDFORWARD}', namespace): FEEDFORWARD,
              resolve_name(f'~/{TERMS}', namespace): TERMS, '/diagnostics': 'diagnostics'}
    topics.update({resolve_name(name, namespace): name for name in INPUTS})
    kinds = {FEEDFORWARD: JOINT_STATE, TERMS: FLOAT_ARRAY, 'diagnostics': DIAGNOSTICS, **INPUTS}
    t, q, qd, tau, terms, events, seen = [], [], [], [], [], [], set()
    inputs: Counter = Counter()
    names: tuple[str, ...] | None = None
    diagnostics = 0
    ff_skipped, terms_skipped = _Skipped(), _Skipped()
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as err:  # noqa: BLE001 - rosbags raises several kinds for a bad bag
        raise RecordingError(f'cannot open bag {bag}: {err}') from err
    try:
        expected = {topic: kinds[kind] for topic, kind in topics.items()}
        right, _, notes = split_by_type([(c.topic, c.msgtype) for c in reader.connections], expected)
        conns = [c for c in reader.connections if c.topic in right and c.msgtype == expected[c.topic]]
        if not any(topics[c.topic] == FEEDFORWARD for c in conns):
            raise RecordingError(f'bag {bag} holds no torque_node/{FEEDFORWARD} of type {JOINT_STATE}: '
                                 'not a recording of the node')
        drop_terms = read = 0
        for conn, log_ns, raw in reader.messages(connections=conns):
            read += 1
            kind = topics[conn.topic]
            msg: Any = reader.deserialize(raw, conn.msgtype)
            where = f'log time {log_ns * 1e-9:.6f} s'
            if kind == FEEDFORWARD:
                names = names or tuple(msg.name)
                order = _order(tuple(msg.name), names)
                if order is None:
                    ff_skipped.add(f'naming other joints than the first ({", ".join(names)})', where)
                    drop_terms += 1
                    continue
                bad = [f'{field} has {len(getattr(msg, field))}' for field in ('position', 'velocity', 'effort')
                       if len(getattr(msg, field)) != len(names)]
                if bad:
                    ff_skipped.add(f'without one value per joint ({len(names)})', f'{where}: {", ".join(bad)}')
                    drop_terms += 1
                    continue
                t.append(stamp_s(msg.header.stamp))
                q.append(np.asarray(msg.position, dtype=float)[order])
                qd.append(np.asarray(msg.velocity, dtype=float)[order])
                tau.append(np.asarray(msg.effort, dtype=float)[order])
            elif kind == TERMS:
                if names is None:
                    continue  # the terms of a cycle come after its feedforward
                if drop_terms:  # the terms of a skipped feedforward's cycle
                    drop_terms -= 1
                    continue
                data = np.asarray(msg.data, dtype=float)
                order = _order(_terms_joints(msg) or names, names)
                if order is None or len(data) != len(TORQUE_TERMS) * len(names):
                    terms_skipped.add(f'not matching the feedforward joints ({len(TORQUE_TERMS)} terms x '
                                      f'{", ".join(names)})', where)
                    continue
                terms.append(data.reshape(len(TORQUE_TERMS), len(names))[:, order])
            elif kind == 'diagnostics':
                diagnostics += 1
                for status in msg.status:
                    event = event_from_values({kv.key: kv.value for kv in status.values})
                    if event is not None and (event.kind, event.joint, event.t_s) not in seen:
                        seen.add((event.kind, event.joint, event.t_s))
                        events.append(event)
            else:
                inputs[kind] += 1
    finally:
        reader.close()
    n = len(names or ())
    warnings = notes + ff_skipped.warnings(f'~/{FEEDFORWARD}') + terms_skipped.warnings(f'~/{TERMS}')
    tau_a = np.asarray(tau, dtype=float).reshape(len(t), n)
    cycles = min(len(t), len(terms)) if terms else len(t)
    terms_a = (np.asarray(terms[:cycles]).reshape(cycles, len(TORQUE_TERMS), n) if terms
               else np.zeros((cycles, len(TORQUE_TERMS), n)))
    t_a = np.asarray(t[:cycles])
    t0 = float(t_a[0]) if cycles else 0.0
    record, trouble = replay_record(bag)
    if trouble:
        warnings.append(trouble)
    total = terms_a.sum(axis=1)
    clamped = int((np.abs(tau_a[:cycles] - total) > 1e-6 * np.maximum(1.0, np.abs(total))).any(axis=1).sum())
    rejected: Counter = Counter()
    stale = 0
    ran = commanded = cycles
    series_limits = None
    start_branch = None
    if record is not None:
        t0 = record['t0_ns'] * 1e-9
        events = [e for e in (event_from_values(v) for v in record['events']) if e is not None]
        inputs, rejected = Counter(record['inputs']), Counter(record['rejected'])
        clamped, stale = record['clamped_cycles'], record['stale_cycles']
        start_branch = record.get('start_branch')
        ran, commanded = record['cycles'], record['commands']
        limit = record.get('effort_limit_nm') or {}
        if names and all(j in limit for j in names):
            series_limits = np.array([limit[j] for j in names], dtype=float)
        if commanded != cycles:
            warnings.append(f'the replay that wrote this bag made {commanded} effort commands; it holds '
                            f'{cycles} feedforward cycles (bag cut or edited?): the series is what it holds')
    events.sort(key=lambda e: e.t_s)
    series = ReplaySeries(
        joint_names=names or (), t0_s=t0, t_s=t_a, q_rad=np.asarray(q[:cycles], dtype=float).reshape(cycles, n),
        qd_rad_s=np.asarray(qd[:cycles], dtype=float).reshape(cycles, n), qdd_rad_s2=np.zeros((cycles, n)),
        tau_nm=tau_a[:cycles], terms_nm={k: terms_a[:, i, :] for i, k in enumerate(TORQUE_TERMS)},
        source=['recorded'] * cycles, events=events, effort_limit_nm=series_limits)
    finite = np.isfinite(tau_a[:cycles])
    nonfinite = {j: int((~finite[:, i]).sum()) for i, j in enumerate(names or ()) if not finite[:, i].all()}
    if nonfinite:
        first = int(np.flatnonzero(~finite.all(axis=1))[0])
        warnings.append('NON-FINITE commanded torques (inf or nan) in ~/feedforward: '
                        + ', '.join(f'{j} x{k}' for j, k in nonfinite.items())
                        + f', first at t0+{t_a[first] - t0:.3f} s; peaks are of the finite values')
    mag = np.where(finite, np.abs(tau_a[:cycles]), -1.0)
    peak = np.maximum(mag.max(axis=0), 0.0) if cycles else np.zeros(n)
    at = mag.argmax(axis=0) if cycles else np.zeros(n, dtype=int)
    return ReplaySummary(
        bag=bag, output=None, joint_names=names or (), cycles=ran, commands=commanded, inputs=inputs,
        rejected=rejected, clamped_cycles=clamped, stale_cycles=stale, recording=True, start_branch=start_branch, messages_read=read,
        diagnostics=diagnostics, duration_s=float(t_a[-1] - t0) if cycles else 0.0,
        wall_s=time.monotonic() - started, events=events,
        peak_torque_nm={j: float(peak[i]) for i, j in enumerate(names or ())},
        peak_time_s={j: float(t_a[at[i]] - t0) for i, j in enumerate(names or ())},
        t0_s=t0, warnings=warnings, nonfinite_torques=nonfinite, series=series)


def _order(given: tuple[str, ...], names: tuple[str, ...]) -> list[int] | None:
    """Indices that put values in `given` joint order into `names` order; None if the joints differ."""
    if len(given) != len(names) or set(given) != set(names) or len(set(given)) != len(given):
        return None
    at = {j: i for i, j in enumerate(given)}
    return [at[j] for j in names]
