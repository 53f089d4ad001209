"""The paper's model: kinematics (eq. 1), projection (eq. 2) and image-space model (eq. 5-11)."""
