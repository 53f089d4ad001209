"""Estimation of the target's state from the features and the robot's odometry."""
