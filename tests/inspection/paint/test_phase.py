"""Phase measurement: general least squares, the paper's Eq. 3, unwrapping, Eq. 4."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.paint import (
    fit_fringe_model,
    fringe_modulation,
    phase_derivative,
    phase_shift_weights,
    unwrap_phase,
    wrapped_phase,
    wrapped_phase_seven_step,
)

SCHEDULES = {
    "3x2pi/3": [2 * np.pi * n / 3 for n in range(3)],
    "4xpi/2": [np.pi / 2 * n for n in range(4)],
    "5x2pi/5": [2 * np.pi * n / 5 for n in range(5)],
    "7x2pi/7": [2 * np.pi * n / 7 for n in range(7)],
    "7xpi/2": [np.pi / 2 * n for n in range(7)],
    "nonuniform": [0.0, 0.7, 1.9, 3.1, 4.0, 5.5],
}


def _field(shape=(40, 56)):
    y, x = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    phi = 0.45 * x + 0.002 * (x - 20) ** 2 + 0.12 * y
    a = 20000 + 3000 * np.sin(y / 7)
    b = 15000 + 2000 * np.cos(x / 11)
    return phi, a, b


def _images(phi, a, b, shifts, dtype=np.uint16):
    return [np.round(a + b * np.cos(phi + d)).astype(dtype) for d in shifts]


def _angle_err(p, q):
    return np.abs(np.angle(np.exp(1j * (np.asarray(p, float) - q))))


@pytest.mark.parametrize("name", sorted(SCHEDULES))
def test_least_squares_recovers_phase_modulation_and_ambient(name):
    phi, a, b = _field()
    shifts = SCHEDULES[name]
    fit = fit_fringe_model(_images(phi, a, b, shifts), shifts, with_ambient=True)
    assert fit.c.dtype == np.float32 and fit.c.shape == phi.shape
    assert _angle_err(wrapped_phase(fit.c, fit.s), phi).max() < 5e-4
    np.testing.assert_allclose(fringe_modulation(fit.c, fit.s), b, rtol=2e-4, atol=1.0)
    np.testing.assert_allclose(fit.ambient, a, rtol=2e-5, atol=1.0)


def test_wrapped_phase_range():
    phi, a, b = _field()
    shifts = SCHEDULES["4xpi/2"]
    fit = fit_fringe_model(_images(phi, a, b, shifts), shifts)
    p = wrapped_phase(fit.c, fit.s)
    assert p.min() >= 0.0 and p.max() <= 2 * np.pi + 1e-6


def test_weights_invert_the_design_for_random_schedules():
    rng = np.random.default_rng(3)
    for n in (3, 4, 6, 9):
        shifts = np.sort(rng.uniform(0, 2 * np.pi, n))
        design = np.stack([np.ones(n), np.cos(shifts), -np.sin(shifts)], axis=1)
        w = phase_shift_weights(shifts)
        np.testing.assert_allclose(w @ design, np.eye(3), atol=1e-9)


def test_uint8_and_uint16_give_the_same_phase():
    phi, _, _ = _field()
    shifts = SCHEDULES["5x2pi/5"]
    i8 = [np.round(120 + 90 * np.cos(phi + d)).astype(np.uint8) for d in shifts]
    i16 = [im.astype(np.uint16) * 257 for im in i8]
    f8, f16 = fit_fringe_model(i8, shifts), fit_fringe_model(i16, shifts)
    assert _angle_err(wrapped_phase(f8.c, f8.s), wrapped_phase(f16.c, f16.s)).max() < 1e-4


def test_ambient_drift_fit_removes_a_linear_stray_light_drift():
    phi, a, b = _field()
    shifts = SCHEDULES["7x2pi/7"]
    imgs = [
        np.round(a + 400.0 * n + b * np.cos(phi + d)).astype(np.uint16)
        for n, d in enumerate(shifts)
    ]
    plain = fit_fringe_model(imgs, shifts)
    drift = fit_fringe_model(imgs, shifts, ambient_drift=True)
    err_plain = _angle_err(wrapped_phase(plain.c, plain.s), phi).max()
    err_drift = _angle_err(wrapped_phase(drift.c, drift.s), phi).max()
    assert err_plain > 0.02  # the drift leaks into C and S without the extra term
    assert err_drift < 5e-4


# --------------------------------------------------------------------------- Eq. 3


@pytest.mark.parametrize("first", [0.0, 0.4, -1.3])
def test_seven_step_formula_equals_least_squares_for_quarter_period_shifts(first):
    phi, a, b = _field()
    shifts = [first + np.pi / 2 * n for n in range(7)]
    imgs = _images(phi, a, b, shifts)
    eq3 = wrapped_phase_seven_step(imgs, first_shift_rad=first)
    fit = fit_fringe_model(imgs, shifts)
    general = wrapped_phase(fit.c, fit.s)
    assert _angle_err(eq3, general).max() < 5e-4
    assert _angle_err(eq3, phi).max() < 5e-4


def test_seven_step_formula_is_wrong_for_the_papers_own_2pi_over_7_shifts():
    phi, a, b = _field()
    shifts = SCHEDULES["7x2pi/7"]  # Eq. 1 of the paint paper
    imgs = _images(phi, a, b, shifts)
    eq3_err = _angle_err(wrapped_phase_seven_step(imgs), phi)
    fit = fit_fringe_model(imgs, shifts)
    assert eq3_err.max() > 0.5  # radians: the closed form does not hold
    assert np.median(eq3_err) > 0.05
    assert _angle_err(wrapped_phase(fit.c, fit.s), phi).max() < 5e-4


def test_seven_step_formula_needs_seven_images():
    phi, a, b = _field()
    with pytest.raises(ValueError, match="7 images"):
        wrapped_phase_seven_step(_images(phi, a, b, SCHEDULES["5x2pi/5"]))


# --------------------------------------------------------------------------- derivative


@pytest.mark.parametrize("axis", ["x", "y"])
def test_derivative_of_wrapped_phase_equals_derivative_of_unwrapped(axis):
    # true phase steps between neighbours stay below pi (here at most ~1.6 rad)
    y, x = np.mgrid[0:48, 0:64].astype(np.float64)
    true = 1.1 * x + 0.004 * (x - 30) ** 2 + 0.9 * y + 0.3 * np.sin(y / 5)
    wrapped = np.mod(true, 2 * np.pi).astype(np.float32)
    ax = 1 if axis == "x" else 0
    expected = np.gradient(true, axis=ax)
    got = phase_derivative(wrapped, axis, absolute=False)
    assert got.dtype == np.float32 and got.shape == true.shape
    np.testing.assert_allclose(got, expected, atol=2e-4)
    # and equals the derivative of the scikit-image unwrapped phase
    unwrapped = unwrap_phase(wrapped)
    np.testing.assert_allclose(got, np.gradient(unwrapped.astype(np.float64), axis=ax), atol=2e-4)


def test_derivative_is_absolute_by_default_as_eq4():
    y, x = np.mgrid[0:16, 0:20].astype(np.float64)
    true = -0.8 * x  # decreasing phase: negative derivative
    wrapped = np.mod(true, 2 * np.pi)
    np.testing.assert_allclose(phase_derivative(wrapped, "x"), 0.8, atol=2e-4)
    np.testing.assert_allclose(phase_derivative(wrapped, "x", absolute=False), -0.8, atol=2e-4)


def test_derivative_accepts_any_phase_range():
    y, x = np.mgrid[0:16, 0:20].astype(np.float64)
    true = 0.7 * x - 50.0
    a = phase_derivative(true, "x", absolute=False)  # unwrapped, negative values
    b = phase_derivative(np.angle(np.exp(1j * true)), "x", absolute=False)  # (-pi, pi]
    np.testing.assert_allclose(a, 0.7, atol=2e-4)
    np.testing.assert_allclose(b, 0.7, atol=2e-4)


def test_unwrap_phase_with_mask():
    y, x = np.mgrid[0:32, 0:40].astype(np.float64)
    true = 0.6 * x + 0.2 * y
    mask = np.zeros(true.shape, bool)
    mask[4:28, 5:35] = True
    out = unwrap_phase(np.mod(true, 2 * np.pi), mask)
    assert np.isnan(out[~mask]).all()
    offset = out[mask] - true[mask]
    np.testing.assert_allclose(offset, offset[0], atol=1e-4)
    assert abs(offset[0] / (2 * np.pi) - round(offset[0] / (2 * np.pi))) < 1e-4


# --------------------------------------------------------------------------- bad input


def test_fewer_than_three_shifts():
    with pytest.raises(ValueError, match="at least 3"):
        phase_shift_weights([0.0, 1.0])


@pytest.mark.parametrize("shifts", [[0.5] * 5, [0.0, np.pi, 2 * np.pi], [0.0, np.pi, 0.0, np.pi]])
def test_degenerate_schedules_are_refused(shifts):
    with pytest.raises(ValueError, match="degenerate"):
        phase_shift_weights(shifts)


def test_ambient_drift_needs_four_shifts():
    with pytest.raises(ValueError, match="at least 4"):
        phase_shift_weights([0, 2, 4], ambient_drift=True)


def test_non_finite_shifts():
    with pytest.raises(ValueError, match="finite"):
        phase_shift_weights([0, 1, float("nan")])


def test_count_mismatch():
    imgs = [np.zeros((8, 8), np.uint8)] * 4
    with pytest.raises(ValueError, match="4 images"):
        fit_fringe_model(imgs, [0, 1, 2, 3, 4])


def test_mismatched_shapes_and_dtypes():
    with pytest.raises(ValueError, match=r"images\[2\]: shape"):
        fit_fringe_model([np.zeros((8, 8), np.uint8)] * 2 + [np.zeros((8, 9), np.uint8)], [0, 2, 4])
    with pytest.raises(ValueError, match=r"images\[1\]: dtype uint16 differs"):
        fit_fringe_model(
            [np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint16), np.zeros((8, 8), np.uint8)],
            [0, 2, 4],
        )


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((8, 8), np.float32), "expected dtype uint8, uint16"),
        (np.zeros((8, 8, 3), np.uint8), "one-channel image"),
        (np.zeros(8, np.uint8), "one-channel image"),
    ],
)
def test_wrong_dtype_or_ndim(bad, message):
    with pytest.raises(ValueError, match=message):
        fit_fringe_model([bad] * 3, [0, 2, 4])


def test_bad_axis():
    with pytest.raises(ValueError, match="axis"):
        phase_derivative(np.zeros((4, 4), np.float32), "z")
