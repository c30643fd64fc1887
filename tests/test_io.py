"""cvxlspi.io: Minari datasets in and out, batch files; datasets are made locally by DataCollector."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import cvxlspi  # noqa: F401  (registers the ids)
from cvxlspi import Transitions, collect
from cvxlspi.io import from_minari, load_batch, to_minari

minari = pytest.importorskip("minari", reason="minari is optional: pip install 'cvxlspi[minari]'")


@pytest.fixture(autouse=True)
def _local_minari(tmp_path, monkeypatch):
    """Every dataset lives in a temporary MINARI_DATASETS_PATH (nothing downloaded, nothing left)."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


def _collected(env_id, n_episodes, max_steps, seed=0, unfinished_steps=0):
    """A dataset written by minari.DataCollector with random actions, and the steps it saw."""
    pytest.importorskip("jax", reason="minari.DataCollector needs jax: pip install 'minari[create]'")
    env = minari.DataCollector(gym.make(env_id, max_episode_steps=max_steps))
    env.action_space.seed(seed)
    seen = []
    obs, _ = env.reset(seed=seed)
    for _ in range(n_episodes):
        while True:
            a = env.action_space.sample()
            nxt, r, te, tr, _ = env.step(a)
            seen.append((obs, a, r, nxt, te, tr))
            obs = nxt
            if te or tr:
                obs, _ = env.reset()
                break
    for _ in range(unfinished_steps):
        a = env.action_space.sample()
        nxt, r, te, tr, _ = env.step(a)
        seen.append((obs, a, r, nxt, te, tr))
        obs = nxt
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = env.create_dataset(f"test/{env_id.lower()}-v0", algorithm_name="random")
    return ds, seen


def test_from_minari_keeps_every_step_and_both_flags():
    ds, seen = _collected("CartPole-v1", n_episodes=8, max_steps=12, unfinished_steps=3)
    t = from_minari(ds)
    assert len(t) == len(seen) == ds.total_steps
    np.testing.assert_allclose(t.states, np.array([s[0] for s in seen]), rtol=1e-6)  # float32 in the file
    np.testing.assert_array_equal(t.actions, [s[1] for s in seen])
    np.testing.assert_array_equal(t.rewards, [s[2] for s in seen])
    np.testing.assert_allclose(t.next_states, np.array([s[3] for s in seen]), rtol=1e-6)
    np.testing.assert_array_equal(t.terminated, [s[4] for s in seen])
    # the collector's truncations; Minari marks the unfinished last episode truncated on its last step
    expected_trunc = np.array([s[5] for s in seen])
    expected_trunc[-1] = True
    np.testing.assert_array_equal(t.truncated, expected_trunc)
    assert t.terminated.any() and t.truncated[:-1].any()  # both kinds occur (12-step limit)
    # flags compared with the stored arrays themselves
    stored_term = np.concatenate([ep.terminations for ep in ds.iterate_episodes()])
    stored_trunc = np.concatenate([ep.truncations for ep in ds.iterate_episodes()])
    np.testing.assert_array_equal(t.terminated, stored_term)
    np.testing.assert_array_equal(t.truncated, stored_trunc)
    # by id, and a subset of episodes
    assert len(from_minari("test/cartpole-v1-v0")) == len(t)
    first = next(iter(ds.iterate_episodes([0])))
    assert len(from_minari(ds, episode_indices=[0])) == len(first.rewards)


def test_round_trip_through_minari_is_exact():
    batch = collect("cvxlspi/InvertedPendulum-v0", n_episodes=8, seed=3)
    # a batch glued from two sources: the jump between them must stay an episode boundary
    glued = Transitions.concatenate([batch[:20], collect("cvxlspi/InvertedPendulum-v0", n_episodes=2, seed=4)])
    for t in (batch, glued):
        ds = to_minari(t, f"test/pendulum-{len(t)}-v0", algorithm_name="random")
        back = from_minari(ds)
        for field in ("states", "actions", "rewards", "next_states", "terminated", "truncated"):
            np.testing.assert_array_equal(getattr(back, field), getattr(t, field), err_msg=field)
    flagged = glued.terminated | glued.truncated
    assert ds.total_episodes == int(flagged.sum()) + int(not flagged[19])  # + the episode cut at the jump


def test_continuous_actions_round_trip():
    t = collect("cvxlspi/LQR-v0", n_steps=50, seed=0)
    back = from_minari(to_minari(t, "test/lqr-v0"))
    np.testing.assert_array_equal(back.actions, t.actions)
    assert not back.discrete
    # collect(n_steps=...) leaves the last step unflagged; the round trip keeps it so
    np.testing.assert_array_equal(back.truncated, t.truncated)
    np.testing.assert_array_equal(back.terminated, t.terminated)


def test_errors_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"dataset must be the id of a local Minari dataset, got 'nope/none-v0'"):
        from_minari("nope/none-v0")
    with pytest.raises(TypeError, match="dataset must be a minari.MinariDataset or a dataset id"):
        from_minari(3)
    with pytest.raises(TypeError, match="transitions must be a cvxlspi.Transitions, got dict"):
        to_minari({}, "test/x-v0")
    ds2 = collect("cvxlspi/LQR-v0", n_steps=10, seed=0, double_sample=True)
    with pytest.raises(ValueError, match="Minari has no field for a second next state"):
        to_minari(ds2, "test/y-v0")
    with pytest.raises(ValueError, match=r"data must be an existing .npz batch file or 'minari:DATASET_ID', got"):
        load_batch(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="a directory"):
        load_batch(tmp_path)


def test_load_batch_reads_npz_and_minari(tmp_path):
    t = collect("cvxlspi/CartPoleBalance-v0", n_episodes=3, seed=0)
    path = t.save(tmp_path / "b.npz")
    np.testing.assert_array_equal(load_batch(path).states, t.states)
    to_minari(t, "test/cp-v0")
    np.testing.assert_array_equal(load_batch("minari:test/cp-v0").next_states, t.next_states)
