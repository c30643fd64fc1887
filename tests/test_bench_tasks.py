"""cvxlspi bench tasks: exploratory batches on gymnasium's classic control tasks, LSPI, roll-outs."""

import dataclasses
import json

import numpy as np
import pytest

from cvxlspi_bench.tasks import TASKS, explore, main, run_task


@pytest.mark.parametrize("name", sorted(TASKS))
def test_explore_batches_follow_the_protocol(name):
    protocol = dataclasses.replace(TASKS[name], n_samples=300)
    batch = explore(protocol, seed=0)
    assert len(batch) == 300 and batch.discrete == (name not in ("Pendulum-v1", "MountainCarContinuous-v0"))
    # a segment ends by the task's termination or by the horizon (truncated, bootstrapped)
    ends = batch.terminated | batch.truncated
    assert not (batch.terminated & batch.truncated).any()
    if protocol.horizon == 1:
        assert ends.all()
    else:
        assert ends.sum() >= 300 // protocol.horizon
    assert ends[-1]
    again = explore(protocol, seed=0)
    np.testing.assert_array_equal(again.states, batch.states)


def test_cartpole_exploration_covers_the_track():
    batch = explore(dataclasses.replace(TASKS["CartPole-v1"], n_samples=2000), seed=1)
    lo, hi = TASKS["CartPole-v1"].explore_box()
    assert np.all(batch.states >= lo) and np.all(batch.states <= hi)
    assert batch.states[:, 0].min() < -2.0 and batch.states[:, 0].max() > 2.0
    assert np.all(batch.rewards == 1.0)  # CartPole-v1's own reward


def test_mountaincar_is_learned_and_beats_random():
    res = run_task(TASKS["MountainCar-v0"], quick=True)
    ours, rand, *anchors = res["results"]
    assert ours["success_rate"] >= 0.8 and rand["success_rate"] == 0.0
    assert ours["mean_return"] > rand["mean_return"] + 50
    assert res["protocol"]["gamma"] == 0.99 and "Fourier(order=7" in res["protocol"]["features"]
    # the anchors are run on request only: their rows say so
    assert [a["method"] for a in anchors] == ["MushroomRL LSPI", "MushroomRL LSPI (terminal features zeroed)",
                                             "FQI extra trees (Ernst et al. 2005)"]
    assert all("not requested" in a["skipped"] for a in anchors)


def test_main_prints_and_writes_json(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["--quick", "--tasks", "MountainCar-v0", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "MountainCar-v0" in text and "uniformly random actions" in text
    data = json.loads(out.read_text())
    assert data["tasks"][0]["task"] == "MountainCar-v0" and data["tasks"][0]["n_transitions"] == 30000
    with pytest.raises(SystemExit):
        main(["--tasks", "Pong-v5"])


@pytest.mark.slow
def test_every_standard_task_reaches_its_target():
    for name, protocol in TASKS.items():
        ours, rand, *_ = run_task(protocol)["results"]
        assert ours["success_rate"] >= 0.8, (name, ours)
        assert ours["mean_return"] > rand["mean_return"], (name, ours, rand)


@pytest.mark.parametrize("name", ["Pendulum-v1", "MountainCarContinuous-v0"])
def test_continuous_tasks_draw_actions_uniformly_in_the_box(name):
    import gymnasium as gym

    space = gym.make(name).action_space
    batch = explore(dataclasses.replace(TASKS[name], n_samples=2000), seed=0)
    assert batch.actions.shape == (2000, 1)
    assert batch.actions.min() >= space.low[0] and batch.actions.max() <= space.high[0]
    # uniform: about a tenth of the draws in each tenth of the range (independent route: the histogram)
    counts, _ = np.histogram(batch.actions, bins=10, range=(space.low[0], space.high[0]))
    assert counts.min() > 140 and counts.max() < 260
    lo, hi = TASKS[name].explore_box()
    if name == "Pendulum-v1":  # observations are (cos θ, sin θ, θ̇) of the drawn states
        np.testing.assert_allclose(np.hypot(batch.states[:, 0], batch.states[:, 1]), 1.0, rtol=1e-6)
        assert batch.states[:, 2].min() < -7 and batch.states[:, 2].max() > 7
    else:
        assert np.all(batch.states >= lo - 1e-12) and np.all(batch.states <= hi + 1e-12)


def test_protocol_json_states_the_continuous_protocol(tmp_path, monkeypatch, capsys):
    import cvxlspi_bench.tasks as tasks

    protocol = dataclasses.replace(TASKS["Pendulum-v1"], n_samples=400, max_iter=2, test_episodes=2, order=1)
    monkeypatch.setitem(tasks.TASKS, "Pendulum-v1", protocol)
    out = tmp_path / "p.json"
    assert main(["--tasks", "Pendulum-v1", "--out", str(out)]) == 0
    capsys.readouterr()
    task = json.loads(out.read_text())["tasks"][0]
    assert task["protocol"]["target_return"] == -250.0 and task["protocol"]["success"] == "return"
    assert "on [observation, action]; greedy over 41 actions" in task["protocol"]["features"]
    ours, rand, *anchors = task["results"]
    assert ours["mean_steps"] == rand["mean_steps"] == 200  # Pendulum never terminates
    assert len(anchors) == 3 and all("skipped" in a for a in anchors)


def test_anchors_skip_continuous_tasks_with_a_reason():
    import cvxlspi_bench.tasks as tasks

    batch = explore(dataclasses.replace(TASKS["Pendulum-v1"], n_samples=50), seed=0)
    rows = tasks._mushroom(TASKS["Pendulum-v1"], batch, 0, requested=True)
    assert [r["skipped"] for r in rows] == ["MushroomRL's LSPI has discrete actions only"] * 2
    assert "discrete tasks only" in tasks._fqi(TASKS["Pendulum-v1"], batch, 0, requested=True)["skipped"]
