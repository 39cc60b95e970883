"""Longitude from a sighted landmark, judged by geographiclib's Direct problem (independent truth)."""

import itertools
import math
import re

import pytest
from geographiclib.geodesic import Geodesic
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from companion.nav import (
    IllConditionedError,
    geodesic_longitude,
    radii_of_curvature_m,
    rhumb_longitude,
    rhumb_longitude_ellipsoid,
    solve_longitude,
)

GEOD = Geodesic.WGS84
r = math.radians


def landmark_from(lat_deg, lon_deg, azimuth_deg, distance_m):
    g = GEOD.Direct(lat_deg, lon_deg, azimuth_deg, distance_m)
    return g["lat2"], g["lon2"]


def east_metres(lat_deg, dlon_rad):
    _, n = radii_of_curvature_m(r(lat_deg))
    return n * math.cos(r(lat_deg)) * dlon_rad


def second_points(lat, lon, lat0, lon0, azimuth, max_range_m) -> list[float]:
    """Longitudes (deg) of the points of latitude lat other than lon (more than 1 km from it),
    within max_range_m of the landmark, that see it at the same azimuth: sign changes of the
    azimuth error along the parallel, by geographiclib."""
    reach_deg = math.degrees(max_range_m / max(east_metres(lat, 1.0), 1.0))  # range, as longitude
    grid = [lon + 2.5 * reach_deg * (k / 1000.0 - 1.0) for k in range(2001)]
    errs = []
    for x in grid:
        g = GEOD.Inverse(lat, x, lat0, lon0)
        errs.append(((g["azi1"] - azimuth + 180.0) % 360.0 - 180.0, g["s12"], x))
    found = []
    for (e1, s1, x1), (e2, s2, _) in itertools.pairwise(errs):
        near = abs(e1) < 90 and abs(e2) < 90 and min(s1, s2) <= max_range_m
        if near and e1 * e2 <= 0 and abs(east_metres(lat, r(x1 - lon))) > 1e3:
            found.append(x1)
    return found


def second_point_sees_it(lat, lon, lat0, lon0, azimuth, max_range_m) -> bool:
    return bool(second_points(lat, lon, lat0, lon0, azimuth, max_range_m))


@settings(max_examples=150, deadline=None)
@example(lat=-80.0, lon=0.0, azimuth=92.8671875, distance=30990.0)  # a second point 51 km away
@given(
    lat=st.floats(-80, 80),
    lon=st.floats(-179, 179),
    azimuth=st.floats(-180, 180),
    distance=st.floats(200, 600_000),
)
def test_geodesic_solver_recovers_a_direct_position_to_a_millimetre(lat, lon, azimuth, distance):
    assume(abs(math.cos(r(azimuth))) > 0.05)  # away from the ill-conditioned +-90 deg
    lat0, lon0 = landmark_from(lat, lon, azimuth, distance)
    assume(abs(lat0 - lat) > 1e-6)
    try:
        # the sighting bounds the range: the user knows the landmark is not 3x farther
        sol = solve_longitude(r(lat0), r(lon0), r(lat), r(azimuth), max_range_m=2 * distance + 20e3)
    except IllConditionedError:
        # Only where it really is: another point of the parallel, within the range, sees the
        # landmark at the same azimuth (geographiclib's Inverse along the parallel), or the line
        # grazes the parallel (toward +-90 deg, far from the landmark).
        grazing = abs(math.cos(r(azimuth))) < 0.5 and distance > 50e3
        assert grazing or second_point_sees_it(lat, lon, lat0, lon0, azimuth, 2 * distance + 20e3)
        return
    dlon = (sol.lon_rad - r(lon) + math.pi) % (2 * math.pi) - math.pi
    # 1 mm, plus what double-precision azimuths (~4e-15 rad, geographiclib's own round-off)
    # allow where the line runs nearly along the parallel (lat -37, A 93 deg, 443 km: 1.7 mm).
    round_off_m = abs(east_metres(lat, sol.dlon_dazimuth * 4e-15))
    assert abs(east_metres(lat, dlon)) < 1e-3 + round_off_m
    if abs(math.cos(r(azimuth))) > 0.2:
        assert abs(east_metres(lat, dlon)) < 1e-3


