import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from kspin.deep.d2_buffer import (
    D2Buffer,
    EpisodeTracker,
    RolloutEpisodes,
    pack_windows,
    unpack_windows,
)


def episode(t_len: int, rew: np.ndarray | None = None, start: float = 0.0):
    obs = (start + np.arange(t_len, dtype=np.float64))[:, None].repeat(2, 1)
    act = (start + np.arange(t_len, dtype=np.float64))[:, None]
    r = np.arange(t_len, dtype=np.float64) if rew is None else rew
    return obs, act, r


def test_windows_ranked_and_top_fraction_kept() -> None:
    buf = D2Buffer(1, capacity=100, k=3, obs_dim=2, act_dim=1, keep_fraction=0.8)
    rew = np.array([5.0, 0.0, 0.0, 0.0, 0.0, 1.0, 9.0])  # 5 windows of length 3
    obs, act, _ = episode(7)
    n = buf.add_episode(0, obs, act, rew)
    # window sums: [5, 0, 0, 1, 10] -> keep ceil(0.8 * 5) = 4, drop one of the zero windows
    assert n == 4 and buf.size[0] == 4
    starts = buf.obs[0, :4, 0, 0]
    assert sorted(starts.tolist()) == [0.0, 1.0, 3.0, 4.0]  # stable: later zero-sum dropped
    np.testing.assert_array_equal(buf.rew[0, 3], [0.0, 1.0, 9.0])


def test_windows_never_cross_episodes_and_short_episodes_give_none() -> None:
    buf = D2Buffer(2, capacity=50, k=4, obs_dim=2, act_dim=1, keep_fraction=1.0)
    buf.add_episode(1, *episode(6, start=0.0))
    buf.add_episode(1, *episode(5, start=100.0))
    assert buf.add_episode(1, *episode(3, start=200.0)) == 0  # T < K
    assert buf.size.tolist() == [0, 3 + 2]
    for w in range(5):
        o = buf.obs[1, w, :, 0]
        np.testing.assert_array_equal(np.diff(o), 1.0)  # consecutive steps of one episode
        assert (o < 100).all() or ((o >= 100) & (o < 200)).all()
        np.testing.assert_array_equal(buf.act[1, w, :, 0], o)


def test_capacity_evicts_oldest_first() -> None:
    buf = D2Buffer(1, capacity=5, k=2, obs_dim=2, act_dim=1, keep_fraction=1.0)
    buf.add_episode(0, *episode(4, start=0.0))  # 3 windows
    buf.add_episode(0, *episode(4, start=10.0))  # 3 more: the first one is evicted
    assert buf.size[0] == 5
    starts = sorted(buf.obs[0, :, 0, 0].tolist())
    assert starts == [1.0, 2.0, 10.0, 11.0, 12.0]


def test_episode_longer_than_capacity_keeps_best() -> None:
    buf = D2Buffer(1, capacity=3, k=1, obs_dim=2, act_dim=1, keep_fraction=1.0)
    rew = np.array([3.0, 1.0, 4.0, 1.0, 5.0])
    buf.add_episode(0, *episode(5, rew=rew))
    assert sorted(buf.rew[0, :, 0].tolist()) == [3.0, 4.0, 5.0]


def test_sampling_uses_each_seeds_generator_and_skips_empty() -> None:
    buf = D2Buffer(2, capacity=10, k=2, obs_dim=2, act_dim=1, keep_fraction=1.0)
    buf.add_episode(0, *episode(6))
    r0, r1 = np.random.default_rng(1), np.random.default_rng(2)
    idx = buf.sample_indices([r0, r1], 7)
    assert idx.shape == (2, 7) and (idx[0] < 5).all() and (idx[1] == 0).all()
    np.testing.assert_array_equal(idx[0], np.random.default_rng(1).integers(0, 5, 7))
    # seed 1's buffer was empty: its generator was not touched
    assert r1.bit_generator.state == np.random.default_rng(2).bit_generator.state
    obs, act, rew = buf.gather(idx)
    assert obs.shape == (2, 7, 2, 2) and act.shape == (2, 7, 2, 1) and rew.shape == (2, 7, 2)


