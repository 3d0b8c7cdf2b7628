"""torque layer."""
