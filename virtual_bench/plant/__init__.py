"""Nonlinear powertrain plant models: engine, torque converter, transmission, driveline, road load."""