def test_h_values() -> None:
    buf = D2Buffer(2, capacity=10, k=2, obs_dim=2, act_dim=1, keep_fraction=1.0)
    buf.add_episode(0, *episode(3, rew=np.array([1.0, 2.0, 4.0])))
    h = buf.h_values(0.5)
    assert h[0] == pytest.approx(-((1 + 0.5 * 2) + (2 + 0.5 * 4)) / 2)
    assert np.isnan(h[1])


@given(lengths=st.lists(st.integers(1, 40), min_size=1, max_size=6), k=st.integers(1, 8),
       cap=st.integers(1, 60), frac=st.floats(0.1, 1.0))
def test_d2_invariants(lengths: list[int], k: int, cap: int, frac: float) -> None:
    buf = D2Buffer(1, capacity=cap, k=k, obs_dim=2, act_dim=1, keep_fraction=frac)
    rng = np.random.default_rng(0)
    stored = 0
    for i, t_len in enumerate(lengths):
        obs, act, _ = episode(t_len, start=1000.0 * i)
        n = buf.add_episode(0, obs, act, rng.normal(size=t_len))
        n_win = max(0, t_len - k + 1)
        assert n == (0 if n_win == 0 else min(cap, max(1, int(np.ceil(frac * n_win - 1e-9)))))
        stored += n
    assert buf.size[0] == min(cap, stored)
    for w in range(buf.size[0]):
        o = buf.obs[0, w, :, 0]
        np.testing.assert_array_equal(np.diff(o), 1.0)  # one episode, consecutive steps
        assert int(o[0] // 1000) == int(o[-1] // 1000)


@given(lengths=st.lists(st.integers(1, 40), min_size=1, max_size=6), k=st.integers(1, 8),
       cap=st.integers(1, 60), frac=st.floats(0.1, 1.0))
def test_rewards_only_keeps_the_same_windows(lengths: list[int], k: int, cap: int,
                                             frac: float) -> None:
    """With the H-term off, D2 keeps the windows' rewards alone: the same windows (they are
    chosen by their rewards), so the same sizes and H values as a full buffer."""
    full = D2Buffer(2, capacity=cap, k=k, obs_dim=2, act_dim=1, keep_fraction=frac)
    lean = D2Buffer(2, capacity=cap, k=k, obs_dim=2, act_dim=1, keep_fraction=frac,
                    rewards_only=True)
    rng = np.random.default_rng(0)
    for i, t_len in enumerate(lengths):
        obs, act, _ = episode(t_len, start=1000.0 * i)
        rew = rng.normal(size=t_len)
        assert full.add_episode(i % 2, obs, act, rew) == lean.add_episode(i % 2, None, None, rew)
    for key in ("rew", "ptr", "size", "episodes"):
        np.testing.assert_array_equal(getattr(lean, key), getattr(full, key))
    np.testing.assert_array_equal(lean.h_values(0.8, minmax=True), full.h_values(0.8, minmax=True))
    assert lean.obs is None and lean.act is None
    assert set(lean.state_dict()) == {"rew", "ptr", "size", "episodes"}


def test_rewards_only_refuses_window_reads_before_drawing() -> None:
    buf = D2Buffer(1, capacity=10, k=2, obs_dim=2, act_dim=1, rewards_only=True)
    buf.add_episode(0, None, None, np.arange(5.0))
    rng = np.random.default_rng(3)
    before = rng.bit_generator.state
    with pytest.raises(ValueError, match="rewards_only"):
        buf.h_batch([rng], 1, 4, 0.8, False, lambda x: x.astype(np.float32),
                    torch.device("cpu"))
    assert rng.bit_generator.state == before  # nothing drawn
    with pytest.raises(ValueError, match="rewards_only"):
        buf.gather(np.zeros((1, 3), dtype=np.int64))


def test_rewards_only_state_round_trips_and_takes_a_full_state() -> None:
    """A rewards-only buffer loads its own state and a full buffer's (checkpoints written
    before lam = 0 runs kept rewards only); a full buffer refuses a rewards-only state."""
    full = D2Buffer(1, capacity=10, k=2, obs_dim=2, act_dim=1)
    full.add_episode(0, *episode(6))
    lean = D2Buffer(1, capacity=10, k=2, obs_dim=2, act_dim=1, rewards_only=True)
    lean.load_state_dict(full.state_dict())
    np.testing.assert_array_equal(lean.rew, full.rew)
    again = D2Buffer(1, capacity=10, k=2, obs_dim=2, act_dim=1, rewards_only=True)
    again.load_state_dict(lean.state_dict())
    np.testing.assert_array_equal(again.rew, full.rew)
    assert again.size.tolist() == full.size.tolist()
    with pytest.raises(ValueError, match=r"D2Buffer.load_state_dict.*rewards_only=False"):
        D2Buffer(1, capacity=10, k=2, obs_dim=2, act_dim=1).load_state_dict(lean.state_dict())


def test_episode_tracker_rewards_only() -> None:
    """The tracker of a rewards-only D2 records rewards alone, hands D2 the same windows'
    rewards, and refuses a D2 of the other kind."""
    obs = np.arange(12.0).reshape(2, 1, 3, 2)[:, :, 0]  # [S=2, E=1, d=2]
    act = np.ones((2, 1, 1))
    trackers = {ro: EpisodeTracker(2, 1, 5, 2, 1, rewards_only=ro) for ro in (False, True)}
    buffers = {ro: D2Buffer(2, 10, 2, 2, 1, rewards_only=ro) for ro in (False, True)}
    for t in range(4):
        pos = np.full((2, 1), t)
        for tr in trackers.values():
            tr.record(pos, obs, act, np.array([[t], [2.0 * t]]))
    for ro, tr in trackers.items():
        tr.finish([(0, 0), (1, 0)], np.full((2, 1), 3), buffers[ro], [[], []], [[], []])
    np.testing.assert_array_equal(buffers[True].rew, buffers[False].rew)
    assert trackers[True].obs is None and set(trackers[True].state_dict()) == {"rew", "ret"}
    lean = EpisodeTracker(2, 1, 5, 2, 1, rewards_only=True)
    lean.load_state_dict(trackers[False].state_dict())  # a full tracker's state
    np.testing.assert_array_equal(lean.rew, trackers[False].rew)
    with pytest.raises(ValueError, match="EpisodeTracker.load_state_dict"):
        EpisodeTracker(2, 1, 5, 2, 1).load_state_dict(lean.state_dict())
    with pytest.raises(ValueError, match="rewards_only"):
        trackers[True].finish([(0, 0)], np.full((2, 1), 0), buffers[False], [[], []], [[], []])


@given(n_win=st.integers(0, 12), k=st.integers(1, 5), d=st.integers(1, 3),
       shifts=st.lists(st.booleans(), min_size=12, max_size=12), seed=st.integers(0, 2**16))
def test_pack_windows_round_trips_bit_for_bit(n_win: int, k: int, d: int, shifts: list[bool],
                                              seed: int) -> None:
    """Windows built as chains (window c the one before shifted by a step where shifts[c])
    with -0.0, NaN and inf among the values: unpacking gives the same bits back, and each
    shifted window costs one step."""
    rng = np.random.default_rng(seed)
    special = np.array([0.0, -0.0, np.nan, np.inf, 1.0], dtype=np.float32)
    win = np.empty((n_win, k, d), dtype=np.float32)
    for c in range(n_win):
        new = special[rng.integers(0, len(special), size=(k, d))]
        if c > 0 and shifts[c]:
            new[:-1] = win[c - 1, 1:]
        win[c] = new
    steps, start = pack_windows(win)
    back = unpack_windows(steps, start, k)
    assert back.dtype == win.dtype and back.shape == win.shape
    np.testing.assert_array_equal(back.view(np.uint32), win.view(np.uint32))
    assert steps.shape[0] == k * start.sum() + (~start).sum()
    if n_win:
        assert start[0] and steps.shape[0] <= k + sum(1 if s else k for s in shifts[1:n_win])


def test_unpack_windows_refuses_steps_that_do_not_fit() -> None:
    steps, start = pack_windows(np.arange(12.0).reshape(3, 2, 2))
    with pytest.raises(ValueError, match="unpack_windows.*accepted"):
        unpack_windows(steps[:-1], start, 2)
    with pytest.raises(ValueError, match="unpack_windows.*first window"):
        unpack_windows(steps, ~start, 2)
    with pytest.raises(ValueError, match=r"pack_windows.*\[C, K, d\]"):
        pack_windows(np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"pack_windows.*complex128.*1, 2, 4 or 8 bytes"):
        pack_windows(np.zeros((3, 2, 2), dtype=np.complex128))


@pytest.mark.parametrize("dtype", [np.bool_, np.int8, np.float16, np.int32, np.float64])
def test_pack_windows_takes_every_item_size(dtype: type) -> None:
    win = np.lib.stride_tricks.sliding_window_view(np.arange(14) % 3, 4)[:, :, None]
    win = np.ascontiguousarray(win).astype(dtype)  # [11, 4, 1], one chain
    steps, start = pack_windows(win)
    assert steps.dtype == dtype and start.tolist() == [True] + [False] * 10
    np.testing.assert_array_equal(unpack_windows(steps, start, 4), win)


@given(lengths=st.lists(st.integers(1, 40), min_size=1, max_size=6), k=st.integers(1, 8),
       cap=st.integers(1, 60), frac=st.floats(0.1, 1.0))
def test_state_packs_each_step_once_and_restores_the_windows(lengths: list[int], k: int,
                                                             cap: int, frac: float) -> None:
    """A checkpoint holds D2's windows as their distinct steps (never more than the windows'
    own K steps each) and restores the same buffer; a buffer restored from it goes on
    exactly as the original."""
    bufs = [D2Buffer(2, capacity=cap, k=k, obs_dim=2, act_dim=1, keep_fraction=frac)
            for _ in range(2)]
    rng = np.random.default_rng(0)
    for i, t_len in enumerate(lengths):
        obs, act, _ = episode(t_len, start=1000.0 * i)
        bufs[0].add_episode(i % 2, obs, act, rng.normal(size=t_len))
    state = bufs[0].state_dict()
    assert "obs" not in state and "act" not in state
    assert state["window_steps"].shape[0] <= 2 * cap * k
    bufs[1].load_state_dict(state)
    for key in ("obs", "act", "rew", "ptr", "size", "episodes"):
        np.testing.assert_array_equal(getattr(bufs[1], key), getattr(bufs[0], key))
    more = episode(k + 3, start=9000.0)
    for b in bufs:
        b.add_episode(0, *more)
    np.testing.assert_array_equal(bufs[1].obs, bufs[0].obs)


def test_one_episodes_windows_pack_to_its_steps() -> None:
    """All T - K + 1 windows of one T-step episode (keep_fraction 1) are T steps packed, not
    (T - K + 1) K; the empty rest of the ring, zeros, is one chain of its own."""
    buf = D2Buffer(1, capacity=100, k=16, obs_dim=3, act_dim=2, keep_fraction=1.0)
    obs, act, rew = episode(200)
    buf.add_episode(0, np.repeat(obs[:, :1], 3, 1), np.repeat(act, 2, 1), rew)
    state = buf.state_dict()
    assert buf.size[0] == 100 and state["window_steps"].shape == (115, 5)  # windows 0..99
    assert state["window_chain_start"].sum() == 1


def test_unpacked_states_of_older_checkpoints_load() -> None:
    """A state with the windows as arrays (``obs``, ``act``; checkpoints before the packed
    form) loads into a full buffer; packed windows of another width are refused by name."""
    buf = D2Buffer(2, capacity=10, k=3, obs_dim=2, act_dim=1)
    buf.add_episode(1, *episode(8))
    old = {key: getattr(buf, key).copy() for key in ("rew", "ptr", "size", "episodes",
                                                     "obs", "act")}
    again = D2Buffer(2, capacity=10, k=3, obs_dim=2, act_dim=1)
    again.load_state_dict(old)
    np.testing.assert_array_equal(again.obs, buf.obs)
    np.testing.assert_array_equal(again.act, buf.act)
    with pytest.raises(ValueError, match=r"D2Buffer.load_state_dict.*obs_dim \+ act_dim = 4"):
        D2Buffer(2, capacity=10, k=3, obs_dim=3, act_dim=1).load_state_dict(buf.state_dict())


# ------------------------------------------------------------ RolloutEpisodes (SB3 / CleanRL)
def _episode_stream(lengths: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """One env's steps: obs = (episode id, t), the start flag of each step."""
    ids = np.concatenate([np.full(n, i) for i, n in enumerate(lengths)])
    ts = np.concatenate([np.arange(n) for n in lengths])
    return np.stack([ids, ts], -1).astype(np.float32), ts == 0


@given(lengths=st.lists(st.lists(st.integers(1, 12), min_size=1, max_size=6), min_size=1,
                        max_size=3),
       t_roll=st.integers(1, 9), k=st.integers(1, 4))
def test_rollout_episodes_equal_whole_episodes_whatever_the_rollout_cuts(lengths, t_roll, k):
    """Cut into rollouts of any length, the envs' streams give D2 exactly the windows of their
    whole episodes (added whole, in the order they end), and no window crosses an episode."""
    n_envs = len(lengths)
    streams = [_episode_stream([*ls, 1]) for ls in lengths]  # a last start after them
    total = min(len(s[0]) for s in streams) - 1
    n_roll = total // t_roll
    if n_roll == 0:
        return
    obs = np.stack([s[0][:n_roll * t_roll + 1] for s in streams], 1)  # [T+1, E, 2]
    starts = np.stack([s[1][:n_roll * t_roll + 1] for s in streams], 1)
    rew = obs[..., 1].astype(np.float64) + 100 * obs[..., 0]
    got = D2Buffer(1, 500, k, 2, 1, keep_fraction=1.0)
    eps = RolloutEpisodes(n_envs)
    for r in range(n_roll):
        sl = slice(r * t_roll, (r + 1) * t_roll)
        eps.add(got, 0, obs[sl], obs[sl, :, :1], rew[sl], starts[sl], starts[(r + 1) * t_roll])
    want = D2Buffer(1, 500, k, 2, 1, keep_fraction=1.0)
    ended = []  # (last step, env, episode) of every episode ending before the cut
    for e, ls in enumerate(lengths):
        end = np.cumsum(ls) - 1
        for i, t in enumerate(end):
            if t < n_roll * t_roll:
                ended.append((t, e, i))
    for _t, e, i in sorted(ended):
        m = obs[:, e, 0] == i
        want.add_episode(0, obs[m, e], obs[m, e, :1], rew[m, e])
    np.testing.assert_array_equal(got.size, want.size)
    np.testing.assert_array_equal(got.obs, want.obs)
    np.testing.assert_array_equal(got.rew, want.rew)
    w = got.obs[0, :got.size[0]]
    assert (w[:, :, 0] == w[:, :1, 0]).all()  # one episode id per window
    np.testing.assert_array_equal(np.diff(w[:, :, 1], axis=1), 1.0)  # consecutive steps


def test_rollout_episodes_drop_what_they_did_not_see_whole() -> None:
    """An episode whose start was not seen (after cut(), or the first rollout flagging no
    start) and one cut short by a reset (a flagged start with an episode pending) never
    reach D2; the next whole episode does."""
    d2 = D2Buffer(1, 100, 2, 1, 1, keep_fraction=1.0, rewards_only=True)
    eps = RolloutEpisodes(1)
    f, t = False, True
    # no start seen: steps 0-2 skipped, the episode 3-5 stored when step 6 starts the next
    eps.add(d2, 0, None, None, np.zeros((6, 1)), [[f], [f], [f], [t], [f], [f]], [t])
    assert d2.episodes[0] == 1 and d2.size[0] == 2
    eps.add(d2, 0, None, None, np.ones((3, 1)), [[t], [f], [f]], [f])  # running on
    eps.add(d2, 0, None, None, np.ones((2, 1)), [[t], [f]], [f])  # a reset: the 3 steps dropped
    assert d2.episodes[0] == 1
    eps.cut()
    eps.add(d2, 0, None, None, 2 * np.ones((2, 1)), [[f], [f]], [t])  # its start not seen
    assert d2.episodes[0] == 1
    eps.add(d2, 0, None, None, 3 * np.ones((4, 1)), [[t], [f], [f], [f]], [t])
    assert d2.episodes[0] == 2 and d2.size[0] == 5
    np.testing.assert_array_equal(d2.rew[0, 2:5], 3.0)


def test_rollout_episodes_refuse_mismatched_arrays() -> None:
    d2 = D2Buffer(1, 10, 2, 1, 1)
    eps = RolloutEpisodes(2)
    with pytest.raises(ValueError, match=r"rew: got shape \(3, 1\), accepted: \[T, 2\]"):
        eps.add(d2, 0, np.zeros((3, 1, 1)), np.zeros((3, 1, 1)), np.zeros((3, 1)),
                np.zeros((3, 1), bool), np.zeros(1, bool))
    with pytest.raises(ValueError, match="obs, act: got None"):
        eps.add(d2, 0, None, None, np.zeros((3, 2)), np.zeros((3, 2), bool), np.zeros(2, bool))
    with pytest.raises(ValueError, match="num_envs: got 0"):
        RolloutEpisodes(0)
