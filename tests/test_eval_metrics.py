"""R-precision, multimodal distance, diversity and FID, checked on cases with known answers."""
import numpy as np
import pytest
from scipy import linalg

from humous_lite.metrics import diversity, frechet_distance, multimodal_distance, r_precision


def test_r_precision_perfect_and_chance():
    rng = np.random.default_rng(0)
    m = rng.normal(size=(320, 16))
    assert np.allclose(r_precision(m, m), 1.0)                       # every caption sits on its motion
    noise = r_precision(rng.normal(size=(3200, 16)), rng.normal(size=(3200, 16)))
    np.testing.assert_allclose(noise, np.array([1, 2, 3]) / 32, atol=0.012)  # unrelated pairs: chance, k / 32
    with pytest.raises(ValueError, match="at least batch_size"):
        r_precision(m[:10], m[:10])
    with pytest.raises(ValueError, match="one shape"):
        r_precision(m, m[:, :8])


def test_r_precision_counts_ranks():
    # in one batch of 4: caption i is nearest to motion (i + 1) % 4 and second nearest to its own
    t = np.eye(4)
    m = np.roll(np.eye(4), 1, axis=0) * 1.0 + np.eye(4) * 0.9
    r = r_precision(t, m, batch_size=4, top_k=3)
    np.testing.assert_allclose(r, [0.0, 1.0, 1.0])


def test_frechet_distance_matches_the_gaussian_formula():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(20000, 4)) * np.array([1.0, 2.0, 0.5, 1.0])
    b = rng.normal(size=(20000, 4)) * np.array([1.5, 1.0, 0.5, 2.0]) + np.array([1.0, 0.0, -1.0, 0.0])
    s1, s2 = np.array([1.0, 4.0, 0.25, 1.0]), np.array([2.25, 1.0, 0.25, 4.0])
    want = 1.0 + 1.0 + np.sum(s1 + s2 - 2 * np.sqrt(s1 * s2))          # diagonal covariances, closed form
    assert frechet_distance(a, b) == pytest.approx(want, rel=0.03)
    assert abs(frechet_distance(a, a)) < 1e-6
    # and the same quantity as scipy's sqrtm on the sample covariances
    c1, c2 = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    direct = np.sum((a.mean(0) - b.mean(0)) ** 2) + np.trace(c1 + c2 - 2 * np.real(linalg.sqrtm(c1 @ c2)))
    assert frechet_distance(a, b) == pytest.approx(direct, rel=1e-9)


def test_diversity_and_multimodal_distance():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(5000, 8))
    # E||x - y|| for x, y ~ N(0, I_8) is 2 * Gamma(4.5) / Gamma(4) ~ 3.88
    assert diversity(x, pairs=5000) == pytest.approx(3.88, rel=0.03)
    assert diversity(np.zeros((10, 8))) == 0.0
    assert multimodal_distance(x, x + np.array([3.0, 4.0] + [0.0] * 6)) == pytest.approx(5.0)
