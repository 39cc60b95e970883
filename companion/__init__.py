"""Inertial start-position service: latitude, heading and longitude from an IMU at rest."""

from companion import _early  # noqa: F401  first: `companion run` takes its stop signals from here on

__version__ = "0.1.0"
