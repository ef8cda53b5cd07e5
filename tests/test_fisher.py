"""Cramer-Rao machinery on cases with known answers."""

import numpy as np
import pytest

from xnav.fisher import cramer_rao, delay_partials, fisher_matrix, phase_information, principal_axes


def gaussian_pulse(width, m=4096):
    phi = np.arange(m) / m
    d = (phi - 0.5 + 0.5) % 1.0 - 0.5
    return np.exp(-0.5 * (d / width) ** 2)


def test_phase_information_of_gaussian_pulse_without_background():
    # Location of a Gaussian of width s in phase: Fisher information per photon 1/s^2.
    s = 0.02
    rate = 100.0
    q = phase_information(gaussian_pulse(s), rate, 0.0 + 1e-12)
    assert q == pytest.approx(rate / s**2, rel=1e-6)


def test_background_lowers_information():
    p = gaussian_pulse(0.05)
    q0 = phase_information(p, 130.0, 1e-9)
    q1 = phase_information(p, 130.0, 1200.0)
    assert q1 < q0 / 2


def test_toa_bound_for_phase_offset_only():
    # Only the phase offset: sigma_phi = 1/sqrt(Q T) = s/sqrt(N) for a Gaussian pulse.
    s, rate, T = 0.03, 50.0, 1000.0
    q = phase_information(gaussian_pulse(s), rate, 1e-12)
    g = np.zeros((10, 1))
    g[:, 0] = np.linspace(-1, 1, 10)
    fim = fisher_matrix(g, np.full(10, T / 10), 30.0, q)
    cov = np.linalg.inv(fim)
    assert np.sqrt(cov[0, 0]) == pytest.approx(s / np.sqrt(rate * T), rel=1e-3)


def test_constant_delay_partial_is_degenerate_with_phase_offset():
    # A parameter whose delay partial is constant in time cannot be told from a phase offset.
    q = 10.0
    g = np.ones((50, 1)) * 1e-6
    g2 = np.column_stack([g[:, 0], np.linspace(0, 1e-6, 50)])
    b_free = cramer_rao(fisher_matrix(g2, np.ones(50), 30.0, q, phase_offset=False), False)
    b_nuis = cramer_rao(fisher_matrix(g2, np.ones(50), 30.0, q, phase_offset=True), True)
    assert np.isfinite(b_free.sigma).all()
    assert np.isinf(b_nuis.sigma[0])
    assert np.all(b_nuis.one_at_a_time == pytest.approx(b_free.one_at_a_time))


def test_delay_partials_and_axes():
    n = np.array([1.0, 0.0, 0.0])
    dr = np.zeros((4, 3, 2))
    dr[:, 0, 0] = 3e8  # 1 s of delay per unit of theta_0
    dr[:, 1, 1] = 3e8  # perpendicular to the pulsar: no delay
    g = delay_partials(n, dr)
    assert g[:, 0] == pytest.approx(299792458.0 * 0 + 3e8 / 299792458.0)
    assert np.all(g[:, 1] == 0)
    ax, vec = principal_axes(np.diag([4.0, 1.0, 9.0]))
    assert ax == pytest.approx([3.0, 2.0, 1.0])
    assert abs(vec[2, 0]) == pytest.approx(1.0)