@pytest.mark.parametrize(
    ("distance_m", "low_m", "high_m"),
    [(10e3, 5.0, 30.0), (100e3, 700.0, 2_000.0), (500e3, 20e3, 60e3)],
)
def test_rhumb_error_for_a_sighted_azimuth_as_in_navigation_md(distance_m, low_m, high_m):
    # docs/physics.md: at 45 deg and A = 60 deg, ~14 m at 10 km, ~1.4 km at 100 km, ~36 km at 500 km.
    lat0, lon0 = landmark_from(45.0, 30.0, 60.0, distance_m)
    for rhumb in (rhumb_longitude, rhumb_longitude_ellipsoid):
        err_m = abs(east_metres(45.0, rhumb(r(lat0), r(lon0), r(45.0), r(60.0)) - r(30.0)))
        assert low_m < err_m < high_m, (rhumb.__name__, err_m)
    # The ellipsoidal rhumb isolates the rhumb-vs-geodesic part: the quoted figures to 10 %.
    err_m = abs(east_metres(45.0, rhumb_longitude_ellipsoid(r(lat0), r(lon0), r(45.0), r(60.0)) - r(30.0)))
    quoted = {10e3: 14.0, 100e3: 1400.0, 500e3: 36e3}[distance_m]
    assert err_m == pytest.approx(quoted, rel=0.1)


def test_sensitivities_match_finite_differences_of_the_solver():
    lat0, lon0 = landmark_from(48.0, 30.0, -58.0, 50e3)
    sol = solve_longitude(r(lat0), r(lon0), r(48.0), r(-58.0))
    h = 1e-6
    up = geodesic_longitude(r(lat0), r(lon0), r(48.0) + h, r(-58.0))
    down = geodesic_longitude(r(lat0), r(lon0), r(48.0) - h, r(-58.0))
    assert sol.dlon_dlat == pytest.approx((up - down) / (2 * h), rel=1e-5)
    up = geodesic_longitude(r(lat0), r(lon0), r(48.0), r(-58.0) + h)
    down = geodesic_longitude(r(lat0), r(lon0), r(48.0), r(-58.0) - h)
    assert sol.dlon_dazimuth == pytest.approx((up - down) / (2 * h), rel=1e-5)
    # Position slides along the bearing line: R dphi / |cos A| (docs/physics.md); exact as the
    # landmark gets close (the line's azimuth turns with the meridians' convergence).
    lat0, lon0 = landmark_from(48.0, 30.0, -58.0, 2e3)
    sol = solve_longitude(r(lat0), r(lon0), r(48.0), r(-58.0))
    m, n = radii_of_curvature_m(r(48.0))
    east_per_north = n * math.cos(r(48.0)) * sol.dlon_dlat / m
    assert abs(east_per_north) == pytest.approx(abs(math.tan(r(-58.0))), rel=0.01)


@pytest.mark.parametrize("method", ["geodesic", "rhumb_ellipsoid", "rhumb", "rhumb_approx", "rhumb_mean"])
def test_ill_conditioned_geometry_is_an_error_not_a_number(method):
    with pytest.raises(IllConditionedError, match="ill-conditioned"):
        solve_longitude(r(50), r(30), r(48), r(89.8), method)
    with pytest.raises(IllConditionedError, match="ill-conditioned"):
        solve_longitude(r(50), r(30), r(48), r(-90.0), method)
    with pytest.raises(IllConditionedError, match="pole"):
        solve_longitude(r(89.9), r(30), r(89.8), r(10), method)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((r(91), r(30), r(48), r(10)), r"lat0 must be a finite latitude in \[-1.5708"),
        ((r(50), r(30), -r(95), r(10)), "lat must be a finite latitude"),
        ((r(50), math.nan, r(48), r(10)), "lon0 must be a finite number"),
        ((r(50), r(30), r(48), math.inf), "azimuth must be a finite azimuth"),
    ],
)
def test_out_of_domain_input_names_the_argument(args, match):
    with pytest.raises(ValueError, match=match):
        geodesic_longitude(*args)
    with pytest.raises(ValueError, match=match):
        rhumb_longitude(*args)


