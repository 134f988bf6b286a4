"""Control metrics (OmniControl's definitions) on cases with known answers."""
import numpy as np
import pytest

from humous_lite.metrics import control_errors


def test_control_errors_perfect_shifted_and_thresholds():
    rng = np.random.default_rng(0)
    j = rng.normal(size=(3, 20, 22, 3))
    mask = np.zeros((3, 20, 22), bool)
    mask[:, [2, 7], 0] = True
    mask[1, 5, 20] = True
    hint = j * mask[..., None]
    perfect = control_errors(j, hint, mask)
    assert all(perfect[k] == 0 for k in ("avg_err", "traj_err_20cm", "loc_err_20cm", "traj_err_50cm", "loc_err_50cm"))
    d = 0.3
    shifted = j + np.array([d, 0, 0])
    e = control_errors(shifted, hint, mask)
    assert e["avg_err"] == pytest.approx(d)
    assert e["traj_err_20cm"] == 1 and e["loc_err_20cm"] == 1 and e["traj_err_50cm"] == 0 and e["loc_err_50cm"] == 0
    one = j.copy()
    one[1, 5, 20, 1] += 0.6  # one entry of three in sample 1 is off by 60 cm
    e = control_errors(one, hint, mask)
    np.testing.assert_allclose(e["per_sample"]["loc_err_50cm"], [0, 1 / 3, 0])
    np.testing.assert_allclose(e["per_sample"]["traj_err_50cm"], [0, 1, 0])
    assert e["avg_err"] == pytest.approx(0.2 / 3)
    mask[2] = False
    with pytest.raises(ValueError, match=r"samples \[2\] have no constrained entry"):
        control_errors(j, hint, mask)
