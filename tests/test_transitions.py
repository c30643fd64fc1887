"""Tests of cvxlspi.transitions (Transitions batches and collect)."""

import gymnasium as gym
import numpy as np
import pytest

import cvxlspi
from cvxlspi.envs import CartPoleBalance, InvertedPendulum, LQREnv
from cvxlspi.lqr import LQR
from cvxlspi.transitions import FORMAT_VERSION, Transitions, collect


def make(n=5, ds=2, discrete=True, seed=0, **over):
    rng = np.random.default_rng(seed)
    kw = dict(
        states=rng.standard_normal((n, ds)),
        actions=rng.integers(0, 2, n) if discrete else rng.standard_normal((n, 1)),
        rewards=rng.standard_normal(n),
        next_states=rng.standard_normal((n, ds)),
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )
    kw.update(over)
    return Transitions(**kw)


# --------------------------------------------------------------- Transitions
def test_construction_and_conversion():
    t = make()
    assert len(t) == 5 and t.n_states_dim == 2 and t.discrete and t.action_dim == 1
    assert t.actions.dtype == np.int64 and t.states.dtype == np.float64
    assert t.terminated.dtype == bool and t.next_states2 is None
    c = make(discrete=False)
    assert not c.discrete and c.actions.shape == (5, 1) and c.actions.dtype == np.float64
    # 1-D states / float actions are promoted to (n, 1); int flags 0/1 accepted
    t1 = Transitions(np.arange(3.0), np.zeros(3), np.zeros(3), np.ones(3), [0, 0, 1], [0, 1, 0])
    assert t1.states.shape == (3, 1) and t1.actions.shape == (3, 1)
    assert t1.terminated.tolist() == [False, False, True]
    assert cvxlspi.Transitions is Transitions and cvxlspi.collect is collect


def test_immutable():
    t = make()
    with pytest.raises(ValueError):
        t.states[0, 0] = 1.0
    with pytest.raises(AttributeError):
        t.states = np.zeros((5, 2))
    src = np.zeros((2, 1))
    t = Transitions(src, np.zeros(2, int), np.zeros(2), src, np.zeros(2, bool), np.zeros(2, bool))
    src[0, 0] = 5.0
    assert t.states[0, 0] == 0.0  # copied


def test_validation_messages():
    with pytest.raises(ValueError, match="states must hold at least one transition, got an empty batch"):
        Transitions(np.zeros((0, 2)), np.zeros(0, int), np.zeros(0), np.zeros((0, 2)), [], [])
    with pytest.raises(ValueError, match="states must be finite, got a non-finite value in row 1"):
        make(states=np.array([[0.0, 0], [np.nan, 0], [0, 0], [0, 0], [0, 0]]))
    with pytest.raises(ValueError, match="rewards must be finite"):
        make(rewards=np.array([0, 0, np.inf, 0, 0]))
    with pytest.raises(ValueError, match=r"next_states must have shape \(5, 2\), got shape \(5, 3\)"):
        make(next_states=np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"next_states must have 5 rows \(len\(states\)\), got shape \(4, 2\)"):
        make(next_states=np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"discrete actions must have shape \(5,\), got shape \(4,\)"):
        make(actions=np.zeros(4, int))
    with pytest.raises(ValueError, match="discrete actions must be >= 0, got minimum -1"):
        make(actions=np.array([0, 1, -1, 0, 0]))
    with pytest.raises(ValueError, match=r"rewards must have shape \(5,\), got shape \(5, 2\)"):
        make(rewards=np.zeros((5, 2)))
    with pytest.raises(TypeError, match="terminated must be a boolean array, got dtype float64"):
        make(terminated=np.zeros(5))
    with pytest.raises(ValueError, match=r"truncated must have shape \(5,\), got shape \(3,\)"):
        make(truncated=np.zeros(3, bool))
    with pytest.raises(TypeError, match="states must be a real-valued array, got dtype <U1"):
        make(states=np.array([["a", "b"]] * 5))
    with pytest.raises(ValueError, match=r"next_states2 must have shape \(5, 2\)"):
        make(next_states2=np.zeros((5, 1)))