def test_same_latitude_as_the_landmark_is_undetermined():
    with pytest.raises(IllConditionedError, match="undetermined"):
        geodesic_longitude(r(48), r(30), r(48), r(10))


def test_unknown_method():
    with pytest.raises(ValueError, match="method must be one of"):
        solve_longitude(r(50), r(30), r(48), r(10), "loxodrome")


def independent_slide(lat_deg, lat0_deg, lon0_deg, distance_m, h_deg=1e-6):
    """Metres the point slides east per metre of latitude error, and per metre of D dA across the
    line, at the true position (lat_deg, 0): implicit derivatives of geographiclib's azi1(lat, lon)
    to the landmark, by central differences (the solver's own numbers are not used)."""
    def azi(la, lo):
        return GEOD.Inverse(la, lo, lat0_deg, lon0_deg)["azi1"]

    g_lon = (azi(lat_deg, h_deg) - azi(lat_deg, -h_deg)) / (2 * h_deg)  # deg per deg: no unit
    g_lat = (azi(lat_deg + h_deg, 0.0) - azi(lat_deg - h_deg, 0.0)) / (2 * h_deg)
    m, n = radii_of_curvature_m(r(lat_deg))
    east_per_rad = n * math.cos(r(lat_deg))
    per_north = east_per_rad * abs(g_lat / g_lon) / m
    per_cross = east_per_rad * abs(1.0 / g_lon) / distance_m  # dlon/dA, rad per rad
    return per_north, per_cross


def grazing_geometry(target_slide, lat_deg=60.0, azimuth_deg=85.0):
    """The landmark distance along the azimuth at which the point slides ``target_slide`` m per m
    (the slide grows without bound towards ~321.5 km, where the bearing line touches the parallel;
    across the line it is ~0.5 % larger than along it): bisection on the independent slide."""
    lo, hi = 250e3, 321.4e3
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lat0, lon0 = landmark_from(lat_deg, 0.0, azimuth_deg, mid)
        if max(independent_slide(lat_deg, lat0, lon0, mid)) < target_slide:
            lo = mid
        else:
            hi = mid
    lat0, lon0 = landmark_from(lat_deg, 0.0, azimuth_deg, lo)
    return lat0, lon0, lo


@pytest.mark.parametrize("sign", [1.0, -1.0])  # the east-west mirror flips the partials' signs
def test_the_grazing_cut_off_is_a_slide_of_a_thousand_metres_per_metre(sign):
    # MAX_SLIDE: no fix where the point slides more than 1,000 m east per metre of error, the
    # larger of the two slides. The range bound (1 km past the truth) keeps the line's second
    # crossing, a few km farther, out of reach. At 1002.5 only the slide across the line is over
    # 1,000 (along it: 997.9): the larger one decides.
    az = sign * 85.0
    for target, rejected in ((985.0, False), (1002.5, True), (1015.0, True)):
        lat0, lon0, distance = grazing_geometry(target, azimuth_deg=az)
        slides = independent_slide(60.0, lat0, lon0, distance)
        slide = max(slides)
        assert target != 1002.5 or min(slides) < 999.0
        assert slide == pytest.approx(target, rel=1e-3)
        args = (r(lat0), r(lon0), r(60.0), r(az))
        if rejected:
            with pytest.raises(IllConditionedError, match=r"grazes the latitude parallel") as err:
                solve_longitude(*args, max_range_m=distance + 1e3)
            said = float(re.search(r"slides (\d+) m per metre", str(err.value)).group(1))
            assert said == pytest.approx(slide, abs=1.0)  # the larger slide, whatever its sign
        else:
            sol = solve_longitude(*args, max_range_m=distance + 1e3)
            assert abs(east_metres(60.0, _wrap(sol.lon_rad))) < 0.05  # still the true point (lon 0)


def _wrap(x):
    return (x + math.pi) % (2 * math.pi) - math.pi


