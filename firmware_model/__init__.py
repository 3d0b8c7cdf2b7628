"""Bit-true fixed-point model of the ECU estimator and generation of matching C code."""
