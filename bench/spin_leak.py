"""Python objects the EventsExecutor's spin loop leaves behind (not a test).

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=61 .venv/bin/python bench/spin_leak.py old 120
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=59 .venv/bin/python bench/spin_leak.py new 120

A node with a 1 kHz timer that publishes, spun for N seconds either as torque_node did
before ("old": spin_until_future_complete(never, timeout_sec=0.1) in a loop) or by
torque_node.spin ("new"). Prints sys.getallocatedblocks() and its slope after 20 s
(blocks/min); the sampling list itself adds a few dozen blocks a minute.
"""
import os
import sys
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray
mode, seconds = sys.argv[1], float(sys.argv[2])
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node('leak_' + mode)
pub = node.create_publisher(Float64MultiArray, 'x', 10)
msg = Float64MultiArray(); msg.data = [0.0] * 6
node.create_timer(0.001, lambda: pub.publish(msg))
samples = []
t0 = time.monotonic()
def sample():
    samples.append((time.monotonic() - t0, sys.getallocatedblocks()))
node.create_timer(5.0, sample)
end = t0 + seconds
stop = lambda: time.monotonic() > end
if mode == 'old':
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    ex = EventsExecutor(); ex.add_node(node); never = Future()
    while not stop():
        ex.spin_until_future_complete(never, timeout_sec=0.1)
else:
    from rv12l_dynamics.ros.torque_node import spin
    spin(node, 'events', stop)
import numpy as np
s = np.array([x for x in samples if x[0] > 20])
slope = np.polyfit(s[:, 0], s[:, 1], 1)[0] * 60
print(f'{mode}: blocks {int(s[0,1])} at {s[0,0]:.0f} s -> {int(s[-1,1])} at {s[-1,0]:.0f} s, {slope:+.0f} blocks/min')
