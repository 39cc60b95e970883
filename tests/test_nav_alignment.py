"""Latitude and gyrocompassing: round trips through the closed-form physics of a vehicle at rest."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav import (
    EARTH_RATE_RAD_S,
    attitude_jacobian,
    dcm_body_to_ned,
    earth_rate_ned_rad_s,
    gyrocompass,
    latitude,
    normal_gravity_m_s2,
    specific_force_ned_m_s2,
)


def body_vectors(lat, roll, pitch, heading, height_m=0.0):
    """Closed-form truth: Earth rate and specific force of an IMU at rest, resolved in FRD body."""
    c_nb = dcm_body_to_ned(roll, pitch, heading).T
    return c_nb @ earth_rate_ned_rad_s(lat), c_nb @ specific_force_ned_m_s2(lat, height_m)


def angle_diff(a, b):
    return (a - b + math.pi) % (2 * math.pi) - math.pi


lats = st.floats(-85, 85).map(math.radians)
tilts = st.floats(-20, 20).map(math.radians)
headings = st.floats(0, 359.999).map(math.radians)


@settings(max_examples=300, deadline=None)
@given(lat=lats, roll=tilts, pitch=tilts, heading=headings, height=st.floats(-400, 9000))
def test_round_trip_latitude_and_attitude(lat, roll, pitch, heading, height):
    w_b, f_b = body_vectors(lat, roll, pitch, heading, height)
    assert latitude(w_b, f_b) == pytest.approx(lat, abs=1e-9)
    assert latitude(w_b, f_b, method="arcsin") == pytest.approx(lat, abs=1e-9)
    att = gyrocompass(w_b, f_b)
    assert att.roll_rad == pytest.approx(roll, abs=1e-9)
    assert att.pitch_rad == pytest.approx(pitch, abs=1e-9)
    assert abs(angle_diff(att.heading_rad, heading)) < 1e-9
    assert 0.0 <= att.heading_rad < 2 * math.pi


def test_frd_conventions_by_hand():
    # Level, facing east at 45 N: body x = east, y = south, z = down.
    lat = math.radians(45)
    w_b, f_b = body_vectors(lat, 0.0, 0.0, math.pi / 2)
    omega = EARTH_RATE_RAD_S
    np.testing.assert_allclose(w_b, [0.0, -omega * math.cos(lat), -omega * math.sin(lat)], atol=1e-18)
    np.testing.assert_allclose(f_b, [0.0, 0.0, -normal_gravity_m_s2(lat)], atol=1e-12)
    assert math.degrees(gyrocompass(w_b, f_b).heading_rad) == pytest.approx(90.0, abs=1e-9)
    # Nose up 10 deg: the accelerometer x axis sees +g sin(10 deg).
    _, f_b = body_vectors(lat, 0.0, math.radians(10), 0.0)
    assert f_b[0] == pytest.approx(normal_gravity_m_s2(lat) * math.sin(math.radians(10)))
    # Southern hemisphere gives negative latitude.
    w_b, f_b = body_vectors(math.radians(-33.9), 0.0, 0.0, 0.3)
    assert math.degrees(latitude(w_b, f_b)) == pytest.approx(-33.9, abs=1e-9)


def test_atan2_cancels_a_common_gyro_scale_error_but_arcsin_does_not():
    lat = math.radians(50)
    w_b, f_b = body_vectors(lat, 0.02, -0.03, 1.0)
    assert latitude(1.01 * w_b, f_b) == pytest.approx(lat, abs=1e-12)
    assert abs(latitude(1.01 * w_b, f_b, method="arcsin") - lat) > 1e-3
    with pytest.raises(ValueError, match=r"outside \[-1, 1\]"):
        latitude(2.0 * w_b, f_b, method="arcsin")


def test_jacobian_matches_the_textbook_bias_sensitivities():
    # docs/physics.md: dphi ~ (b_U cos phi - b_N sin phi)/Omega + a_N/g, b_E does not enter;
    # dpsi ~ b_E/(Omega cos phi) + (a_E/g) tan phi. Checked level and facing north (body = NED).
    lat = math.radians(40)
    g = normal_gravity_m_s2(lat)
    w_b, f_b = body_vectors(lat, 0.0, 0.0, 0.0)
    jac = attitude_jacobian(w_b, f_b)
    omega = EARTH_RATE_RAD_S
    # Body = NED: b_N = b_x, b_E = b_y, b_U = -b_z; a_N = a_x, a_E = a_y.
    np.testing.assert_allclose(
        jac[0, :],
        [-math.sin(lat) / omega, 0.0, -math.cos(lat) / omega, 1 / g, 0.0, 0.0],
        rtol=1e-5,
        atol=1e-6,
    )
    # By hand, body = NED: e = d x w ~ (-b_E, Omega cos phi, 0), so psi_hat = atan2(-b_E, Omega cos phi)
    # and d psi_hat / d b_E = -1/(Omega cos phi); an east accel bias tilts d by -a_E/g about north,
    # e_x ~ (a_E/g) tan phi, so d psi_hat / d a_E = +tan(phi)/g. docs/physics.md's magnitudes.
    assert jac[1, 1] == pytest.approx(-1 / (omega * math.cos(lat)), rel=1e-5)
    assert jac[1, 4] == pytest.approx(math.tan(lat) / g, rel=1e-5)
    assert jac[1, 0] == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([0, 0, 0], [0, 0, -9.8]), "omega_b_rad_s must be non-zero"),
        (([1e-5, 0, 0], [0, 0, 0]), "f_b_m_s2 must be non-zero"),
        (([math.nan, 0, 0], [0, 0, -9.8]), "omega_b_rad_s must be finite"),
        (([1e-5, 0, math.inf], [0, 0, -9.8]), "omega_b_rad_s must be finite"),
        (([1e-5, 0], [0, 0, -9.8]), "omega_b_rad_s must be a 3-vector"),
    ],
)
def test_bad_vectors_name_the_argument(args, match):
    with pytest.raises(ValueError, match=match):
        latitude(*args)
    with pytest.raises(ValueError, match=match):
        gyrocompass(*args)


def test_unknown_method_and_pole():
    w_b, f_b = body_vectors(0.5, 0, 0, 0)
    with pytest.raises(ValueError, match="method must be one of"):
        latitude(w_b, f_b, method="sine")
    with pytest.raises(ValueError, match="heading is undefined"):
        gyrocompass([0, 0, -EARTH_RATE_RAD_S], [0, 0, -9.8])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=6, max_size=6))
def test_cross_is_numpys_to_the_bit(v):
    from companion.nav.alignment import _cross

    a, b = np.array(v[:3]), np.array(v[3:])
    assert _cross(a, b).tobytes() == np.cross(a, b).tobytes()


@given(lat=lats, roll=st.floats(-179, 179).map(math.radians), pitch=st.floats(-80, 80).map(math.radians),
       heading=headings)
def test_level_attitude_is_the_tilt_for_any_roll_and_steep_pitch(lat, roll, pitch, heading):
    """T&W eq. 10.2: f_b = C_nb (0, 0, -g) gives roll atan2(-f_y, -f_z), pitch atan2(f_x, ...)."""
    from companion.nav.alignment import level_attitude

    _, f_b = body_vectors(lat, roll, pitch, heading)
    got_roll, got_pitch = level_attitude(f_b)
    assert abs(angle_diff(got_roll, roll)) < 1e-9 and got_pitch == pytest.approx(pitch, abs=1e-9)


@given(lat=lats, roll=tilts, pitch=tilts, heading=headings,
       noise=st.lists(st.floats(-3e-5, 3e-5), min_size=6, max_size=6))
def test_body_to_ned_dcm_is_a_rotation_and_the_true_one_for_exact_vectors(lat, roll, pitch, heading, noise):
    """Orthonormal with determinant +1 for any (noisy) pair of vectors, and C_b^n itself for the
    exact ones."""
    from companion.nav.alignment import body_to_ned_dcm

    w_b, f_b = body_vectors(lat, roll, pitch, heading)
    c = body_to_ned_dcm(w_b + np.array(noise[:3]), f_b * (1 + np.array(noise[3:])))
    np.testing.assert_allclose(c @ c.T, np.eye(3), rtol=0, atol=1e-12)
    assert np.linalg.det(c) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(body_to_ned_dcm(w_b, f_b), dcm_body_to_ned(roll, pitch, heading),
                               rtol=0, atol=1e-9)


@pytest.mark.parametrize(("tilt", "undefined"), [(0.5e-12, True), (1.5e-12, False)])
def test_heading_is_undefined_within_1e_12_of_the_vertical(tilt, undefined):
    """The gyro vector within 1e-12 rad of the vertical (a pole, or a gyro that resolves no
    horizontal Earth rate): no heading; just beyond, a heading (atan2 of the tiny east part)."""
    w = EARTH_RATE_RAD_S * np.array([math.sin(tilt), 0.0, -math.cos(tilt)])
    if undefined:
        with pytest.raises(ValueError, match="heading is undefined"):
            gyrocompass(w, [0, 0, -9.8])
    else:
        assert gyrocompass(w, [0, 0, -9.8]).heading_rad == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("ratio", [1.02, 1.5, -1.02, -1.5])  # negative: a downward (southern) reading
def test_arcsin_latitude_refuses_a_vertical_rate_above_omega_in_words(ratio):
    """Eq. (4) needs (w . g) / (g Omega) in [-1, 1]: a gyro reading more than Omega on the
    vertical (bias or scale error) is refused with the reason, atan2 still answers."""
    w = ratio * EARTH_RATE_RAD_S * np.array([0.0, 0.0, -1.0]) + np.array([1e-7, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"outside \[-1, 1\] for the paper's eq. \(4\)"):
        latitude(w, [0, 0, -9.8], method="arcsin")
    assert latitude(w, [0, 0, -9.8]) == pytest.approx(math.copysign(math.pi / 2, ratio), abs=0.01)


@pytest.mark.parametrize("pole", [1.0, -1.0])
def test_arcsin_latitude_takes_the_poles_where_the_vertical_rate_is_omega_itself(pole):
    """At a pole the whole Earth rate is vertical: (w . g) / (g Omega) is exactly +-1, the edge of
    eq. (4)'s domain, and arcsin gives +-90 deg (the closed form), not a refusal."""
    w = pole * EARTH_RATE_RAD_S * np.array([0.0, 0.0, -1.0])  # FRD level: up is -z
    assert latitude(w, [0, 0, -9.8], method="arcsin") == pytest.approx(pole * math.pi / 2, abs=1e-12)
