"""Instruments (sensorised scalpels) and their load-test calibrations."""
