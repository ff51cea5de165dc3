//! Trajectory and sensor simulator, and evaluation metrics against truth.
