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
from rv12l_dynamics.jumps import JumpEvent, JumpKind, Severity
from rv12l_dynamics.messages import TORQUE_TERMS, stamp_s
from rv12l_dynamics.replay import INPUTS, ReplaySeries, ReplaySummary, resolve_name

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
            return any(c.topic == want for c in reader.connections)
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


def summary_from_recording(bag: str | Path, namespace: str = '') -> ReplaySummary:
    """Read torque_node's recorded outputs; the series is in the feedforward's joint order.

    Times are the feedforward header stamps (the node's clock at each cycle); the torque
    terms are paired with the feedforward message of the same cycle by order, as the node
    publishes both every cycle. Events are the distinct ones the node put on /diagnostics.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = Path(bag)
    started = time.monotonic()
    topics = {resolve_name(f'~/{FEEDFORWARD}', namespace): FEEDFORWARD,
              resolve_name(f'~/{TERMS}', namespace): TERMS, '/diagnostics': 'diagnostics'}
    topics.update({resolve_name(name, namespace): name for name in INPUTS})
    t, q, qd, tau, terms, events, seen = [], [], [], [], [], [], set()
    inputs: Counter = Counter()
    names: tuple[str, ...] | None = None
    diagnostics = 0
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as err:  # noqa: BLE001 - rosbags raises several kinds for a bad bag
        raise RecordingError(f'cannot open bag {bag}: {err}') from err
    try:
        conns = [c for c in reader.connections if c.topic in topics]
        if not any(topics[c.topic] == FEEDFORWARD for c in conns):
            raise RecordingError(f'bag {bag} holds no torque_node/{FEEDFORWARD}: not a recording of the node')
        for conn, _, raw in reader.messages(connections=conns):
            kind = topics[conn.topic]
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if kind == FEEDFORWARD:
                names = names or tuple(msg.name)
                t.append(stamp_s(msg.header.stamp))
                q.append(msg.position)
                qd.append(msg.velocity)
                tau.append(msg.effort)
            elif kind == TERMS:
                terms.append(np.asarray(msg.data, dtype=float))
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
    tau_a = np.asarray(tau, dtype=float).reshape(len(t), n)
    cycles = min(len(t), len(terms)) if terms else len(t)
    terms_a = (np.asarray(terms[:cycles]).reshape(cycles, len(TORQUE_TERMS), n) if terms
               else np.zeros((cycles, len(TORQUE_TERMS), n)))
    t_a = np.asarray(t[:cycles])
    t0 = float(t_a[0]) if cycles else 0.0
    events.sort(key=lambda e: e.t_s)
    series = ReplaySeries(
        joint_names=names or (), t0_s=t0, t_s=t_a, q_rad=np.asarray(q[:cycles], dtype=float).reshape(cycles, n),
        qd_rad_s=np.asarray(qd[:cycles], dtype=float).reshape(cycles, n), qdd_rad_s2=np.zeros((cycles, n)),
        tau_nm=tau_a[:cycles], terms_nm={k: terms_a[:, i, :] for i, k in enumerate(TORQUE_TERMS)},
        source=['recorded'] * cycles, events=events)
    peak = np.abs(tau_a[:cycles]).max(axis=0) if cycles else np.zeros(n)
    at = np.abs(tau_a[:cycles]).argmax(axis=0) if cycles else np.zeros(n, dtype=int)
    return ReplaySummary(
        bag=bag, output=None, joint_names=names or (), cycles=cycles, commands=cycles, inputs=inputs,
        diagnostics=diagnostics, duration_s=float(t_a[-1] - t0) if cycles else 0.0,
        wall_s=time.monotonic() - started, events=events,
        peak_torque_nm={j: float(peak[i]) for i, j in enumerate(names or ())},
        peak_time_s={j: float(t_a[at[i]] - t0) for i, j in enumerate(names or ())},
        t0_s=t0, series=series)
