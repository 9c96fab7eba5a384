"""Identifying a tool's inertial parameters and the sensor offset from an exciting motion."""
