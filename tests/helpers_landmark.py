"""Simulated truth for the landmark fixes: the gyrocompass' mean vectors of a vehicle at rest at a true
position and attitude, landmarks placed with geographiclib's Direct from that truth and sighted from
it, and the error of a fix measured by geographiclib's Inverse in the fix's own ellipse."""

import math

import numpy as np
from geographiclib.geodesic import Geodesic

from companion.nav import (
    Landmark,
    dcm_body_to_ned,
    earth_rate_ned_rad_s,
    radii_of_curvature_m,
    specific_force_ned_m_s2,
)
from companion.nav.constants import DEG_PER_H_TO_RAD_S

GEOD = Geodesic.WGS84
r = math.radians
HEADING, ROLL, PITCH = 37.0, 1.5, -2.0
# navigation grade (docs/physics.md table): 0.003 deg/h, 25 ug residual bias
COV_W = (0.003 * DEG_PER_H_TO_RAD_S) ** 2 * np.eye(3)
COV_F = (25e-6 * 9.80665) ** 2 * np.eye(3)


def vectors(lat_deg, heading_deg=HEADING):
    """Body-frame Earth rate and specific force at rest at this latitude and attitude."""
    c_nb = dcm_body_to_ned(r(ROLL), r(PITCH), r(heading_deg)).T
    return c_nb @ earth_rate_ned_rad_s(r(lat_deg)), c_nb @ specific_force_ned_m_s2(r(lat_deg))


def place(name, lat_deg, lon_deg, azimuth_deg, distance_m, *, sigma_deg=0.01, bearing_error_deg=0.0,
          sigma_range_m=None, range_error_m=0.0, heading_deg=HEADING, alt_m=None):
    """A landmark at (azimuth, distance) from the true position, sighted with the given errors."""
    g = GEOD.Direct(lat_deg, lon_deg, azimuth_deg, distance_m)
    rng = None if sigma_range_m is None else distance_m + range_error_m
    return Landmark(name, r(g["lat2"]), r(g["lon2"]), r(azimuth_deg + bearing_error_deg - heading_deg),
                    r(sigma_deg), alt_m=alt_m, range_m=rng, sigma_range_m=sigma_range_m)


def error_ne(sol, lat_deg, lon_deg):
    """North and east error (m) of a solution against the truth, by geographiclib."""
    g = GEOD.Inverse(lat_deg, lon_deg, math.degrees(sol.lat_rad), math.degrees(sol.lon_rad))
    return g["s12"] * math.cos(r(g["azi1"])), g["s12"] * math.sin(r(g["azi1"]))


def metric_cov(sol):
    """The fix's north/east covariance in m^2."""
    m, n = radii_of_curvature_m(sol.lat_rad)
    s = np.diag([m, n * math.cos(sol.lat_rad)])
    return s @ sol.cov[:2, :2] @ s


def ellipse_errors(sol, lat_deg, lon_deg):
    """The truth's error along the fix's major and minor axes, each in its own sigmas, and the
    squared Mahalanobis distance: (z_major, z_minor, d2)."""
    e = np.array(error_ne(sol, lat_deg, lon_deg))
    c = metric_cov(sol)
    vals, vecs = np.linalg.eigh(c)
    z = (vecs.T @ e) / np.sqrt(vals)
    return float(z[1]), float(z[0]), float(e @ np.linalg.solve(c, e))
