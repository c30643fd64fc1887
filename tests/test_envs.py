"""Tests of the gymnasium environments (cvxlspi.envs)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.integrate import solve_ivp

import cvxlspi  # noqa: F401  (registers the ids)
from cvxlspi.envs import CartPoleBalance, InvertedPendulum, LQREnv
from cvxlspi.lqr import LQR

# check_env warns about unbounded Box spaces; that is a deliberate choice here
_EXPECTED_WARNINGS = ("infinity", "symmetric and normalized", "too low", "too high")


def run_check_env(env):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    unexpected = [str(w.message) for w in rec if not any(k in str(w.message) for k in _EXPECTED_WARNINGS)]
    assert not unexpected, unexpected


ENV_FACTORIES = {
    "lqr": lambda: LQREnv(),
    "lqr-3d": lambda: LQREnv(LQR.dean_3d(noise_std=0.1), max_episode_steps=50),
    "cartpole": lambda: CartPoleBalance(),
    "cartpole-f32": lambda: CartPoleBalance(dtype=np.float32, theta_threshold_deg=15),
    "pendulum": lambda: InvertedPendulum(),
}


@pytest.mark.parametrize("name", sorted(ENV_FACTORIES))
def test_check_env(name):
    run_check_env(ENV_FACTORIES[name]())


@pytest.mark.parametrize(
    "env_id, cls",
    [
        ("cvxlspi/LQR-v0", LQREnv),
        ("cvxlspi/CartPoleBalance-v0", CartPoleBalance),
        ("cvxlspi/InvertedPendulum-v0", InvertedPendulum),
    ],
)
def test_registered_ids(env_id, cls):
    env = gym.make(env_id)
    assert isinstance(env.unwrapped, cls)
    run_check_env(env.unwrapped)
    obs, info = env.reset(seed=3)
    assert obs in env.observation_space and isinstance(info, dict)
    env.close()


@pytest.mark.parametrize("name", sorted(ENV_FACTORIES))
def test_seeded_determinism(name):
    def rollout(seed):
        env = ENV_FACTORIES[name]()
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(30):
            obs, r, term, trunc, _ = env.step(env.action_space.sample())
            out.append(np.append(obs, [r, term, trunc]))
            if term or trunc:
                out.append(env.reset()[0])
        return np.concatenate(out)

    np.testing.assert_array_equal(rollout(5), rollout(5))
    assert not np.array_equal(rollout(5), rollout(6))


# ------------------------------------------------------------------ LQREnv
def test_lqr_env_defaults_are_thesis_example():
    env = LQREnv()
    m = env.model
    assert (m.A[0, 0], m.B[0, 0], m.Q[0, 0], m.R[0, 0], m.noise_cov[0, 0], m.gamma) == (0.9, 1.0, 1.0, 1.0, 0.01, 0.99)
    assert env.gamma == 0.99 and env.max_episode_steps is None
    assert env.observation_space.shape == (1,) and env.action_space.shape == (1,)
    assert env.observation_space.dtype == np.float64


def test_lqr_env_step_matches_model():
    A = np.array([[1.0, 0.1], [0.0, 0.9]])
    B = np.array([[0.0], [1.0]])
    Q, R = np.diag([1.0, 2.0]), np.array([[0.5]])
    env = LQREnv(A=A, B=B, Q=Q, R=R, gamma=0.9, noise_cov=np.zeros((2, 2)))  # no noise: s' = As + Ba exactly
    s, _ = env.reset(seed=0, options={"state": [1.0, -2.0]})
    np.testing.assert_array_equal(s, [1.0, -2.0])
    a = np.array([0.3])
    s2, r, term, trunc, info = env.step(a)
    np.testing.assert_allclose(s2, A @ s + B @ a, rtol=1e-15)
    assert r == pytest.approx(-(s @ Q @ s + a @ R @ a))  # reward of the state before the step
    assert term is False and trunc is False and info == {}
    # defaults Q = I, R = I, noise 0.01 I, gamma 0.99 when only A, B are given
    env = LQREnv(A=A, B=B)
    np.testing.assert_array_equal(env.model.Q, np.eye(2))
    np.testing.assert_array_equal(env.model.R, np.eye(1))
    np.testing.assert_array_equal(env.model.noise_cov, 0.01 * np.eye(2))
    assert env.model.gamma == 0.99


@pytest.mark.parametrize(
    "kwargs, changed",
    [
        ({"noise_cov": 0.1}, {"noise_cov": 0.1}),
        ({"gamma": 0.95}, {"gamma": 0.95}),
        ({"A": 0.5}, {"A": 0.5}),
        ({"A": 0.9, "B": 1}, {}),  # used to drop the noise to 0
        ({"Q": 2.0, "R": 3.0}, {"Q": 2.0, "R": 3.0}),
    ],
)
def test_lqr_env_each_argument_defaults_to_thesis_value(kwargs, changed):
    # the thesis' 1-D example (docs/errata.md item 23), written out independently of LQR.thesis_1d
    expected = {"A": 0.9, "B": 1.0, "Q": 1.0, "R": 1.0, "noise_cov": 0.01, "gamma": 0.99, **changed}
    m = LQREnv(**kwargs).model
    got = {k: (m.gamma if k == "gamma" else float(getattr(m, k)[0, 0])) for k in expected}
    assert got == expected
    assert (m.state_dim, m.action_dim) == (1, 1)


def test_lqr_env_make_with_partial_kwargs():
    env = gym.make("cvxlspi/LQR-v0", gamma=0.95)
    m = env.unwrapped.model
    assert m.gamma == 0.95 and float(m.noise_cov[0, 0]) == 0.01 and float(m.A[0, 0]) == 0.9
    env.close()


def test_lqr_env_defaults_follow_the_dimension():
    A = np.diag([0.5, 0.7, 0.9])
    m = LQREnv(A=A).model
    np.testing.assert_array_equal(m.B, np.eye(3))
    np.testing.assert_array_equal(m.R, np.eye(3))
    np.testing.assert_array_equal(m.noise_cov, 0.01 * np.eye(3))
    m = LQREnv(B=np.ones((2, 1))).model
    np.testing.assert_array_equal(m.A, 0.9 * np.eye(2))
    assert m.action_dim == 1


def test_lqr_env_noise_and_initial_distribution():
    env = LQREnv(init_cov=4.0)
    s0 = np.array([env.reset(seed=i)[0][0] for i in range(4000)])
    assert abs(s0.mean()) < 4 * 2 / np.sqrt(4000)
    assert s0.var() == pytest.approx(4.0, rel=0.1)
    env.reset(seed=1, options={"state": [2.0]})
    w = []
    for _ in range(4000):
        env.reset(options={"state": [2.0]})
        w.append(env.step([-1.0])[0][0] - 0.8)
    w = np.array(w)
    assert abs(w.mean()) < 4 * 0.1 / np.sqrt(4000)
    assert w.var() == pytest.approx(0.01, rel=0.1)


def test_lqr_env_non_diagonal_init_cov():
    # init_cov with strong correlation: the empirical covariance of s0 must match it entry by entry
    S0 = np.array([[1.0, 0.8, -0.3], [0.8, 2.0, 0.5], [-0.3, 0.5, 0.6]])
    env = LQREnv(LQR.dean_3d(noise_std=0.1), init_cov=S0)
    n = 4000
    X = np.array([env.reset(seed=i)[0] for i in range(n)])
    C = X.T @ X / n  # mean is 0
    se = np.sqrt((np.outer(np.diag(S0), np.diag(S0)) + S0**2) / n)  # SE of Gaussian second moments
    assert np.all(np.abs(C - S0) < 5 * se), (C, S0)


def test_lqr_env_time_limit():
    env = LQREnv(max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step([0.0])[3] for _ in range(3)]
    assert flags == [False, False, True]
    env.reset()
    assert env.step([0.0])[3] is False


def test_lqr_env_sample_next_is_independent_and_leaves_rng():
    env = LQREnv()
    env.reset(seed=0)
    state = env.np_random.bit_generator.state
    rng = np.random.default_rng(1)
    draws = np.array([env.sample_next([1.0], [0.5], rng)[0] for _ in range(3000)])
    assert env.np_random.bit_generator.state == state
    assert draws.mean() == pytest.approx(1.4, abs=4 * 0.1 / np.sqrt(3000))
    assert draws.std() == pytest.approx(0.1, rel=0.1)
    batch = env.sample_next(np.ones((5, 1)), np.zeros((5, 1)), 2)
    assert batch.shape == (5, 1) and len(np.unique(batch)) == 5


def test_lqr_env_errors():
    with pytest.raises(ValueError, match=r"give either model or A, B, Q, R, gamma, noise_cov, got model and \['A'\]"):
        LQREnv(LQR.thesis_1d(), A=1.0)
    with pytest.raises(TypeError, match="model must be a cvxlspi.lqr.LQR, got str"):
        LQREnv("thesis")
    with pytest.raises(ValueError, match=r"Q must have shape \(1, 1\) to match A.shape"):
        LQREnv(A=0.9, Q=np.eye(2))
    with pytest.raises(ValueError, match="max_episode_steps must be >= 1 or None, got 0"):
        LQREnv(max_episode_steps=0)
    with pytest.raises(ValueError, match=r"init_cov must have shape \(1, 1\) to match the state dimension"):
        LQREnv(init_cov=np.eye(2))
    with pytest.raises(ValueError, match="init_cov must be positive semidefinite"):
        LQREnv(init_cov=-1.0)
    env = LQREnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(1,\), got shape \(2,\)"):
        env.step([1.0, 2.0])
    with pytest.raises(ValueError, match="action must be finite"):
        env.step([np.nan])
    with pytest.raises(ValueError, match=r"options\['state'\] must be a finite array of shape \(1,\)"):
        env.reset(options={"state": [1.0, 2.0]})
    with pytest.raises(RuntimeError, match="call reset"):
        LQREnv().step([0.0])


# ------------------------------------------------------------- CartPole
def test_cartpole_matches_gymnasium_cartpole_v1():
    ours = CartPoleBalance(max_episode_steps=None)
    ref = gym.make("CartPole-v1").unwrapped  # independent: gymnasium's own env
    obs, info = ours.reset(seed=11)
    ref_obs, _ = ref.reset(seed=11)
    np.testing.assert_allclose(info["state"], ref_obs, rtol=1e-6, atol=1e-7)  # ref is float32
    np.testing.assert_array_equal(obs, info["state"][2:4])
    rng = np.random.default_rng(0)
    for _ in range(500):
        a = int(rng.integers(2))
        obs, r, term, trunc, info = ours.step(a)
        ref_obs, _, ref_term, ref_trunc, _ = ref.step(a)
        np.testing.assert_allclose(info["state"], ref_obs, rtol=1e-5, atol=1e-6)
        assert r == pytest.approx(-info["state"][2] ** 2)
        assert obs.dtype == np.float64 and obs.shape == (2,)
        assert term == ref_term and trunc is False
        if term:
            break
    assert term, "a random policy should fail within 500 steps"


def test_cartpole_spaces_and_reward_timing():
    env = CartPoleBalance(reward_timing="current")
    assert env.action_space == gym.spaces.Discrete(2)
    assert env.observation_space.shape == (2,)
    assert env.theta_threshold_radians == pytest.approx(0.20944, abs=1e-5)
    _, info = env.reset(seed=0)
    theta0 = info["state"][2]
    _, r, *_ = env.step(1)
    assert r == pytest.approx(-theta0**2)
    # action 1 pushes right: the cart accelerates to the right
    env = CartPoleBalance()
    env.reset(seed=0, options=None)
    v0 = env.state[1]
    env.step(1)
    assert env.state[1] > v0
    v1 = env.state[1]
    env.step(0)
    assert env.state[1] < v1


def test_cartpole_time_limit_and_info_copy():
    env = CartPoleBalance(max_episode_steps=5)
    _, info0 = env.reset(seed=2)
    acts = [0, 1, 0, 1, 0]
    outs = [env.step(a) for a in acts]
    assert [o[3] for o in outs] == [False] * 4 + [True]
    assert not any(o[2] for o in outs)
    assert info0["state"] is not outs[0][4]["state"]
    assert CartPoleBalance().max_episode_steps == 200
    assert CartPoleBalance(max_episode_steps=None).max_episode_steps is None


def test_cartpole_sample_counts():
    from cvxlspi.transitions import collect

    # docs/errata.md item 25: 200 random episodes give 4430 +- 108 transitions at 12 deg, 4918 +- 223 at 15 deg
    t12 = collect(CartPoleBalance(), n_episodes=200, seed=0)
    t15 = collect(CartPoleBalance(theta_threshold_deg=15), n_episodes=200, seed=0)
    assert 3900 <= len(t12) <= 4950
    assert 4300 <= len(t15) <= 5600
    assert t12.terminated.sum() == 200 and t12.truncated.sum() == 0
    assert np.all(np.abs(t12.next_states[t12.terminated, 0]) > 0.20944 - 0.05)


def test_cartpole_threshold_is_used_coupled_episodes():
    from cvxlspi.transitions import collect

    # the same seed gives the same start state and the same random actions, so each 15 deg
    # episode follows its 12 deg twin until the latter fails and then can only last longer
    lens12, lens15, theta15 = [], [], []
    for seed in range(40):
        t12 = collect(CartPoleBalance(), n_episodes=1, seed=seed)
        t15 = collect(CartPoleBalance(theta_threshold_deg=15), n_episodes=1, seed=seed)
        n = len(t12)
        if len(t15) >= n:
            np.testing.assert_array_equal(t15.states[:n], t12.states)
        lens12.append(n)
        lens15.append(len(t15))
        theta15.append(np.abs(t15.next_states[:, 0]).max())
    assert all(b >= a for a, b in zip(lens12, lens15))
    assert sum(lens15) > sum(lens12)
    assert max(theta15) > 0.2095  # beyond 12 deg = 0.20944 rad: the 15 deg threshold was applied


def test_cartpole_make_time_limit_can_lengthen_episodes():
    from cvxlspi.transitions import collect

    env = gym.make("cvxlspi/CartPoleBalance-v0", max_episode_steps=500)
    assert env.spec.max_episode_steps == 500
    assert env.unwrapped.max_episode_steps is None  # the env's own 200-step limit is off
    assert gym.make("cvxlspi/CartPoleBalance-v0").spec.max_episode_steps == 200

    def balance(obs):  # PD on the pole angle, enough to hold the pole for 500 steps
        return int(3.0 * obs[0] + obs[1] > 0)

    t = collect(env, n_episodes=1, policy=balance, seed=0)
    assert len(t) == 500 and t.truncated[-1] and not t.terminated.any()
    t = collect(gym.make("cvxlspi/CartPoleBalance-v0"), n_episodes=1, policy=balance, seed=0)
    assert len(t) == 200 and t.truncated[-1]


def test_cartpole_errors():
    with pytest.raises(ValueError, match=r"theta_threshold_deg must be a finite number in \(0, 90\), got 95"):
        CartPoleBalance(theta_threshold_deg=95)
    with pytest.raises(ValueError, match="reward_timing must be 'next' or 'current', got 'later'"):
        CartPoleBalance(reward_timing="later")
    with pytest.raises(ValueError, match="dtype must be float32 or float64, got int64"):
        CartPoleBalance(dtype=np.int64)
    with pytest.raises(TypeError, match="max_episode_steps must be an int or None, got float"):
        CartPoleBalance(max_episode_steps=2.5)
    env = CartPoleBalance()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 0 \(push left\) or 1 \(push right\), got 2"):
        env.step(2)


# ------------------------------------------------------------- pendulum
def pendulum_rhs(t, y, u):
    g, m, M, l = 9.8, 2.0, 8.0, 0.5
    a = 1 / (m + M)
    th, thd = y
    acc = (g * np.sin(th) - a * m * l * thd**2 * np.sin(2 * th) / 2 - a * np.cos(th) * u) / (
        4 * l / 3 - a * m * l * np.cos(th) ** 2
    )
    return [thd, acc]


@pytest.mark.parametrize("action, force", [(0, -50.0), (1, 0.0), (2, 50.0)])
def test_pendulum_dynamics_match_ode_solver(action, force):
    env = InvertedPendulum(noise=0.0)
    s0 = np.array([0.2, -0.3])
    env.reset(seed=0, options={"state": s0})
    s1, r, term, trunc, _ = env.step(action)
    ref = solve_ivp(pendulum_rhs, (0, 0.1), s0, args=(force,), rtol=1e-12, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(s1, ref, atol=1e-6)
    assert (r, term, trunc) == (0.0, False, False)
    np.testing.assert_allclose(env.sample_next(s0, action, 0), ref, atol=1e-6)


def test_pendulum_equilibrium_failure_and_limit():
    env = InvertedPendulum(noise=0.0, max_episode_steps=3)
    env.reset(seed=0, options={"state": [0.0, 0.0]})
    outs = [env.step(1) for _ in range(3)]
    for s, r, term, _, _ in outs:
        np.testing.assert_array_equal(s, [0.0, 0.0])
        assert r == 0.0 and term is False
    assert [o[3] for o in outs] == [False, False, True]
    env = InvertedPendulum(noise=0.0)
    env.reset(seed=0, options={"state": [1.5, 3.0]})
    s, r, term, trunc, _ = env.step(1)
    assert abs(s[0]) > np.pi / 2 and r == -1.0 and term is True and trunc is False
    assert InvertedPendulum().max_episode_steps == 3000
    assert InvertedPendulum().action_space == gym.spaces.Discrete(3)


def test_pendulum_noise_and_random_episodes():
    from cvxlspi.transitions import collect

    env = InvertedPendulum()
    s0 = np.array([0.05, 0.0])
    draws = env.sample_next(np.tile(s0, (4000, 1)), np.ones(4000, dtype=int), 0)
    assert draws[:, 1].std() > 0.05
    # force u uniform in [-10, 10]: theta_dot' spans the images of u = -10 and u = +10
    e0 = InvertedPendulum(noise=0.0)
    lo = e0._integrate(s0[0], s0[1], -10.0)[1]
    hi = e0._integrate(s0[0], s0[1], 10.0)[1]
    assert draws[:, 1].min() >= min(lo, hi) - 1e-12 and draws[:, 1].max() <= max(lo, hi) + 1e-12
    t = collect(InvertedPendulum(), n_episodes=100, seed=0)
    mean_len = len(t) / 100
    assert 4 <= mean_len <= 15  # LP03 report about 6 steps for random episodes
    assert np.all(t.rewards[t.terminated] == -1.0) and np.all(t.rewards[~t.terminated] == 0.0)


def test_pendulum_errors():
    with pytest.raises(ValueError, match="init_scale must be a finite number >= 0.0, got -0.1"):
        InvertedPendulum(init_scale=-0.1)
    with pytest.raises(ValueError, match="dt must be a finite number > 0.0, got 0.0"):
        InvertedPendulum(dt=0.0)
    with pytest.raises(ValueError, match="n_substeps must be >= 1, got 0"):
        InvertedPendulum(n_substeps=0)
    env = InvertedPendulum()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 0 \(-50 N\), 1 \(0 N\) or 2 \(\+50 N\), got 3"):
        env.step(3)
    with pytest.raises(ValueError, match=r"state must have shape \(2,\) or \(N, 2\)"):
        env.sample_next([1.0, 2.0, 3.0], 1)


@pytest.mark.parametrize("shape", [(3, 4), (4,), (2, 2, 2), (), (1, 3)])
def test_pendulum_sample_next_rejects_non_state_layouts(shape):
    # (3, 4) and (4,) have an even size and used to be reshaped into made-up (theta, theta_dot) pairs
    env = InvertedPendulum()
    s = np.zeros(shape)
    n = int(np.prod(shape)) // 2 if len(shape) else 1
    with pytest.raises(ValueError, match=r"state must have shape \(2,\) or \(N, 2\), got"):
        env.sample_next(s, np.ones(max(n, 1), dtype=int), 0)
    with pytest.raises(ValueError, match="state must be finite"):
        env.sample_next([np.nan, 0.0], 1, 0)
    assert env.sample_next(np.zeros((3, 2)), [0, 1, 2], 0).shape == (3, 2)
    assert env.sample_next(np.zeros(2), 1, 0).shape == (2,)


def test_outcome_hook_agrees_with_step():
    """The double-sampling hook gives the reward/termination that step() gives."""
    from cvxlspi.envs import InvertedPendulum, LQREnv

    for env in (LQREnv(), InvertedPendulum()):
        obs, _ = env.reset(seed=3)
        for _ in range(60):
            action = env.action_space.sample()
            prev = obs
            obs, reward, terminated, truncated, _ = env.step(action)
            r2, t2 = env.outcome(prev, action, obs)
            assert r2 == pytest.approx(reward, rel=1e-12, abs=1e-12)
            assert t2 == terminated
            if terminated or truncated:
                obs, _ = env.reset()


# ------------------------------------------------- hostile input (issue 12, item 8)
def _has_pygame():
    try:
        import pygame  # noqa: F401
    except ImportError:
        return False
    return True


def test_cartpole_check_env_render_is_optional_as_in_gymnasium():
    """check_env passes on the raw env; its render check needs pygame, as for CartPole-v1."""
    env = gym.make("cvxlspi/CartPoleBalance-v0").unwrapped
    run_check_env(env)  # skip_render_check=True: no pygame needed, nothing imports it
    if _has_pygame():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            check_env(env)  # the full check, render modes included
    else:
        # gymnasium's own CartPole-v1 fails the render check the same way without pygame
        with pytest.raises(gym.error.DependencyNotInstalled, match=r"cvxlspi\[render\]"):
            check_env(env)
        with pytest.raises(gym.error.DependencyNotInstalled, match="render_mode needs pygame"):
            CartPoleBalance(render_mode="rgb_array")


def test_stepping_after_termination_warns_as_gymnasium_does():
    for env in (InvertedPendulum(), CartPoleBalance()):
        env.reset(seed=0)
        action = 0
        for _ in range(1000):
            terminated = env.step(action)[2]
            if terminated:
                break
        assert terminated
        with pytest.warns(UserWarning, match="already returned terminated = True"):
            env.step(action)
        # once per episode, and a reset clears it
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            env.step(action)
            env.reset(seed=1)
            env.step(action)


@pytest.mark.parametrize("action", [[1e200], [1e160], np.array([1e300])])
def test_lqr_env_refuses_overflowing_actions(action):
    env = LQREnv()
    s0, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action is too large: aᵀRa = inf"):
        env.step(action)
    # the refused step left the episode untouched
    obs, reward, *_ = env.step([0.1])
    assert np.isfinite(reward) and np.isfinite(obs).all()
    assert reward == pytest.approx(-(s0[0] ** 2 + 0.01))


@pytest.mark.parametrize(
    "action, pattern",
    [
        ("a", r"action must be a real array of shape \(1,\), got str 'a'"),
        (["0.5"], r"action must be a real array of shape \(1,\), got list \['0.5'\]"),
        (np.array([1 + 2j]), r"action must be a real array of shape \(1,\), got ndarray"),
        (None, r"action must be a real array of shape \(1,\), got NoneType None"),
    ],
)
def test_lqr_env_names_a_non_numeric_action(action, pattern):
    env = LQREnv()
    env.reset(seed=0)
    with pytest.raises(TypeError, match=pattern):
        env.step(action)


@pytest.mark.parametrize("env_factory", [CartPoleBalance, InvertedPendulum])
def test_discrete_envs_name_a_string_action(env_factory):
    env = env_factory()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 0 .*got 'a'"):
        env.step("a")
