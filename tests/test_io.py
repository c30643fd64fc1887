"""cvxlspi.io: Minari datasets in and out, batch files; datasets are made locally by DataCollector."""

import os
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
    if os.environ.get("CVXLSPI_REQUIRE_MINARI_CREATE"):  # .ci/run's step after installing the extra: no skip
        import jax  # noqa: F401
    pytest.importorskip("jax", reason="minari.DataCollector needs jax: pip install 'cvxlspi[minari-create]'")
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


def test_a_bad_id_touches_nothing_and_breaks_no_other_dataset(tmp_path):
    t = collect("cvxlspi/CartPoleBalance-v0", n_episodes=3, seed=0)
    to_minari(t, "test/good-v0")
    root = tmp_path / "minari"
    before = sorted(p.relative_to(root).as_posix() for p in root.rglob("*"))
    for bad in ("bad id", "no-version", "x/y/"):
        with pytest.raises(ValueError, match=r"dataset_id must have Minari's form"):
            to_minari(t, bad)
    assert sorted(p.relative_to(root).as_posix() for p in root.rglob("*")) == before  # nothing written
    # a stray folder that Minari itself cannot parse does not stop reading the good dataset
    (root / "bad id" / "data").mkdir(parents=True)
    np.testing.assert_array_equal(from_minari("test/good-v0").states, t.states)
    with pytest.raises(ValueError, match="exists already"):
        to_minari(t, "test/good-v0")


def test_a_failed_write_leaves_nothing_behind(tmp_path, monkeypatch):
    t = collect("cvxlspi/CartPoleBalance-v0", n_episodes=2, seed=0)

    def boom(dataset_id, *args, **kwargs):  # fails after minari made the folder
        from minari.storage.datasets_root_dir import get_dataset_path

        (get_dataset_path(dataset_id) / "data").mkdir(parents=True)
        raise OSError("disk full")

    monkeypatch.setattr(minari, "create_dataset_from_buffers", boom)
    with pytest.raises(OSError, match="disk full"):
        to_minari(t, "test/failed-v0")
    assert not (tmp_path / "minari" / "test" / "failed-v0").exists()


def test_spaces_are_checked_against_the_data():
    lqr = collect("cvxlspi/LQR-v0", n_steps=20, seed=0)
    with pytest.raises(ValueError, match=r"observation_space must be a Box of shape \(1,\)"):
        to_minari(lqr, "test/lqr-as-cartpole-v0", env="CartPole-v1")
    cp = collect("cvxlspi/CartPoleBalance-v0", n_episodes=2, seed=0)
    with pytest.raises(ValueError, match=r"action_space must be a Discrete space holding the batch's actions 0..1"):
        to_minari(cp, "test/few-actions-v0", action_space=gym.spaces.Discrete(1))
    with pytest.raises(ValueError, match="the batch's states leave the state space"):
        to_minari(cp, "test/small-box-v0", observation_space=gym.spaces.Box(-1e-3, 1e-3, shape=(cp.n_states_dim,)))
    ds = to_minari(cp, "test/spaces-v0", env="cvxlspi/CartPoleBalance-v0")  # the env's own spaces fit
    assert ds.observation_space.shape == (cp.n_states_dim,)


@pytest.mark.parametrize("indices, err, match", [
    ([999], ValueError, r"episode_indices must be in \[0, 2\)"),
    ([-1], ValueError, r"episode_indices must be in \[0, 2\)"),
    ("a", TypeError, "episode_indices must be a sequence of ints, got str"),
    ([0.5], TypeError, "episode_indices must hold ints, got float"),
])
def test_episode_indices_are_checked(indices, err, match):
    ds = to_minari(collect("cvxlspi/CartPoleBalance-v0", n_episodes=2, seed=0), "test/two-v0")
    with pytest.raises(err, match=match):
        from_minari(ds, episode_indices=indices)
