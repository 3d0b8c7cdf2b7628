"""Virtual bench: nonlinear powertrain simulator, dynamometer on CAN, scenarios, HIL harness."""
