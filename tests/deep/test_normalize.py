import numpy as np

from kspin.deep.normalize import ObsNormalizer, RewardNormalizer, RunningMeanStd


def test_running_mean_std_matches_numpy_per_seed() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 50, 4)) * np.array([1.0, 2.0, 3.0])[:, None, None]
    rms = RunningMeanStd(3, (4,), epsilon=1e-12)
    for chunk in np.split(x, 5, axis=1):
        rms.update(chunk)
    np.testing.assert_allclose(rms.mean, x.mean(axis=1), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(rms.var, x.var(axis=1), rtol=1e-8)


def test_obs_normalizer_clips_and_is_per_seed() -> None:
    n = ObsNormalizer(2, 1, clip=2.0)
    n.update(np.array([[[0.0], [2.0]], [[10.0], [10.0]]]))
    z = n.normalize(np.array([[[100.0]], [[10.0]]]))
    assert z.dtype == np.float32 and z[0, 0, 0] == 2.0 and abs(z[1, 0, 0]) < 0.05


def test_reward_normalizer_divides_by_return_std() -> None:
    rn = RewardNormalizer(1, 1, gamma=0.0, clip=100.0)  # gamma 0: return == reward
    rewards = [1.0, 3.0, 1.0, 3.0]
    out = [float(rn(np.array([[r]]), np.array([[False]]))[0, 0]) for r in rewards]
    assert abs(out[-1] - 3.0 / np.sqrt(rn.rms.var[0] + 1e-8)) < 1e-12


def _prior_var(g: np.ndarray, eps: float = 1e-4) -> float:
    """Variance of the values ``g`` merged with RunningMeanStd's prior (mean 0, var 1,
    count eps), by the parallel-variance formula."""
    n, m, v = g.size, g.mean(), g.var()
    tot = eps + n
    return (eps * 1.0 + n * v + m**2 * eps * n / tot) / tot


def test_reward_normalizer_known_answer_discounted_return_reset_at_episode_ends() -> None:
    """Per seed, the divisor is the std of every discounted return G_t = gamma G_{t-1} + r_t
    seen so far (G reset to 0 after an episode end), over all envs of that seed."""
    rng = np.random.default_rng(3)
    n_s, n_e, t_len, gamma = 2, 3, 40, 0.9
    rewards = rng.normal(1.0, 2.0, size=(t_len, n_s, n_e)) * np.array([1.0, 5.0])[None, :, None]
    ends = rng.random((t_len, n_s, n_e)) < 0.15
    rn = RewardNormalizer(n_s, n_e, gamma=gamma, clip=1e9)
    g = np.zeros((n_s, n_e))
    seen: list[list[np.ndarray]] = [[] for _ in range(n_s)]
    for t in range(t_len):
        out = rn(rewards[t], ends[t])
        g = gamma * g + rewards[t]
        for s in range(n_s):
            seen[s].append(g[s].copy())
            want = rewards[t, s] / np.sqrt(_prior_var(np.concatenate(seen[s])) + 1e-8)
            np.testing.assert_allclose(out[s], want, rtol=1e-9)
        g = np.where(ends[t], 0.0, g)
    clipped = RewardNormalizer(1, 1, gamma=gamma, clip=0.5)
    assert float(clipped(np.array([[100.0]]), np.array([[False]]))[0, 0]) == 0.5
