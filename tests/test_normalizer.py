"""Running statistics and the observation / reward normaliser, against direct NumPy computations."""

import numpy as np
import pytest

from proxrl.envs import Normalizer, RunningMeanStd, _mean_var


@pytest.mark.parametrize(
    "shape,dtype", [((8, 11), np.float64), ((8,), np.float64), ((64, 17), np.float32), ((3, 4), np.int64)]
)
def test_mean_var_has_the_bits_of_numpy_mean_and_var(shape, dtype):
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = (rng.standard_normal(shape) * 10 ** rng.uniform(-3, 3)).astype(dtype)
        mean, var, n = _mean_var(x.copy())
        assert n == shape[0]
        assert mean.dtype == np.mean(x, axis=0).dtype and var.dtype == np.var(x, axis=0).dtype
        assert mean.tobytes() == np.mean(x, axis=0).tobytes()
        assert var.tobytes() == np.var(x, axis=0).tobytes()


def test_running_mean_std_equals_the_statistics_of_all_batches_together():
    rng = np.random.default_rng(1)
    batches = [rng.normal(3.0, 2.0, size=(8, 5)) for _ in range(50)]
    rms = RunningMeanStd((5,))
    for b in batches:
        rms.update(b)
    allx = np.concatenate(batches)
    # the 1e-4 prior count (mean 0, var 1) is the only difference
    np.testing.assert_allclose(rms.mean, allx.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(rms.var, allx.var(axis=0), rtol=1e-5)
    assert rms.count == pytest.approx(400 + 1e-4)


def test_reward_scaling_divides_by_the_std_of_the_discounted_return_and_resets_at_done():
    norm = Normalizer(obs_dim=1, num_envs=2, gamma=0.5, clip_reward=100.0)
    r1 = norm.reward(np.array([1.0, 2.0]), np.array([False, True]))
    # R = 0.5 * 0 + r = [1, 2]; Chan's merge with the prior (count 1e-4, mean 0, var 1)
    c0, n, mean_b, var_b = 1e-4, 2, 1.5, 0.25
    tot = c0 + n
    var = (1.0 * c0 + var_b * n + mean_b**2 * c0 * n / tot) / tot
    np.testing.assert_allclose(r1, np.array([1.0, 2.0]) / np.sqrt(norm.ret_rms.var + 1e-8), rtol=1e-6)
    np.testing.assert_allclose(norm.ret_rms.var, var, rtol=1e-9)
    np.testing.assert_array_equal(norm.returns, [1.0, 0.0])  # env 1's episode ended
