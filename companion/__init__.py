"""Inertial start-position service: latitude, heading and longitude from an IMU at rest."""

__version__ = "0.1.0"