def test_getitem_len_and_episodes():
    term = np.array([0, 0, 1, 0, 0], bool)
    trunc = np.array([0, 0, 0, 0, 1], bool)
    t = make(terminated=term, truncated=trunc)
    assert t.n_episodes == 2
    assert make().n_episodes == 1
    sub = t[1:3]
    assert len(sub) == 2 and sub.terminated.tolist() == [False, True]
    np.testing.assert_array_equal(t[t.terminated].states, t.states[2:3])
    assert len(t[-1]) == 1 and len(t[0]) == 1


def test_concatenate_both_forms():
    a, b = make(seed=1), make(n=3, seed=2)
    c1 = Transitions.concatenate([a, b])
    c2 = a.concatenate(b)
    c3 = a.concatenate([b, a])
    assert len(c1) == 8 and len(c3) == 13
    for f in ("states", "actions", "rewards", "next_states", "terminated", "truncated"):
        np.testing.assert_array_equal(getattr(c1, f), np.concatenate([getattr(a, f), getattr(b, f)]))
        np.testing.assert_array_equal(getattr(c1, f), getattr(c2, f))
    with pytest.raises(ValueError, match="item 1 has state_dim 3, item 0 has 2"):
        Transitions.concatenate([a, make(ds=3)])
    with pytest.raises(ValueError, match="item 1 has actions"):
        a.concatenate(make(discrete=False))
    with pytest.raises(ValueError, match="differ in having next_states2"):
        a.concatenate(make(next_states2=np.zeros((5, 2))))
    d = make(next_states2=np.zeros((5, 2)), rewards2=np.ones(5), terminated2=np.ones(5, bool))
    cd = d.concatenate(d)
    np.testing.assert_array_equal(cd.rewards2, np.ones(10))
    assert cd.terminated2.all() and len(cd[2:4].rewards2) == 2
    with pytest.raises(ValueError, match="differ in having rewards2"):
        d.concatenate(make(next_states2=np.zeros((5, 2))))
    with pytest.raises(ValueError, match="at least one"):
        Transitions.concatenate([])
    with pytest.raises(TypeError, match="item 1 must be a Transitions, got int"):
        Transitions.concatenate([a, 3])


@pytest.mark.parametrize("double", [False, True])
def test_save_load_roundtrip(tmp_path, double):
    second = dict(next_states2=np.ones((5, 2)), rewards2=np.arange(5.0), terminated2=np.array([1, 0, 0, 0, 1], bool))
    t = make(discrete=False, **(second if double else {}), terminated=np.array([0, 1, 0, 0, 0], bool))
    path = t.save(tmp_path / "batch")
    assert path.endswith("batch.npz")
    u = Transitions.load(path)
    for f in ("states", "actions", "rewards", "next_states", "terminated", "truncated", "next_states2",
              "rewards2", "terminated2"):
        x, y = getattr(t, f), getattr(u, f)
        if x is None:
            assert y is None
        else:
            np.testing.assert_array_equal(x, y)
            assert x.dtype == y.dtype
    with np.load(path, allow_pickle=False) as data:
        assert int(data["format_version"]) == FORMAT_VERSION


