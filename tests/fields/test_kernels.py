"""The compiled certificates against their numpy originals, row for row."""

import numpy as np
import pytest

from drake_vrb.fields.certificates import accel_certificate, certificate_value
from drake_vrb.fields.safety import SafetyParams, safety_constants
from drake_vrb.math import compiled
from drake_vrb.quadrotor.params import QuadrotorParams


@pytest.fixture(scope="module")
def constants():
    return safety_constants(SafetyParams(), QuadrotorParams(), 0.6, 1.0 / 64.0)


def _jets(rng, count, scale):
    return rng.normal(size=(count, 5, 3)) * scale


def test_certificate_kernel_matches_numpy(constants):
    rng = np.random.default_rng(3)
    z = rng.normal(size=(4000, 4)) * np.array([2.0, 6.0, 30.0, 150.0])
    z[:50] = 0.0                                               # at rest
    z[50:100, 1:] = 0.0                                        # cruising
    bound = constants.brake.dip_bound(z)
    pos = rng.uniform(-0.2, 1.0, 4000) * bound              # mostly where only the exact dip decides
    with compiled.use_kernels(False):
        reference = certificate_value(pos.copy(), z, constants)
    with compiled.use_kernels(True):
        fast = certificate_value(pos.copy(), z, constants)
    # the exact branch must have been exercised, on both signs
    exact = (pos >= 0) & (pos < bound)
    assert (exact & (reference < 0)).sum() > 100 and (exact & (reference >= 0)).sum() > 100
    np.testing.assert_allclose(fast, reference, rtol=0, atol=1e-12)
    assert np.array_equal(fast >= 0, reference >= 0)


def test_accel_kernel_matches_numpy(constants):
    rng = np.random.default_rng(4)
    x = _jets(rng, 3000, np.array([1.0, 2.0, 4.0, 30.0, 200.0])[None, :, None])
    x[:100, 1:] *= 0.01                                         # well inside the box
    with compiled.use_kernels(False):
        reference = accel_certificate(x, constants)
    with compiled.use_kernels(True):
        fast = accel_certificate(x, constants)
    assert (reference < 0).sum() > 100 and (reference >= 0).sum() > 100
    np.testing.assert_allclose(fast, reference, rtol=0, atol=1e-12)
