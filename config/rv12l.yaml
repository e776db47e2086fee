# Parameters of rv12l_dynamics torque_node, with their defaults.
# Generated from rv12l_dynamics/engine/params.py by `rv12l params --yaml`; do not edit by hand.
# Use: ros2 run rv12l_dynamics torque_node --ros-args --params-file config/rv12l.yaml
# The key below applies in any namespace (-r __ns:=/cell_1 included).
/**/torque_node:
  ros__parameters:
    # URDF XML of the robot (the ROS robot_description convention). Empty: use
    # urdf_path. (read-only: fixed at start-up)
    robot_description: ""
    # Path of a URDF file, used when robot_description is empty. Empty: the bundled
    # RV12L (share/rv12l_dynamics/config/rv12l.urdf). (read-only: fixed at start-up)
    urdf_path: ""
    # Path of an identified model (rv12l identify -o MODEL.yaml): its link inertias
    # replace the URDF's (its kinematics stay the URDF's); the payload stays the
    # payload.* parameters (or payload_file's). Empty: the URDF's inertias. (read-only:
    # fixed at start-up)
    model_file: ""
    # Path of a model file of rv12l identify (a --payload-only one, or any -o
    # MODEL.yaml): its payload (payload.mass_kg, payload.com_m in the tool_link frame,
    # payload.inertia_kgm2 as a 3x3 tensor about the centre of mass) is the torch, read
    # once at start-up, in place of the payload.* parameters, which are then refused at
    # run time. A file that cannot be read, is not a model file, names another tool_link
    # or gives a payload past the payload.* bounds stops the node with one line. Empty:
    # the payload.* parameters. (read-only: fixed at start-up)
    payload_file: ""
    # Add the joint friction of model_file (Coulomb and viscous, per joint, at the
    # commanded velocity) to the feedforward torques. The torque breakdown stays the
    # rigid-body one. No effect without model_file. (read-only: fixed at start-up)
    friction_feedforward: true
    # First link of the chain; gravity and base-frame wrenches are expressed in its
    # axes. (read-only: fixed at start-up)
    base_link: "base_link"
    # Last link of the chain: where the torch payload and the process wrench act. (read-
    # only: fixed at start-up)
    tool_link: "tool0"
    # Joint names, in the order of the effort command array (the joints parameter of the
    # forward_command_controller). [""] or []: every joint of the chain, base to tool.
    # (read-only: fixed at start-up)
    joints: [""]
    # Gravity vector in the base_link frame, m/s^2. Change it for a wall or ceiling
    # mount (its direction; its length is Earth's, 9.7 to 9.9). (read-only: fixed at
    # start-up)
    gravity_m_s2: [0.0, 0.0, -9.80665]
    # Rate of the control loop that samples the trajectory and publishes efforts, Hz (1
    # to 10000). Holds 1 kHz and 2 kHz on the events executor. (read-only: fixed at
    # start-up)
    control_rate_hz: 500.0
    # "timer": a control cycle every 1/control_rate_hz on the node clock;
    # "joint_states": a cycle on every joint_states message, right after it (the lowest
    # latency from the measured state to the command, at the rate of the robot's state
    # publisher). When they go stale (noticed within 10 ms of joint_state_timeout_s) the
    # cycles go on at control_rate_hz on the timer. (read-only: fixed at start-up)
    cycle_trigger: "timer"
    # Rate of ~/feedforward and ~/torque_terms, Hz (joint_trajectory_controller's
    # state_publish_rate). 0: every control cycle. The effort command always goes out
    # every cycle; at 1 kHz each extra publication costs about as much CPU as the whole
    # cycle's dynamics, so lower this when CPU matters more than a per-cycle record.
    # (read-only: fixed at start-up)
    state_publish_rate_hz: 0.0
    # "events": rclpy.experimental.EventsExecutor (a third of the CPU at 1 kHz);
    # "single_threaded": the classic executor. (read-only: fixed at start-up)
    executor: "events"
    # SCHED_FIFO priority (1-99) of the node's threads (the control cycles, their timer,
    # DDS; the trajectory worker one below), as ros2_control's controller_manager
    # thread_priority; 0: normal scheduling. On a loaded machine it keeps the cycles on
    # time. Needs the right to it (e.g. a group with rtprio 99 in
    # /etc/security/limits.d, or CAP_SYS_NICE); without it the node says so once and
    # runs at normal priority. (read-only: fixed at start-up)
    thread_priority: 0
    # The CPU core (0, 1, ...) to bind every thread of the node to, as
    # ros2_control_node's cpu_affinity; -1: not bound. The cycle, its timer and the DDS
    # threads that hand them their messages then share one core and its caches; best an
    # isolated one (isolcpus). (read-only: fixed at start-up)
    cpu_affinity: -1
    # What the torques are computed for. "trajectory": the active joint_trajectory only;
    # "measured": gravity and velocity terms at the measured joint_states; "auto": the
    # trajectory while one is active, else the measured state. Fixed at start-up: a
    # switch in motion would step the torques. (read-only: fixed at start-up)
    command_source: "auto"
    # joint_states older than this (by header stamp, and by arrival) are stale, s (at
    # most 60). 0 disables the check. (at run time it may only be made stricter (lower)
    # than at start-up)
    joint_state_timeout_s: 0.1
    # How far beyond a URDF position limit a measured joint_states position may be, rad.
    # Further out it is a driver fault (a wrong unit, an encoder or scaling fault: 1e10
    # rad is no pose): the message is rejected, reported in input validation, and the
    # last good state held. 0.2 rad (11 deg) is more than the overtravel from a software
    # limit to the hard stop of an arm of this size (a few degrees) and less than any
    # limit read as degrees. Inside the margin, a position past the limit is taken and
    # reported as a joint-limit violation. (read-only: fixed at start-up)
    joint_state_limit_margin_rad: 0.2
    # How far (a fraction: 0.1 is 10 %) a trajectory's spline speed may exceed the URDF
    # velocity limits; a trajectory over it, or whose points or splines leave the URDF
    # position limits, is refused when it comes, naming the joint, the time and the
    # value, and the one in force goes on. 10 % lets through the overshoot of re-
    # interpolating a time-parameterised plan with cubic splines, not a plan made for
    # another robot. (read-only: fixed at start-up)
    trajectory_velocity_margin: 0.1
    # With command_source "trajectory": how long after the end of the last trajectory it
    # is still held before the input is treated as stale, s (at most 3600). 0: hold
    # forever. (at run time it may only be made stricter (lower) than at start-up)
    trajectory_timeout_s: 0.0
    # A tool_wrench older than this is dropped (treated as zero, with a warning), s (at
    # most 60). 0: a wrench never expires. (at run time it may only be made stricter
    # (lower) than at start-up)
    wrench_timeout_s: 0.1
    # What the node commands when its input is stale. "gravity_hold": gravity
    # compensation at the last measured joint positions; "stop": publish nothing. (read-
    # only: fixed at start-up)
    stale_behavior: "gravity_hold"
    # Clamp commanded torques to the effort limits (each clamp is reported). Only true:
    # no torque beyond a limit goes on the wire, whatever the model (false published
    # them). (read-only: fixed at start-up)
    clamp_efforts: true
    # Factor on the URDF effort limits used for clamping and the torque checks (0 <
    # scale <= 1 tightens them; it cannot raise them beyond what the drives give). (at
    # run time it may only be made stricter (lower) than at start-up)
    effort_limit_scale: 1.0
    payload:
      # Torch mass, kg (0: no torch; at most 1000). Can change at run time.
      mass_kg: 12.0
      # Torch centre of mass in the tool_link frame, m (each within +-10). Can change at
      # run time.
      com_m: [0.0, 0.0, 0.1]
      # Torch principal moments of inertia about its centre of mass, in tool_link axes,
      # kg m^2 (0 to 1000, the largest at most the sum of the other two). Can change at
      # run time.
      inertia_kgm2: [0.06, 0.06, 0.03]
    outputs:
      # Publish the effort command every cycle on effort_controller/commands (the
      # forward_command_controller route). false: not published (the publisher is not
      # even made): a node for the joint_trajectory_controller route, or a monitor.
      # (read-only: fixed at start-up)
      effort_commands: true
      # Publish each accepted trajectory, its points every 1/outputs.trajectory_rate_hz
      # s with velocities, accelerations and the feedforward effort (RNEA with the
      # payload, no process wrench, clamped as the effort commands), on
      # joint_trajectory_controller/joint_trajectory (a stock JTC with an effort command
      # interface executes it: docs/ros2_control.md). Refused trajectories are not
      # published. false: not published. (read-only: fixed at start-up)
      joint_trajectory_controller: true
      # Points per second of the trajectory for joint_trajectory_controller, Hz (1 to
      # 10000), besides the received points, which are all kept. JTC interpolates the
      # effort linearly between points: at 100 Hz it stays within 0.03 N m of RNEA along
      # the spline on a 2 s joint move given at 10 Hz (bench/bench_annotate.py). Fewer
      # when a long trajectory would pass 100 000 points. (read-only: fixed at start-up)
      trajectory_rate_hz: 100.0
    preview:
      # What a trajectory's preview does with a predicted ERROR (each trajectory is
      # evaluated at the control rate when it comes, before its start, and its
      # "trajectory preview" status published on /diagnostics): "warn": the status says
      # it, the trajectory runs (the status covers its first 120 s, the rest is checked
      # as it runs); "reject": the trajectory is evaluated whole before it is accepted,
      # in the worker thread (about 1.3 ms of CPU per s of trajectory at 500 Hz, 2.6 ms
      # at 1 kHz), and refused before it moves if it predicts an ERROR or runs longer
      # than 600 s, with the reason; the one in force goes on. At run time it may only
      # be made stricter (warn -> reject) than at start-up. (at run time it may only be
      # made stricter (warn -> reject) than at start-up)
      on_jump: "warn"
    contact:
      # Supervise the torque residual (a generalized-momentum observer on the efforts
      # that joint_states carry) and raise `contact` on /diagnostics and ~/contact when
      # it stays beyond its threshold: a torch crash or a fixture hit. Idle when
      # joint_states carry no effort. Read-only (switching supervision off is less
      # safe). (read-only: fixed at start-up)
      enabled: true
      # Contact threshold of each joint as a share of its effort limit (0.001 to 10),
      # when contact.threshold_nm is not given: above what friction and a nominal model
      # leave in the residual. At run time it may only be lowered. (at run time it may
      # only be made stricter (lower) than at start-up)
      threshold_fraction: 0.15
      # Contact thresholds, N m, one per joint in the chain's order (from the residual
      # spread of an identified model's validation bag); [0.0]: use
      # contact.threshold_fraction. Read-only. (read-only: fixed at start-up)
      threshold_nm: [0.0]
      # How long a residual must stay beyond its threshold to be a contact, s (0 to 1).
      # At run time it may only be lowered. (at run time it may only be made stricter
      # (lower) than at start-up)
      hold_s: 0.005
      # Observer gain K, 1/s (1 to 1000): the residual follows an external torque with
      # time constant 1/K; higher is faster and noisier. Read-only. (read-only: fixed at
      # start-up)
      gain_per_s: 50.0
    diagnostics:
      # Period of the full diagnostic status set on /diagnostics, s (diagnostic_updater
      # default; 0.05 to 60). Jump warnings go out the cycle they are detected.
      period_s: 1.0
      # hardware_id of every diagnostic status (the cell or robot serial; at most 256
      # characters).
      hardware_id: "rv12l"
    inputs:
      # Largest serialized joint_trajectory message taken, bytes; a larger one is
      # refused unread, with a diagnostic. 64 MiB admits every trajectory the 100
      # 000-point cap admits, with positions, velocities, accelerations and efforts, for
      # up to 19 joints (a 6-joint one takes at most 23 MB); a message beyond it is not
      # a trajectory to run. (read-only: fixed at start-up)
      max_trajectory_bytes: 67108864
      # Largest serialized joint_states or tool_wrench message taken, bytes; a larger
      # one is refused unread, with a diagnostic. 64 KiB holds the joint_states of about
      # 1000 joints (the arm's 6 take about 300 bytes). (read-only: fixed at start-up)
      max_message_bytes: 65536
      # "process" (the default): a receiver process the node starts (and restarts, and
      # ends with it) takes, byte-caps and decodes joint_trajectory, so that a big
      # message does not stall the control loop (160 MB over the cap: 259-1108 -> 8-14
      # ms here, under load), at ~70 MiB of RSS, a few ms more before a trajectory is
      # taken (its take, decode and pipe: ~4 ms for the paper's 5 s seam) and a longer
      # start (the node waits for the receiver to subscribe: first command 11-15 s
      # against 5-9 s at load 11-13); it is its own DDS participant: a publisher that
      # waits for joint_trajectory's subscriber waits for it. "node": the node takes
      # joint_trajectory itself (a big one stalls the loop while rclpy takes it). (read-
      # only: fixed at start-up)
      trajectory_receiver: "process"
      # "thread" (the default): a thread of the node takes joint_states and tool_wrench
      # through rcl with the GIL released and sizes each message before Python holds it,
      # so that one far over inputs.max_message_bytes does not stall the loop (27.6 MB:
      # 58-72 -> 3 ms here); with cycle_trigger "joint_states" each message then hops
      # from that thread to the executor's: more CPU (1 kHz, quiet: 57 -> 73 % of a
      # core) and latency (in->out median 336 -> 470 us). "executor": rclpy's executor
      # takes them, as before (a big one stalls the loop while rclpy copies it). Without
      # support for the thread (an rclpy other than 7.x) the executor takes them, said
      # in the log. (read-only: fixed at start-up)
      state_reader: "thread"
    qos:
      # History depth of every subscription and publisher (1 to 10000), but
      # joint_trajectory's, which keeps every message until taken (a burst is counted,
      # not dropped); also how many trajectories may wait to be prepared (one more
      # supersedes the oldest, counted). (read-only: fixed at start-up)
      depth: 10
      # "reliable" or "best_effort" for joint_states and the effort commands;
      # best_effort matches sensor-data publishers. (read-only: fixed at start-up)
      reliability: "reliable"
    effort_limits_nm:
      # Effort limit of joint_1, N m, for clamping and the torque checks. Default, and
      # the most it can be: the URDF <limit effort> (what the drive gives). (at run time
      # it may only be made stricter (lower) than at start-up)
      joint_1: 600.0
      # Effort limit of joint_2, N m, for clamping and the torque checks. Default, and
      # the most it can be: the URDF <limit effort> (what the drive gives). (at run time
      # it may only be made stricter (lower) than at start-up)
      joint_2: 1200.0
      # Effort limit of joint_3, N m, for clamping and the torque checks. Default, and
      # the most it can be: the URDF <limit effort> (what the drive gives). (at run time
      # it may only be made stricter (lower) than at start-up)
      joint_3: 450.0
      # Effort limit of joint_4, N m, for clamping and the torque checks. Default, and
      # the most it can be: the URDF <limit effort> (what the drive gives). (at run time
      # it may only be made stricter (lower) than at start-up)
      joint_4: 70.0
      # Effort limit of joint_5, N m, for clamping and the torque checks. Default, and
      # the most it can be: the URDF <limit effort> (what the drive gives). (at run time
      # it may only be made stricter (lower) than at start-up)
      joint_5: 70.0
      # Effort limit of joint_6, N m, for clamping and the torque checks. Default, and
      # the most it can be: the URDF <limit effort> (what the drive gives). (at run time
      # it may only be made stricter (lower) than at start-up)
      joint_6: 35.0
    jumps:
      # Absolute position jump between two samples (MoveIt-style absolute jump
      # threshold). Default: URDF velocity limit x 0.1 s. Unit: rad. (at run time it may
      # only be made stricter (lower) than at start-up)
      position_jump_rad.joint_1: 0.24
      # Absolute position jump between two samples (MoveIt-style absolute jump
      # threshold). Default: URDF velocity limit x 0.1 s. Unit: rad. (at run time it may
      # only be made stricter (lower) than at start-up)
      position_jump_rad.joint_2: 0.24
      # Absolute position jump between two samples (MoveIt-style absolute jump
      # threshold). Default: URDF velocity limit x 0.1 s. Unit: rad. (at run time it may
      # only be made stricter (lower) than at start-up)
      position_jump_rad.joint_3: 0.24
      # Absolute position jump between two samples (MoveIt-style absolute jump
      # threshold). Default: URDF velocity limit x 0.1 s. Unit: rad. (at run time it may
      # only be made stricter (lower) than at start-up)
      position_jump_rad.joint_4: 0.46
      # Absolute position jump between two samples (MoveIt-style absolute jump
      # threshold). Default: URDF velocity limit x 0.1 s. Unit: rad. (at run time it may
      # only be made stricter (lower) than at start-up)
      position_jump_rad.joint_5: 0.46
      # Absolute position jump between two samples (MoveIt-style absolute jump
      # threshold). Default: URDF velocity limit x 0.1 s. Unit: rad. (at run time it may
      # only be made stricter (lower) than at start-up)
      position_jump_rad.joint_6: 0.68
      # Speed above which a velocity spike is reported (ERROR). Default: URDF velocity
      # limit. Unit: rad/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      velocity_rad_s.joint_1: 2.4
      # Speed above which a velocity spike is reported (ERROR). Default: URDF velocity
      # limit. Unit: rad/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      velocity_rad_s.joint_2: 2.4
      # Speed above which a velocity spike is reported (ERROR). Default: URDF velocity
      # limit. Unit: rad/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      velocity_rad_s.joint_3: 2.4
      # Speed above which a velocity spike is reported (ERROR). Default: URDF velocity
      # limit. Unit: rad/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      velocity_rad_s.joint_4: 4.6
      # Speed above which a velocity spike is reported (ERROR). Default: URDF velocity
      # limit. Unit: rad/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      velocity_rad_s.joint_5: 4.6
      # Speed above which a velocity spike is reported (ERROR). Default: URDF velocity
      # limit. Unit: rad/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      velocity_rad_s.joint_6: 6.8
      # Acceleration above which a spike is reported (WARN). Default: URDF velocity
      # limit / 0.2 s (URDFs have no acceleration limits). Unit: rad/s^2. (at run time
      # it may only be made stricter (lower) than at start-up)
      acceleration_rad_s2.joint_1: 12.0
      # Acceleration above which a spike is reported (WARN). Default: URDF velocity
      # limit / 0.2 s (URDFs have no acceleration limits). Unit: rad/s^2. (at run time
      # it may only be made stricter (lower) than at start-up)
      acceleration_rad_s2.joint_2: 12.0
      # Acceleration above which a spike is reported (WARN). Default: URDF velocity
      # limit / 0.2 s (URDFs have no acceleration limits). Unit: rad/s^2. (at run time
      # it may only be made stricter (lower) than at start-up)
      acceleration_rad_s2.joint_3: 12.0
      # Acceleration above which a spike is reported (WARN). Default: URDF velocity
      # limit / 0.2 s (URDFs have no acceleration limits). Unit: rad/s^2. (at run time
      # it may only be made stricter (lower) than at start-up)
      acceleration_rad_s2.joint_4: 23.0
      # Acceleration above which a spike is reported (WARN). Default: URDF velocity
      # limit / 0.2 s (URDFs have no acceleration limits). Unit: rad/s^2. (at run time
      # it may only be made stricter (lower) than at start-up)
      acceleration_rad_s2.joint_5: 23.0
      # Acceleration above which a spike is reported (WARN). Default: URDF velocity
      # limit / 0.2 s (URDFs have no acceleration limits). Unit: rad/s^2. (at run time
      # it may only be made stricter (lower) than at start-up)
      acceleration_rad_s2.joint_6: 34.0
      # Torque change between two samples reported as a torque step (ERROR). Default:
      # 0.2 x URDF effort limit. Unit: N m. (at run time it may only be made stricter
      # (lower) than at start-up)
      torque_step_nm.joint_1: 120.0
      # Torque change between two samples reported as a torque step (ERROR). Default:
      # 0.2 x URDF effort limit. Unit: N m. (at run time it may only be made stricter
      # (lower) than at start-up)
      torque_step_nm.joint_2: 240.0
      # Torque change between two samples reported as a torque step (ERROR). Default:
      # 0.2 x URDF effort limit. Unit: N m. (at run time it may only be made stricter
      # (lower) than at start-up)
      torque_step_nm.joint_3: 90.0
      # Torque change between two samples reported as a torque step (ERROR). Default:
      # 0.2 x URDF effort limit. Unit: N m. (at run time it may only be made stricter
      # (lower) than at start-up)
      torque_step_nm.joint_4: 14.0
      # Torque change between two samples reported as a torque step (ERROR). Default:
      # 0.2 x URDF effort limit. Unit: N m. (at run time it may only be made stricter
      # (lower) than at start-up)
      torque_step_nm.joint_5: 14.0
      # Torque change between two samples reported as a torque step (ERROR). Default:
      # 0.2 x URDF effort limit. Unit: N m. (at run time it may only be made stricter
      # (lower) than at start-up)
      torque_step_nm.joint_6: 7.0
      # Torque rate |dtau/dt| reported as too fast (WARN). Default: URDF effort limit /
      # 0.05 s. Unit: N m/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      torque_rate_nm_s.joint_1: 12000.0
      # Torque rate |dtau/dt| reported as too fast (WARN). Default: URDF effort limit /
      # 0.05 s. Unit: N m/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      torque_rate_nm_s.joint_2: 24000.0
      # Torque rate |dtau/dt| reported as too fast (WARN). Default: URDF effort limit /
      # 0.05 s. Unit: N m/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      torque_rate_nm_s.joint_3: 9000.0
      # Torque rate |dtau/dt| reported as too fast (WARN). Default: URDF effort limit /
      # 0.05 s. Unit: N m/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      torque_rate_nm_s.joint_4: 1400.0
      # Torque rate |dtau/dt| reported as too fast (WARN). Default: URDF effort limit /
      # 0.05 s. Unit: N m/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      torque_rate_nm_s.joint_5: 1400.0
      # Torque rate |dtau/dt| reported as too fast (WARN). Default: URDF effort limit /
      # 0.05 s. Unit: N m/s. (at run time it may only be made stricter (lower) than at
      # start-up)
      torque_rate_nm_s.joint_6: 700.0
      # Distance to a position limit reported as limit proximity (WARN). Default: 0.02 x
      # the joint range. Unit: rad. (at run time it may only be made stricter (higher)
      # than at start-up)
      limit_margin_rad.joint_1: 0.12531464
      # Distance to a position limit reported as limit proximity (WARN). Default: 0.02 x
      # the joint range. Unit: rad. (at run time it may only be made stricter (higher)
      # than at start-up)
      limit_margin_rad.joint_2: 0.07504914
      # Distance to a position limit reported as limit proximity (WARN). Default: 0.02 x
      # the joint range. Unit: rad. (at run time it may only be made stricter (higher)
      # than at start-up)
      limit_margin_rad.joint_3: 0.09424778
      # Distance to a position limit reported as limit proximity (WARN). Default: 0.02 x
      # the joint range. Unit: rad. (at run time it may only be made stricter (higher)
      # than at start-up)
      limit_margin_rad.joint_4: 0.13962636
      # Distance to a position limit reported as limit proximity (WARN). Default: 0.02 x
      # the joint range. Unit: rad. (at run time it may only be made stricter (higher)
      # than at start-up)
      limit_margin_rad.joint_5: 0.0858702
      # Distance to a position limit reported as limit proximity (WARN). Default: 0.02 x
      # the joint range. Unit: rad. (at run time it may only be made stricter (higher)
      # than at start-up)
      limit_margin_rad.joint_6: 0.2513274
      # Relative position jump threshold: a step above factor x velocity limit x dt is a
      # jump (the joint cannot get there at full speed). Below 1 flags legal motions.
      # Unit: 1. (at run time it may only be made stricter (lower) than at start-up)
      position_jump_factor: 1.5
      # A velocity, acceleration, torque-rate or limit condition clears only once the
      # value is this fraction back inside its threshold, so noise does not chatter.
      # Unit: 1. (at run time it may only be made stricter (higher) than at start-up)
      hysteresis_fraction: 0.1
      # A wrist flip is joint 5 changing sign while joints 4 and 6 swing opposite ways
      # by at least this much each (a full flip is about pi). Unit: rad. (at run time it
      # may only be made stricter (lower) than at start-up)
      wrist_flip_swing_rad: 1.5707963267948966
      # Half-width of the band around q5 = 0 that a flip may take to cross; joint 4 and
      # 6 swings are measured from the last sample outside it. Unit: rad. (at run time
      # it may only be made stricter (higher) than at start-up)
      wrist_flip_zone_rad: 0.2
      # Wrist singularity entered: axes 4 and 6 closer than this to parallel. Unit: rad.
      # (at run time it may only be made stricter (higher) than at start-up)
      wrist_enter_rad: 0.08726646259971647
      # Wrist singularity left: axes 4 and 6 farther than this from parallel. Unit: rad.
      # (at run time it may only be made stricter (higher) than at start-up)
      wrist_leave_rad: 0.1308996938995747
      # Elbow singularity entered: the forearm (joint 3 to wrist centre) closer than
      # this angle to the line of joints 2-3 (stretched or folded). Unit: rad. (at run
      # time it may only be made stricter (higher) than at start-up)
      elbow_enter_rad: 0.08726646259971647
      # Elbow singularity left: forearm farther than this from the line of joints 2-3.
      # Unit: rad. (at run time it may only be made stricter (higher) than at start-up)
      elbow_leave_rad: 0.1308996938995747
      # Shoulder singularity entered: wrist centre closer than this to axis 1. Default:
      # 0.05 x the arm length (joint 2 to wrist centre). Unit: m. (at run time it may
      # only be made stricter (higher) than at start-up)
      shoulder_enter_m: 0.06555
      # Shoulder singularity left: wrist centre farther than this from axis 1 (default
      # 1.5 x the enter value). Unit: m. (at run time it may only be made stricter
      # (higher) than at start-up)
      shoulder_leave_m: 0.098325
      # Singularity entered: inverse condition number of the tool Jacobian (linear rows
      # divided by the arm length) below this. Reported as its own event only for arms
      # without a spherical wrist; otherwise shown with the geometric checks. Unit: 1.
      # (at run time it may only be made stricter (higher) than at start-up)
      jacobian_enter: 0.005
      # Singularity left: inverse condition number of the scaled Jacobian above this.
      # Unit: 1. (at run time it may only be made stricter (higher) than at start-up)
      jacobian_leave: 0.0075