def test_load_rejects_bad_files(tmp_path):
    t = make()
    fields = {f: getattr(t, f) for f in ("states", "actions", "rewards", "next_states", "terminated", "truncated")}
    np.savez(tmp_path / "v99.npz", format_version=99, **fields)
    with pytest.raises(ValueError, match="unsupported Transitions format_version 99, expected 1"):
        Transitions.load(tmp_path / "v99.npz")
    np.savez(tmp_path / "nov.npz", **fields)
    with pytest.raises(ValueError, match="no format_version entry"):
        Transitions.load(tmp_path / "nov.npz")
    np.savez(tmp_path / "miss.npz", format_version=1, states=t.states)
    with pytest.raises(ValueError, match=r"lacks the field\(s\) \['actions'"):
        Transitions.load(tmp_path / "miss.npz")
    # object arrays would need pickle: refused
    np.savez(tmp_path / "obj.npz", format_version=1, **{**fields, "states": np.array([object()] * 5)})
    with pytest.raises(ValueError, match="allow_pickle"):
        Transitions.load(tmp_path / "obj.npz")


def test_summary():
    t = make(terminated=np.array([0, 0, 1, 0, 0], bool))
    s = t.summary()
    assert "Transitions(n=5, state_dim=2, actions=discrete)" in s
    assert "2 episodes" not in s and "episodes: 2 (1 terminated, 0 truncated, 1 unfinished)" in s
    assert "reward: mean" in s and "actions: 0:" in s


# ------------------------------------------------------------------ collect
def test_collect_thesis_lqr_trajectory():
    env = LQREnv()
    t = collect(env, n_steps=2000, seed=0)
    assert len(t) == 2000 and t.n_episodes == 1
    assert not t.terminated.any() and not t.truncated.any()
    # one unbroken trajectory: s'_i = s_{i+1}
    np.testing.assert_array_equal(t.next_states[:-1], t.states[1:])
    # actions ~ N(0, 1) (thesis Sec. 6.1), rewards -(s^2 + a^2)
    a = t.actions[:, 0]
    assert abs(a.mean()) < 4 / np.sqrt(2000) and a.var() == pytest.approx(1.0, abs=0.15)
    np.testing.assert_allclose(t.rewards, -(t.states[:, 0] ** 2 + a**2), rtol=1e-12)
    # noise: s' - 0.9 s - a has variance 0.01
    w = t.next_states[:, 0] - 0.9 * t.states[:, 0] - a
    assert w.var() == pytest.approx(0.01, rel=0.1)


def test_collect_seeded():
    t1 = collect(LQREnv(), n_steps=300, seed=42)
    t2 = collect(LQREnv(), n_steps=300, seed=42)
    t3 = collect(LQREnv(), n_steps=300, seed=43)
    for f in ("states", "actions", "rewards", "next_states"):
        np.testing.assert_array_equal(getattr(t1, f), getattr(t2, f))
    assert not np.array_equal(t1.states, t3.states)
    c1 = collect("cvxlspi/CartPoleBalance-v0", n_episodes=20, seed=7)
    c2 = collect(CartPoleBalance(), n_episodes=20, seed=7)
    np.testing.assert_array_equal(c1.states, c2.states)
    np.testing.assert_array_equal(c1.actions, c2.actions)


def test_collect_episode_boundaries_and_flags():
    t = collect(LQREnv(max_episode_steps=10), n_episodes=3, seed=0)
    assert len(t) == 30 and t.n_episodes == 3
    assert np.flatnonzero(t.truncated).tolist() == [9, 19, 29] and not t.terminated.any()
    # within episodes s'_i = s_{i+1}; across a reset not
    inside = np.setdiff1d(np.arange(29), [9, 19])
    np.testing.assert_array_equal(t.next_states[inside], t.states[inside + 1])
    assert not np.array_equal(t.next_states[9], t.states[10])
    c = collect(CartPoleBalance(max_episode_steps=15), n_steps=400, seed=3)
    ends = c.terminated | c.truncated
    lengths = np.diff(np.r_[-1, np.flatnonzero(ends)])
    assert lengths.max() <= 15
    assert np.all(lengths[c.truncated[ends]] == 15)
    # as with gymnasium's TimeLimit, a failure on the last allowed step sets both flags
    # (terminated then decides: no bootstrapping)
    both = np.flatnonzero((c.terminated & c.truncated)[ends])
    assert np.all(lengths[both] == 15)


