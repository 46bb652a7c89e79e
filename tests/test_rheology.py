"""Pointwise laws: identities from their definitions and derivatives against finite differences."""
import numpy as np
import pytest

from ngfpetsc import rheology as rh

M = rh.Material()
MU = np.linspace(0.05, 0.62, 300)
MU = MU[np.abs(MU - M.mu_s) > 1e-3]      # away from the kink of c(mu)
P = np.linspace(0.1, 10.0, MU.size)


def central(f, x, h=1e-7):
    return (f(x + h) - f(x - h)) / (2 * h)


def test_local_fluidity_inverts_mu_of_I():
    # mu(I) = mu_s + dmu I / (I_0 + I) and g_loc = sqrt(P) I / mu: gdot = mu g = I sqrt(P)
    mu = MU[MU > M.mu_s]
    inertial = rh.inertial_number(mu, M)
    assert np.allclose(M.mu_s + M.dmu * inertial / (M.I_0 + inertial), mu, rtol=1e-13)
    assert np.allclose(rh.g_loc(mu, 4.0, M) * mu, inertial * 2.0, rtol=1e-13)
    assert np.all(rh.g_loc(MU[MU <= M.mu_s], 4.0, M) == 0.0)


def test_multiplied_through_form_equals_xi_form():
    # g = g_loc + xi^2 lap g  <=>  A^2 lap g = c (g - g_loc)  with  c = A^2 / xi^2
    xi = rh.cooperativity_length(MU, M)
    assert np.allclose(rh.relaxation_rate(MU, M), M.A**2 / xi**2, rtol=1e-12)
    assert np.allclose(rh.local_source(MU, P, M),
                       rh.relaxation_rate(MU, M) * rh.g_loc(MU, P, M), rtol=1e-12)


@pytest.mark.parametrize("law, deriv", [
    (lambda mu: rh.relaxation_rate(mu, M), lambda mu: rh.relaxation_rate_dmu(mu, M)),
    (lambda mu: rh.local_source(mu, P, M), lambda mu: rh.local_source_dmu(mu, P, M)),
])
def test_derivatives_match_finite_differences(law, deriv):
    fd = central(law, MU)
    assert np.allclose(deriv(MU), fd, rtol=1e-6, atol=1e-9)
