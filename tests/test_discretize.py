"""flexctrl.models.discretize.zoh against the matrix exponential of the augmented matrix (scipy)."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg

from flexctrl.errors import ParameterError
from flexctrl.models.discretize import ZOH_CACHE_SIZE, _CACHE, clear_zoh_cache, zoh


def _system(seed=0, n=5, m=2, p=3):
    rng = np.random.default_rng(seed)
    return control.ss(rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=(p, n)),
                      np.zeros((p, m)), states=[f"s{i}" for i in range(n)], inputs=["a", "b"],
                      outputs=["y0", "y1", "y2"])


def test_zoh_is_the_exponential_of_the_augmented_matrix_and_keeps_names():
    sys_c = _system()
    dt = 0.013
    E = scipy.linalg.expm(np.block([[sys_c.A, sys_c.B], [np.zeros((2, 7))]]) * dt)
    for _ in range(2):  # the second call is served from the cache
        d = zoh(sys_c, dt)
        np.testing.assert_allclose(d.A, E[:5, :5], rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(d.B, E[:5, 5:], rtol=1e-12, atol=1e-13)
        np.testing.assert_array_equal(d.C, sys_c.C)
        assert d.dt == dt
        assert list(d.state_labels) == list(sys_c.state_labels) and list(d.output_labels) == ["y0", "y1", "y2"]


def test_cached_results_are_independent_and_the_cache_is_bounded_and_clearable():
    clear_zoh_cache()
    sys_c = _system(1)
    first = zoh(sys_c, 0.01)
    first.A[0, 0] = 1e9  # a caller mutating its result must not reach the next caller
    assert zoh(sys_c, 0.01).A[0, 0] != 1e9
    for k in range(ZOH_CACHE_SIZE + 5):
        zoh(_system(2), 0.001 * (k + 1))
    assert len(_CACHE) == ZOH_CACHE_SIZE
    clear_zoh_cache()
    assert len(_CACHE) == 0


@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan"), float("inf"), True, "0.1"])
def test_bad_period_is_refused(dt):
    with pytest.raises(ParameterError, match="dt"):
        zoh(_system(), dt)


def test_sampled_system_is_refused():
    with pytest.raises(ParameterError, match="continuous-time"):
        zoh(zoh(_system(), 0.01), 0.01)