def test_collect_box_actions_are_clipped_normal():
    t = collect("Pendulum-v1", n_steps=3000, seed=0)  # gymnasium's Box([-2, 2]) action space
    a = t.actions[:, 0]
    assert a.min() >= -2 and a.max() <= 2
    frac = np.mean(np.abs(a) == 2.0)
    assert abs(frac - 0.0455) < 4 * np.sqrt(0.0455 * 0.9545 / 3000)  # P(|N(0,1)| > 2)
    assert len(np.unique(t.truncated.nonzero()[0] % 200)) <= 1  # Pendulum-v1's 200-step limit


def test_collect_discrete_uniform_and_custom_policy():
    t = collect(InvertedPendulum(), n_steps=3000, seed=1)
    counts = np.bincount(t.actions, minlength=3)
    assert np.all(np.abs(counts / 3000 - 1 / 3) < 4 * np.sqrt(2 / 9 / 3000))
    K = LQR.thesis_1d().optimal_gain()
    lq = collect(LQREnv(), n_steps=50, seed=0, policy=lambda s: -K @ s)
    np.testing.assert_allclose(lq.actions, -lq.states @ K.T, rtol=1e-15)


def test_collect_double_sample():
    plain = collect(LQREnv(), n_steps=4000, seed=5)
    t = collect(LQREnv(), n_steps=4000, seed=5, double_sample=True)
    np.testing.assert_array_equal(t.states, plain.states)  # primary stream unchanged
    np.testing.assert_array_equal(t.next_states, plain.next_states)
    mean = 0.9 * t.states[:, 0] + t.actions[:, 0]
    w1, w2 = t.next_states[:, 0] - mean, t.next_states2[:, 0] - mean
    assert w2.var() == pytest.approx(0.01, rel=0.1)
    assert abs(np.corrcoef(w1, w2)[0, 1]) < 4 / np.sqrt(4000)
    # LQR: the reward is a function of (s, a) only, and it never terminates
    np.testing.assert_array_equal(t.rewards2, t.rewards)
    assert not t.terminated2.any()
    p = collect(InvertedPendulum(), n_episodes=20, seed=0, double_sample=True)
    assert p.next_states2.shape == p.next_states.shape
    assert not np.array_equal(p.next_states2, p.next_states)
    # pendulum: the second sample's termination and reward follow its own s'2 (|theta| > pi/2, r = -1)
    np.testing.assert_array_equal(p.terminated2, np.abs(p.next_states2[:, 0]) > np.pi / 2)
    np.testing.assert_array_equal(p.rewards2, -p.terminated2.astype(float))
    assert p.terminated2.any()


def test_second_sample_fields_validated():
    with pytest.raises(ValueError, match="rewards2 needs next_states2"):
        make(rewards2=np.zeros(5))
    with pytest.raises(ValueError, match="terminated2 needs next_states2"):
        make(terminated2=np.zeros(5, bool))
    with pytest.raises(ValueError, match=r"rewards2 must have 5 rows"):
        make(next_states2=np.zeros((5, 2)), rewards2=np.zeros(4))
    with pytest.raises(ValueError, match="rewards2 must be finite"):
        make(next_states2=np.zeros((5, 2)), rewards2=np.array([0, 0, np.nan, 0, 0]))
    with pytest.raises(TypeError, match="terminated2 must be a boolean array"):
        make(next_states2=np.zeros((5, 2)), terminated2=np.full(5, 0.5))


class _HookedLQR(LQREnv):
    def outcome(self, state, action, next_state):
        return 7.0, bool(next_state[0] > 0)


class _NoOutcomeEnv(gym.Env):
    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, False, False, {}

    def sample_next(self, state, action, rng=None):
        return np.zeros(1)


