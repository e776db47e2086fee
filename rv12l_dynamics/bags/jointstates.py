"""joint_states of a bag as arrays, efforts included, for the identification.

Messages are read with bagread (skipping_messages: rosbags' order and errors, a damaged MCAP
chunk skipped and reported) and decoded with replay.deserialize_cdr. Each message is checked
against the model's joints: efforts missing or of another length than the names are refused
with a line naming the bag, the message and what it holds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.identification.signals import JointStateSeries

JOINT_STATE = 'sensor_msgs/msg/JointState'


class JointStatesError(InputError):
    """A bag that holds no usable joint_states with efforts."""


def read_joint_states(bag: str | Path, joint_names: tuple[str, ...], topic: str = '/joint_states',
                      warnings: list[str] | None = None) -> JointStateSeries:
    """The joint_states on `topic` of `bag`, columns in `joint_names` order (header stamps, s;
    positions rad; efforts N m). Messages without the arm's joints are skipped."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from rv12l_dynamics.bags.bagread import skipping_messages
    from rv12l_dynamics.bags.replay import deserialize_cdr

    bag = Path(bag)
    if not (bag / 'metadata.yaml').is_file():
        raise JointStatesError(f'{bag} is not a ROS 2 bag (a folder with a metadata.yaml)')
    stamps, pos, eff = [], [], []
    order = None
    names_seen: tuple[str, ...] | None = None
    foreign = 0
    gaps: list = []
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as err:  # noqa: BLE001 - rosbags raises several kinds for a damaged bag
        raise JointStatesError(_damaged(bag, err)) from None
    try:
        conns = [c for c in reader.connections if c.topic == topic and c.msgtype == JOINT_STATE]
        if not conns:
            have = ', '.join(sorted({f'{c.topic} ({c.msgtype})' for c in reader.connections})) or 'no topics'
            raise JointStatesError(f'{bag}: no {JOINT_STATE} on {topic} (the bag has {have}); --topic names another')
        for k, raw in enumerate(_raws(bag, skipping_messages(reader, conns, gaps))):
            try:
                msg = deserialize_cdr(reader.typestore, raw, JOINT_STATE)
            except Exception as err:  # noqa: BLE001 - whatever a malformed message raises
                raise JointStatesError(f'{bag}: joint_states message {k + 1} on {topic} cannot be decoded '
                                       f'({type(err).__name__}: {err}): the bag is damaged') from None
            names = tuple(msg.name)
            if names != names_seen:
                missing = [n for n in joint_names if n not in names]
                if missing:
                    foreign += 1
                    continue
                order = [names.index(n) for n in joint_names]
                names_seen = names
            n_eff = len(msg.effort)
            if n_eff == 0:
                raise JointStatesError(f'{bag}: joint_states message {k + 1} on {topic} has no effort (the drives\' '
                                       'torque): identification needs the measured efforts; record them '
                                       '(the robot driver\'s state interface "effort")')
            if n_eff != len(names) or len(msg.position) != len(names):
                raise JointStatesError(f'{bag}: joint_states message {k + 1} on {topic} has {len(names)} names, '
                                       f'{len(msg.position)} positions and {n_eff} efforts: they must match')
            stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            pos.append(np.asarray(msg.position, dtype=float)[order])
            eff.append(np.asarray(msg.effort, dtype=float)[order])
    finally:
        reader.close()
    if warnings is not None:
        warnings.extend(f'{bag}: {g.describe()}' for g in gaps)
        if foreign:
            warnings.append(f'{bag}: {foreign} joint_states without the arm\'s joints skipped')
    if not stamps:
        raise JointStatesError(f'{bag}: no joint_states on {topic} name the arm\'s joints ({", ".join(joint_names)})')
    position, effort = np.array(pos), np.array(eff)
    bad = ~(np.isfinite(position).all(axis=1) & np.isfinite(effort).all(axis=1))
    if bad.any():
        if warnings is not None:
            warnings.append(f'{bag}: {int(bad.sum())} joint_states with a non-finite position or effort skipped')
        keep = ~bad
        return JointStateSeries(str(bag), np.array(stamps)[keep], position[keep], effort[keep])
    return JointStateSeries(str(bag), np.array(stamps), position, effort)


def _damaged(bag: Path, err: BaseException) -> str:
    return (f'{bag}: the bag is damaged ({type(err).__name__}: {err}); identify fits whole recordings only: '
            'record the motion again (rv12l replay salvages what such a bag holds, for a look at it)')


def _raws(bag: Path, messages):
    """The raw bytes of `messages`, a read that fails part way (a damaged page) as JointStatesError."""
    while True:
        try:
            _, _, raw = next(messages)
        except StopIteration:
            return
        except Exception as err:  # noqa: BLE001 - sqlite's and rosbags' errors alike
            raise JointStatesError(_damaged(bag, err)) from None
        yield raw
