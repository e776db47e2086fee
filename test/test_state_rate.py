"""state_publish_rate_hz: ~/feedforward and ~/torque_terms at a lower rate, alike live and in replay."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rv12l_dynamics.engine.pipeline import StateSchedule
from rv12l_dynamics.bags.replay import ReplayOptions, read_messages, replay_bag

from ros_peer import REPO
from test_torque_node import Cell

BAG = REPO / 'bags' / 'paper_seam_smooth'


def test_schedule_rates():
    every = StateSchedule(0.0)
    assert all(every.due(t) for t in np.arange(0, 1, 0.002))
    fifty = StateSchedule(50.0)
    times = np.arange(0, 1, 0.002)
    due = [t for t in times if fifty.due(t)]
    assert 49 <= len(due) <= 51
    assert fifty.due(0.5 - 10.0)  # the clock going back restarts the schedule


def test_replay_writes_the_same_messages_at_the_lower_rate(tmp_path: Path):
    full = replay_bag(BAG, tmp_path / 'full', ReplayOptions())
    low = replay_bag(BAG, tmp_path / 'low', ReplayOptions(parameters={'state_publish_rate_hz': 50.0}))
    assert low.commands == full.commands
    a, b = read_messages(tmp_path / 'full'), read_messages(tmp_path / 'low')
    for topic in ('/effort_controller/commands',):
        assert [m for m in a if m[0] == topic] == [m for m in b if m[0] == topic]
    ff_full = {m[1]: m[2] for m in a if m[0] == '/torque_node/feedforward'}
    ff_low = [m for m in b if m[0] == '/torque_node/feedforward']
    assert abs(len(ff_low) - full.duration_s * 50) <= 2
    assert all(ff_full[t] == raw for _, t, raw in ff_low)  # a subset, byte for byte


def test_live_node_at_a_lower_state_rate(ros_env):
    """~/feedforward at 10 Hz of a 500 Hz loop, the effort command every cycle.

    The rate is read from the feedforward stamps (the node's clock), not from what came in a
    window of this process's time: on a loaded machine messages of before the window come in
    it. The efforts (no stamps) are compared with the feedforward over the same stretch: more
    than 3 per feedforward message fails only a loop under 30 cycles/s (before: 50 Hz and a
    factor of 3, a loop under 150 cycles/s)."""
    c = Cell(ros_env, ['-p', 'state_publish_rate_hz:=10.0', '-p', 'control_rate_hz:=500.0'])
    try:
        c.wait_efforts(10)
        n_eff, n_ff = len(c.peer.efforts), len(c.peer.feedforward)
        # Until 20 feedforward messages have come (2 s at 10 Hz; 30 s allowed).
        assert c.peer.wait_for(lambda: (c.publish_state(), len(c.peer.feedforward) >= n_ff + 20)[1], 30, 0.005), \
            c.node.output()
        with c.peer.lock:
            ff = c.peer.feedforward[n_ff:]
            eff = len(c.peer.efforts) - n_eff
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in ff])
        span = stamps[-1] - stamps[0]
        assert len(ff) - 1 <= 10 * span + 1, (len(ff), span)  # no more than the state rate allows
        assert eff > 3 * len(ff), (eff, len(ff))  # the effort command still goes out every cycle
    finally:
        c.close()