def test_collect_double_sample_outcome_hook_or_refusal():
    t = collect(_HookedLQR(), n_steps=30, seed=0, double_sample=True)
    np.testing.assert_array_equal(t.rewards2, np.full(30, 7.0))
    np.testing.assert_array_equal(t.terminated2, t.next_states2[:, 0] > 0)
    with pytest.raises(ValueError, match="has sample_next but no outcome"):
        collect(_NoOutcomeEnv(), n_steps=5, double_sample=True)


def test_collect_errors():
    with pytest.raises(ValueError, match="give exactly one of n_steps and n_episodes, got n_steps=None, n_episodes=None"):
        collect(LQREnv())
    with pytest.raises(ValueError, match="give exactly one of n_steps and n_episodes"):
        collect(LQREnv(), n_steps=5, n_episodes=5)
    with pytest.raises(ValueError, match="n_steps must be >= 1, got 0"):
        collect(LQREnv(), n_steps=0)
    with pytest.raises(TypeError, match="n_episodes must be an int, got float"):
        collect(LQREnv(max_episode_steps=3), n_episodes=2.0)
    with pytest.raises(ValueError, match=r"collect reached max_steps=50 steps with only 0 of n_episodes=2"):
        collect(LQREnv(), n_episodes=2, max_steps=50)
    with pytest.raises(ValueError, match="max_steps must be >= 1, got 0"):
        collect(LQREnv(max_episode_steps=3), n_episodes=2, max_steps=0)
    with pytest.raises(ValueError, match="double_sample=True needs env.unwrapped.sample_next"):
        collect(CartPoleBalance(), n_steps=5, double_sample=True)
    with pytest.raises(TypeError, match="env must be a gymnasium.Env or an env id string, got int"):
        collect(3, n_steps=5)
    with pytest.raises(TypeError, match="policy must be callable, got int"):
        collect(LQREnv(), n_steps=5, policy=3)
    with pytest.raises(gym.error.Error):
        collect("cvxlspi/NoSuchEnv-v0", n_steps=5)


# ------------------------------------------------------------ review fixes
def test_collect_n_episodes_without_time_limit_when_episodes_end():
    # random pendulum episodes fail after a few steps: no time limit is needed
    t = collect(InvertedPendulum(max_episode_steps=None), n_episodes=20, seed=0)
    assert t.terminated.sum() == 20 and t.truncated.sum() == 0 and t.terminated[-1]
    assert len(t) < 20 * 100


