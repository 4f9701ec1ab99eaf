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
