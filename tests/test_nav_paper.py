"""The paper's worked numbers: Table 1 (eq. 11) and the implied position of eq. (7)."""

import math

import pytest

from companion.nav import longitude_error, rhumb_longitude, rhumb_longitude_approx, rhumb_longitude_mean

ARCMIN = math.radians(1 / 60)
LAT0, LON0, LAT, AZ = map(math.radians, (50.0, 30.0, 48.0, -58.0))

# docs/method.md, Table 1: (dA, dphi, d(dlambda)) in arc minutes.
TABLE_1 = [
    (1, 3, -7.36),
    (3, 5, -12.53),
    (5, 7, -17.68),
    (7, 9, -22.85),
    (9, 11, -28.01),
    (11, 13, -33.17),
]


@pytest.mark.parametrize(("d_az", "d_lat", "expected"), TABLE_1)
def test_table_1_to_a_hundredth_of_an_arcminute(d_az, d_lat, expected):
    got = longitude_error(LAT0, LAT, AZ, d_az * ARCMIN, d_lat * ARCMIN) / ARCMIN
    assert got == pytest.approx(expected, abs=0.01)


def test_eq7_on_the_paper_geometry_gives_34_880_deg():
    assert math.degrees(rhumb_longitude(LAT0, LON0, LAT, AZ)) == pytest.approx(34.880, abs=5e-4)


def test_eq11_is_the_derivative_of_eq7():
    # Independent check of (11): finite differences of (7) itself.
    h = 1e-6
    d_lon_d_az = (rhumb_longitude(LAT0, LON0, LAT, AZ + h) - rhumb_longitude(LAT0, LON0, LAT, AZ - h)) / (
        2 * h
    )
    d_lon_d_lat = (rhumb_longitude(LAT0, LON0, LAT + h, AZ) - rhumb_longitude(LAT0, LON0, LAT - h, AZ)) / (
        2 * h
    )
    # (11) is written with the spherical dphi term tan A / cos phi, the derivative of (7) exactly.
    assert longitude_error(LAT0, LAT, AZ, 1.0, 0.0) == pytest.approx(d_lon_d_az, rel=1e-7)
    assert longitude_error(LAT0, LAT, AZ, 0.0, 1.0) == pytest.approx(d_lon_d_lat, rel=1e-7)


def test_eq8_and_eq9_approximate_eq7_and_the_gap_grows_with_distance():
    # docs/method.md, Fig. 3: |(7) - (8)| grows as the point moves away from the landmark (phi0 = 50).
    gaps = []
    for lat_deg in (49.0, 48.0, 47.0, 46.0):
        lat = math.radians(lat_deg)
        exact = rhumb_longitude(LAT0, LON0, lat, AZ)
        gaps.append(abs(exact - rhumb_longitude_approx(LAT0, LON0, lat, AZ)))
        assert rhumb_longitude_mean(LAT0, LON0, lat, AZ) == pytest.approx(exact, abs=math.radians(0.05))
    assert gaps == sorted(gaps) and gaps[0] > 0