class _NeverEnds(gym.Env):
    """No max_episode_steps attribute, never terminates (used to slip through a pre-check)."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1), {}

    def step(self, action):
        return np.zeros(1), 0.0, False, False, {}


def test_collect_max_steps_caps_endless_episodes():
    with pytest.raises(ValueError, match=r"max_steps=200 steps with only 0 of n_episodes=1 episode\(s\) finished; the episodes of _NeverEnds"):
        collect(_NeverEnds(), n_episodes=1, max_steps=200)
    # the cap does not limit n_steps
    assert len(collect(_NeverEnds(), n_steps=300, max_steps=200)) == 300
    # a cap that is large enough is not hit
    t = collect(LQREnv(max_episode_steps=10), n_episodes=3, max_steps=30)
    assert len(t) == 30 and t.truncated.sum() == 3


class _ShiftedDiscrete(_NeverEnds):
    action_space = gym.spaces.Discrete(3, start=5)

    def step(self, action):
        if action not in self.action_space:
            raise ValueError(f"bad action {action}")
        return np.array([float(action)]), 0.0, False, False, {}


def test_collect_discrete_start_stores_indices():
    t = collect(_ShiftedDiscrete(), n_steps=300, seed=0)
    assert t.discrete and set(np.unique(t.actions)) == {0, 1, 2}
    # the env received a = index + start (its next state records the action it got)
    np.testing.assert_array_equal(t.next_states[:, 0], t.actions + 5)
    t = collect(_ShiftedDiscrete(), n_steps=5, policy=lambda obs: 7)
    np.testing.assert_array_equal(t.actions, [2] * 5)


def test_validation_of_ragged_and_index_errors():
    good = make()
    ragged = [[0.0, 1.0], [2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]]
    with pytest.raises(TypeError, match=r"states must be a rectangular array"):
        make(states=ragged)
    with pytest.raises(TypeError, match=r"next_states must be a rectangular array"):
        make(next_states=ragged)
    with pytest.raises(TypeError, match=r"actions must be a rectangular array"):
        make(discrete=False, actions=[[0.0], [1.0, 2.0], [0.0], [0.0], [0.0]])
    with pytest.raises(IndexError, match="index 10 is out of range for Transitions of length 5"):
        good[10]
    with pytest.raises(IndexError, match="index -6 is out of range"):
        good[-6]
    np.testing.assert_array_equal(good[-2].states, good.states[3:4])
    np.testing.assert_array_equal(good[np.int64(4)].states, good.states[4:5])


def test_load_non_npz_and_bad_version_files(tmp_path):
    t = make()
    fields = {f: getattr(t, f) for f in ("states", "actions", "rewards", "next_states", "terminated", "truncated")}
    (tmp_path / "text.npz").write_text("hello, not an archive\n")
    with pytest.raises(ValueError, match=r"is not a cvxlspi Transitions .npz file") as exc:
        Transitions.load(tmp_path / "text.npz")
    assert "pickle.load" not in str(exc.value)
    np.save(tmp_path / "array.npy", np.zeros(3))
    with pytest.raises(ValueError, match=r"is not a cvxlspi Transitions .npz file .* single array"):
        Transitions.load(tmp_path / "array.npy")
    np.savez(tmp_path / "vec.npz", format_version=np.array([1, 1]), **fields)
    with pytest.raises(ValueError, match=r"format_version must be a scalar integer, got dtype int64 and shape \(2,\)"):
        Transitions.load(tmp_path / "vec.npz")
    np.savez(tmp_path / "str.npz", format_version="1", **fields)
    with pytest.raises(ValueError, match=r"format_version must be a scalar integer"):
        Transitions.load(tmp_path / "str.npz")
    with pytest.raises(FileNotFoundError):
        Transitions.load(tmp_path / "missing")


def test_load_accepts_the_path_given_to_save(tmp_path):
    t = make()
    written = t.save(tmp_path / "batch")
    assert written.endswith("batch.npz")
    back = Transitions.load(tmp_path / "batch")  # same path as save: .npz appended
    np.testing.assert_array_equal(back.states, t.states)
    np.testing.assert_array_equal(Transitions.load(written).actions, t.actions)


# ------------------------------------------------------------------ exploring starts (issue 22)
def test_exploring_starts_cover_the_box_and_keep_the_seeded_streams():
    from cvxlspi.transitions import EXPLORING_BOXES

    t = collect("CartPole-v1", n_steps=1500, seed=0, exploring_starts=True, horizon=1)
    lo, hi = (np.asarray(b) for b in EXPLORING_BOXES["CartPole-v1"])
    assert np.all(t.states >= lo) and np.all(t.states <= hi)
    assert t.states[:, 0].min() < -2.0 and t.states[:, 0].max() > 2.0  # the env's own starts stay within ±0.05
    assert np.all(t.terminated | t.truncated)  # one-step segments
    assert not np.any(t.terminated & t.truncated)
    again = collect("CartPole-v1", n_steps=1500, seed=0, exploring_starts=True, horizon=1)
    np.testing.assert_array_equal(again.states, t.states)
    # the plain batch of a seed is the one it was before exploring starts existed (streams 0-2 unchanged)
    plain = collect("CartPole-v1", n_steps=50, seed=0)
    np.testing.assert_array_equal(plain.states[0], gym.make("CartPole-v1").reset(
        seed=int(np.random.SeedSequence(0).spawn(3)[0].generate_state(1)[0]))[0])


def test_exploring_starts_follow_the_next_state_dynamics():
    """Each recorded start is a state the env really steps from: s' = env.step from s (independent route)."""
    t = collect("MountainCar-v0", n_steps=200, seed=1, exploring_starts=True, horizon=5)
    env = gym.make("MountainCar-v0").unwrapped
    env.reset(seed=0)
    for i in range(0, 200, 37):
        env.state = t.states[i].copy()
        nxt, *_ = env.step(int(t.actions[i]))
        np.testing.assert_allclose(nxt, t.next_states[i], rtol=1e-6)
    ends = t.terminated | t.truncated
    assert ends.sum() >= 200 // 5