def test_a_second_point_that_sees_the_landmark_at_the_same_azimuth_is_an_ambiguity():
    # lat -80, A 92.87 deg, 31 km: the geodesic crosses the parallel again ~51 km east of the truth
    lat, lon, az, dist = -80.0, 0.0, 92.8671875, 30990.0
    lat0, lon0 = landmark_from(lat, lon, az, dist)
    wide = 2 * dist + 20e3
    (other,) = second_points(lat, lon, lat0, lon0, az, wide)  # geographiclib says: two points
    with pytest.raises(IllConditionedError, match=r"two points on this latitude, about \d+ km apart") as err:
        solve_longitude(r(lat0), r(lon0), r(lat), r(az), max_range_m=wide)
    apart_km = float(re.search(r"about (\d+) km apart", str(err.value)).group(1))
    assert apart_km == pytest.approx(abs(east_metres(lat, r(other - lon))) / 1e3, abs=2.0)
    # the same sighting with the range bounded so that the other point is out of reach: one answer
    narrow = dist + 2e3
    assert not second_point_sees_it(lat, lon, lat0, lon0, az, narrow)
    sol = solve_longitude(r(lat0), r(lon0), r(lat), r(az), max_range_m=narrow)
    assert abs(east_metres(lat, _wrap(sol.lon_rad - r(lon)))) < 1e-2


def _isometric_derivative(lat, e):
    """d psi / d phi of psi = atanh(sin phi) - e atanh(e sin phi): (1 - e^2) / ((1 - e^2 sin^2) cos)."""
    return (1 - e * e) / ((1 - (e * math.sin(lat)) ** 2) * math.cos(lat))


@pytest.mark.parametrize("method", ["rhumb", "rhumb_ellipsoid", "rhumb_approx", "rhumb_mean"])
@pytest.mark.parametrize(("lat0_deg", "lat_deg", "az_deg"), [(50.0, 48.0, -58.0), (-12.5, -10.0, 160.0),
                                                              (31.0, 30.0, 20.0)])
def test_rhumb_sensitivities_are_the_closed_form_derivatives(method, lat0_deg, lat_deg, az_deg):
    """d lon / d lat and d lon / d A of eq. (7), (8), (9) and the ellipsoidal rhumb line, by hand."""
    from companion.nav.constants import WGS84_E

    lat0, lat, az = r(lat0_deg), r(lat_deg), r(az_deg)
    half, mid = (lat - lat0) / 2, (lat + lat0) / 2
    dpsi = {  # the bracket f(phi) multiplying tan A, and its derivative in phi
        "rhumb": (math.atanh(math.sin(lat)) - math.atanh(math.sin(lat0)), 1 / math.cos(lat)),
        "rhumb_ellipsoid": (
            (math.atanh(math.sin(lat)) - WGS84_E * math.atanh(WGS84_E * math.sin(lat)))
            - (math.atanh(math.sin(lat0)) - WGS84_E * math.atanh(WGS84_E * math.sin(lat0))),
            _isometric_derivative(lat, WGS84_E)),
        # d/dphi [2 sin((phi - phi0)/2) / cos((phi + phi0)/2)] = cos(phi0) / cos^2(phi_m)
        "rhumb_approx": (2 * math.sin(half) / math.cos(mid), math.cos(lat0) / math.cos(mid) ** 2),
        # d/dphi [(phi - phi0) / cos(phi_m)] = (cos phi_m + (phi - phi0)/2 sin phi_m) / cos^2 phi_m
        "rhumb_mean": (2 * half / math.cos(mid),
                       (math.cos(mid) + half * math.sin(mid)) / math.cos(mid) ** 2),
    }[method]
    sol = solve_longitude(r(lat0_deg), r(5.0), lat, az, method)
    assert sol.dlon_dlat == pytest.approx(math.tan(az) * dpsi[1], rel=1e-6)
    assert sol.dlon_dazimuth == pytest.approx(dpsi[0] / math.cos(az) ** 2, rel=1e-6)
    assert _wrap(sol.lon_rad - r(5.0)) == pytest.approx(math.tan(az) * dpsi[0], rel=1e-12)
