"""Torque-residual supervision in replay and reports (issue 17 item 3): a synthetic bag of
joint_states whose efforts carry a force on the tool from a known time."""

from __future__ import annotations

import numpy as np
import pytest

from rv12l_dynamics.bags.replay import ReplayOptions, replay_bag
from rv12l_dynamics.bags.tracking import EPOCH_NS, Recording, write_recording
from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.robot.model import RobotModel

CONTACT_S = 1.5
"""When the torch hits the fixture, s from the bag start."""
FORCE = np.array([0.0, 0.0, -900.0, 0.0, 0.0, 0.0])


def contact_bag(path, contact: bool, seed: int = 3):
    robot = RobotModel.default()
    dyn = InverseDynamics(robot)
    rng = np.random.default_rng(seed)
    q0 = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    w = np.array([0.7, 0.5, 0.9, 1.1, 0.8, 1.3])
    amp = np.array([0.2, 0.15, 0.2, 0.3, 0.3, 0.3])

    def states(t_s: float):
        q = q0 + amp * np.sin(w * t_s)
        qd = amp * w * np.cos(w * t_s)
        qdd = -amp * w ** 2 * np.sin(w * t_s)
        wrench = FORCE if (contact and t_s >= CONTACT_S) else None
        tau = dyn.torque(q, qd, qdd, wrench, WrenchFrame.BASE) + rng.normal(0.0, 1.0, 6)
        return q, qd, tau
    return write_recording(Recording(robot.joint_names, states=states, states_duration_s=3.0, state_rate_hz=500.0),
                           path)


@pytest.fixture(scope='module')
def replayed(tmp_path_factory):
    folder = tmp_path_factory.mktemp('contact')
    with_contact = replay_bag(contact_bag(folder / 'hit', True), folder / 'hit_out', ReplayOptions(record=True))
    without = replay_bag(contact_bag(folder / 'quiet', False), None, ReplayOptions(record=True))
    return with_contact, without, folder


def test_replay_counts_the_contact_after_it_happens_and_none_without(replayed):
    hit, quiet, _ = replayed
    assert quiet.contacts == [] and quiet.series.residual is not None
    assert len(hit.contacts) == 1, hit.format()
    c = hit.contacts[0]
    contact_stamp_s = EPOCH_NS * 1e-9 + CONTACT_S
    assert c.onset_s >= contact_stamp_s - 1e-6
    assert c.detected_s - contact_stamp_s <= 0.020  # the residual settles far above its threshold
    np.testing.assert_allclose(c.wrench_base[:3], FORCE[:3], atol=0.05 * 900.0)
    assert 'contacts (torque residual): 1' in hit.format()


def test_the_output_bag_and_the_report_carry_the_contact(replayed):
    import json

    from rv12l_dynamics.bags.replay import SUMMARY_KEY, bag_custom_data
    from rv12l_dynamics.report import write_report

    hit, _, folder = replayed
    record = json.loads(bag_custom_data(folder / 'hit_out')[SUMMARY_KEY])
    assert len(record['contacts']) == 1 and record['contacts'][0]['joints']
    files = write_report(hit, folder / 'report')
    assert files['residual.png'].is_file()
    page = files['html'].read_text()
    assert 'Torque residual (contact supervision)' in page and '1 contact(s)' in page
