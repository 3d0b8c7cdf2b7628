"""Nonlinear powertrain plant: engine, torque converter, transmission, driveline, road load."""
