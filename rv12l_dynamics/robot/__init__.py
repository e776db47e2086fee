"""The robot: its URDF model, kinematics, inverse kinematics, rotations, dynamics and payload."""
