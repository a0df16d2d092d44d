"""Motion types, forward kinematics, rotations, the flat trajectory, resampling and differentiation."""
