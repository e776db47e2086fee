"""The computation of the node and of replay, without ROS: trajectories, the pipeline, jump checks, diagnostics, parameters and the wire format."""
