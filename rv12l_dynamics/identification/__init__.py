"""Identification of the robot's dynamics from its own bags (issue 16): no ROS here.

parameters: the standard inertial parameters of each link (Pinocchio's dynamic parameters),
    the friction model, the joint-torque regressor and the base (identifiable) parameters.
signals: joint_states samples to filtered positions, velocities, accelerations and efforts.
fit: least squares on the base parameters, and the physically consistent fit (an SDP).
excitation: Fourier-series excitation trajectories optimised for the regressor's condition.
validation: per-joint RMS residuals of a model on a recording.
modelfile: the identified model as YAML.
synthetic: a ground-truth robot that differs from the nominal one, for tests and demos.
"""
