"""`make demo`'s script end to end: the paper's two seams through a live torque_node over DDS."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

from rv12l_dynamics.bags.recording import summary_from_recording

REPO = Path(__file__).resolve().parent.parent


def test_demo_shows_the_jump_on_one_branch_and_none_on_the_other(ros_env, tmp_path):
    out = subprocess.run([sys.executable, str(REPO / 'scripts' / 'demo.py'), '-o', str(tmp_path / 'demo')],
                         env=ros_env, capture_output=True, text=True, timeout=600)  # (163-238 s at load 16-17)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'recommended: front/down/' in out.stdout
    assert "the demo plays the paper's two starts; its smooth one is front/down/noflip, also without a jump" in out.stdout
    for seam in ('paper_seam_jump', 'paper_seam_smooth'):
        report = tmp_path / 'demo' / seam / 'report'
        for name in ('report.html', 'positions.png', 'torques.png', 'torque_terms.png', 'series.csv', 'events.csv'):
            assert (report / name).stat().st_size > 0, (seam, name)
    jump = summary_from_recording(tmp_path / 'demo' / 'paper_seam_jump' / 'recorded')
    smooth = summary_from_recording(tmp_path / 'demo' / 'paper_seam_smooth' / 'recorded')
    # The live node commanded through the seam on the bag's clock (sim time): its commands
    # cover the 5.5 s. A sim-time timer fires at most once per /clock message (500 Hz from the
    # player), so a loaded machine loses cycles: no count or rate is asserted (bench/ measures
    # it; 30 % of the cycles was too many at a load of 12).
    for summary in (jump, smooth):
        assert summary.cycles > 0 and summary.duration_s > 5.0, (summary.cycles, summary.duration_s)
    kinds = {e.kind.value for e in jump.events}
    # The jump seam's trajectory is refused when it comes (235 times joint_1's speed limit at
    # its branch flip), named from its points, with the remedy; the robot's recorded
    # joint_states still carry the jump, which the node's checks of the measured state see.
    assert 'trajectory rejected' in out.stdout and 'It is a branch_flip' in out.stdout, out.stdout
    assert {'torque_step', 'position_jump'} <= kinds, kinds
    # The flip is at 2.35 s into the seam, which starts 0.2 s after the bag does: no torque
    # step before it. Counted from the played bag's start (its clock is the node's), not from
    # the first feedforward stamp, which is late by whatever cycles a loaded machine lost at
    # the start; and any time after the flip within the bag, not within 50 ms of it (a node
    # that lost cycles there sees it at its next one).
    from rosbags.highlevel import AnyReader

    with AnyReader([REPO / 'bags' / 'paper_seam_jump']) as played:
        bag_t0_s, bag_end_s = played.start_time * 1e-9, played.end_time * 1e-9
    steps = [e.t_s for e in jump.events if e.kind.value == 'torque_step']
    assert steps and all(bag_t0_s + 2.3 < t < bag_end_s for t in steps), [t - bag_t0_s for t in steps]
    assert smooth.events == []
    assert 'paper_seam_jump: 0 jump' not in out.stdout and 'paper_seam_smooth: 0 jump warning(s)' in out.stdout


def test_demo_never_deletes_a_folder_it_did_not_write(ros_env, tmp_path):
    """`demo.py -o DIR` replaced DIR whatever it held: now only a folder the demo wrote."""
    mine = tmp_path / 'notes'
    mine.mkdir()
    (mine / 'seam.txt').write_text('keep me')
    out = subprocess.run([sys.executable, str(REPO / 'scripts' / 'demo.py'), '-o', str(mine)],
                         env=ros_env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and 'not a folder the demo wrote' in out.stderr, out.stdout + out.stderr
    assert (mine / 'seam.txt').read_text() == 'keep me'