def test_exploring_starts_refuse_an_env_whose_state_cannot_be_set():
    with pytest.raises(ValueError, match="exploring starts are not supported for env 'cvxlspi/CartPoleBalance-v0'"):
        collect("cvxlspi/CartPoleBalance-v0", n_steps=10, exploring_starts=True)
    with pytest.raises(ValueError, match="it needs exploring_starts=True"):
        collect("CartPole-v1", n_steps=10, horizon=3)


def test_uniform_action_noise_spans_the_box():
    t = collect("Pendulum-v1", n_steps=2000, seed=0, action_noise="uniform")
    counts, _ = np.histogram(t.actions, bins=4, range=(-2.0, 2.0))
    assert counts.min() > 400  # N(0, 1) clipped to ±2 would put about 14 % in each outer quarter
    normal = collect("Pendulum-v1", n_steps=2000, seed=0)
    assert np.mean(np.abs(normal.actions) > 1.0) < 0.4 < np.mean(np.abs(t.actions) > 1.0)
    with pytest.raises(ValueError, match="action_noise must be one of"):
        collect("Pendulum-v1", n_steps=5, action_noise="gauss")


def test_a_negative_seed_is_a_named_error():
    from cvxlspi.policies import RandomPolicy

    with pytest.raises(ValueError, match="seed must be an int >= 0, got -1"):
        collect("cvxlspi/LQR-v0", n_steps=5, seed=-1)
    with pytest.raises(ValueError, match="seed must be an int >= 0, got -1"):
        RandomPolicy(2, seed=-1)


def test_load_refuses_a_member_larger_than_the_file_before_allocating(tmp_path):
    import io
    import zipfile

    good = collect("cvxlspi/CartPoleBalance-v0", n_episodes=2, seed=0).save(tmp_path / "good.npz")
    with zipfile.ZipFile(good) as z:
        members = {n: z.read(n) for n in z.namelist()}
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
    members["rewards.npy"] = header.getvalue() + b"\0" * 64  # 8 TB declared, 64 bytes held
    bad = tmp_path / "bad.npz"
    with zipfile.ZipFile(bad, "w") as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    with pytest.raises(ValueError, match=r"bad.npz: field 'rewards' is truncated or corrupted: it declares shape \(1000000000000,\)"):
        Transitions.load(bad)
    with pytest.raises(ValueError, match="path must be a Transitions .npz file, got the directory"):
        Transitions.load(tmp_path)
    with pytest.raises(TypeError, match=r"path must be a file path \(str or os.PathLike\), got NoneType"):
        Transitions.load(None)


def test_states_without_columns_and_masked_arrays_are_refused():
    n = 4
    rest = (np.zeros(n, dtype=int), np.zeros(n), np.zeros((n, 1)), np.zeros(n, bool), np.zeros(n, bool))
    with pytest.raises(ValueError, match=r"states must have at least one column, got shape \(4, 0\)"):
        Transitions(np.zeros((n, 0)), rest[0], rest[1], np.zeros((n, 0)), *rest[3:])
    masked = np.ma.masked_array(np.ones((n, 1)), mask=[[True]] + [[False]] * (n - 1))
    with pytest.raises(TypeError, match="states must not be a masked array"):
        Transitions(masked, *rest)
