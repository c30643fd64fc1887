"""The parts of the policy-iteration loop: the incremental evaluator against a fresh build,
the stop rule's one cycle detector, the default-solver rule, and hostile input (duck-typed
batches, saved models) with named errors.

Expected values come from a fresh build of the linear system (the reference route), from
hand-made policy sequences, and from models saved by the previous version of the code.
"""

from __future__ import annotations

import json
import pathlib
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

from cvxlspi.bases import ActionBlocks, GaussianRBF, Laplace, basis_from_dict, basis_to_dict
from cvxlspi.evaluation import EvaluationData, Evaluator
from cvxlspi.lqr import LQR
from cvxlspi.policy_iteration import LSPI, BatchPolicy, ConvergenceWarning, StopRule
from cvxlspi.transitions import Transitions

DATA = pathlib.Path(__file__).parent / "data"


def _blocks_batch(n=400, seed=0, double=True):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (n, 2))
    a = rng.integers(0, 3, n)
    s1 = s + 0.1 * rng.standard_normal((n, 2))
    s2 = s + 0.1 * rng.standard_normal((n, 2))
    return Transitions(s, a, -s[:, 0] ** 2, s1, np.abs(s1[:, 0]) > 0.95, np.zeros(n, bool),
                       next_states2=s2 if double else None, rewards2=-s[:, 0] ** 2 + 0.01 if double else None,
                       terminated2=np.abs(s2[:, 0]) > 0.95 if double else None)


def _rel(a, b):
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


@pytest.mark.parametrize("evaluation", ["lstdq", "brm", "brm-double"])
@pytest.mark.parametrize("scale", ["mean", "sum"])
def test_incremental_system_equals_fresh_build_discrete(evaluation, scale):
    t = _blocks_batch()
    basis = ActionBlocks(Laplace(4), 3).fit(np.concatenate([t.states, t.next_states, t.next_states2]))
    data = EvaluationData(t, basis, 0.95, scale=scale)
    inc = Evaluator(data, evaluation)
    ref = Evaluator(data, evaluation, incremental=False)
    rng = np.random.default_rng(1)
    n_sets = 2 if evaluation == "brm-double" else 1
    acts = [np.zeros(len(t), dtype=np.int64) for _ in range(n_sets)]
    shares = []
    for k in range(8):
        if k:  # change a random share of the rows (sometimes none, sometimes most)
            share = [0.0, 0.05, 0.3, 0.8][k % 4]
            for j in range(n_sets):
                rows = rng.random(len(t)) < share
                acts[j] = np.where(rows, rng.integers(0, 3, len(t)), acts[j])
        a, b = inc.system(acts), ref.system(acts)
        shares.append(inc.rows_updated)
        assert _rel(a.A, b.A) <= 1e-10 and _rel(a.b, b.b) <= 1e-10
        assert _rel(a.spice_weights, b.spice_weights) <= 1e-10
        assert a.n_clipped == b.n_clipped
    assert min(shares) < 0.5 and shares[0] == 1.0  # both routes were taken


def test_incremental_system_equals_fresh_build_continuous_grid():
    m = LQR.thesis_1d()
    rng = np.random.default_rng(2)
    s, a = 2 * rng.standard_normal((300, 1)), rng.standard_normal((300, 1))
    t = Transitions(s, a, m.reward(s, a), m.sample(s, a, rng), np.zeros(300, bool), np.zeros(300, bool))
    basis = GaussianRBF.grid(5, [-4, -3], [4, 3], state_dim=1).fit(np.vstack([s, t.next_states]), np.vstack([a, a]))
    data = EvaluationData(t, basis, 0.99)
    grid = np.linspace(-3, 3, 21)[:, None]
    inc, ref = Evaluator(data, "lstdq"), Evaluator(data, "lstdq", incremental=False)
    idx = np.zeros(300, dtype=np.int64)
    for _ in range(5):
        rows = rng.random(300) < 0.1
        idx = np.where(rows, rng.integers(0, 21, 300), idx)
        x, y = inc.system([grid[idx]]), ref.system([grid[idx]])
        assert _rel(x.A, y.A) <= 1e-10


def test_lspi_history_records_rows_updated_and_lam():
    t = _blocks_batch(double=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        m = LSPI(ActionBlocks(Laplace(3), 3), regularizer="ridge", lam=1e-3, max_iter=6).fit(t)
    assert m.history_[0].rows_updated == 1.0
    assert all(0.0 <= r.rows_updated <= 1.0 for r in m.history_)
    assert all(r.lam == 1e-3 for r in m.history_)


def test_default_solver_follows_the_regularizer():
    """Naming a regularizer is enough: solver="auto" is the default (it used to be "cd")."""
    m = LQR.thesis_1d()
    rng = np.random.default_rng(0)
    s, a = 2 * rng.standard_normal((500, 1)), rng.standard_normal((500, 1))
    t = SimpleNamespace(states=s, actions=a, rewards=m.reward(s, a), next_states=m.sample(s, a, rng))
    from cvxlspi.bases import Quadratic

    model = LSPI(Quadratic(1, 1), regularizer="ridge", lam=1e-6).fit(t)
    assert model.solutions_[0].solver == "closed-form"
    assert LSPI(Quadratic(1, 1)).solver == "auto"
    with pytest.raises(ValueError, match="does not support regularizer='ridge'.*solvers that do"):
        LSPI(Quadratic(1, 1), regularizer="ridge", lam=1e-6, solver="cd").fit(t)


# -- stop rule ----------------------------------------------------------------------------------
def _idx_policy(*idx):
    arrays = [np.asarray(i) for i in idx]
    return BatchPolicy(arrays, indices=arrays)


def test_stop_rule_one_cycle_detector_for_indices_and_gains():
    rule = StopRule(tol=1e-6, weight_tol=None, on_cycle="stop", discrete=True)
    p0, p1, p2 = _idx_policy([0, 0]), _idx_policy([1, 0]), _idx_policy([0, 1])
    assert rule(1, p1, p0, np.inf).reason is None
    assert rule(2, p2, p1, 1.0).reason is None
    c = rule(3, _idx_policy([1, 0]), p2, 1.0)
    assert (c.reason, c.cycle, c.changed) == ("cycle", 2, 1.0)
    # the same detector on gains (closed form), with the relative tolerance
    rule = StopRule(tol=1e-6, weight_tol=1e-12, on_cycle="continue", discrete=False)
    g = lambda K: BatchPolicy([np.array([[-K]])], gain=np.array([[K]]))  # noqa: E731
    rule(1, g(0.5), g(0.0), np.inf)
    rule(2, g(0.7), g(0.5), 1.0)
    c = rule(3, g(0.5 * (1 + 1e-8)), g(0.7), 1.0)
    assert c.cycle == 2 and c.reason is None and rule.cycle_detected
    assert rule(4, g(0.5), g(0.5), 0.0).reason == "policy-stable"


# -- hostile batches ------------------------------------------------------------------------------
def _duck(n=50, **over):
    m = LQR.thesis_1d()
    rng = np.random.default_rng(0)
    s, a = rng.standard_normal((n, 1)), rng.standard_normal((n, 1))
    d = dict(states=s, actions=a, rewards=m.reward(s, a), next_states=m.sample(s, a, rng))
    d.update(over)
    return SimpleNamespace(**d)


@pytest.mark.parametrize("over, exc, match", [
    (dict(terminated=np.array(["False"] * 50)), TypeError, "transitions.terminated must be a boolean array"),
    (dict(terminated=np.r_[[0.5, np.nan, 2.0], np.zeros(47)]), TypeError, "transitions.terminated"),
    (dict(truncated=np.full(50, 2)), TypeError, "transitions.truncated"),
    (dict(actions=np.full(50, 1.5), discrete=True), TypeError, "transitions.actions must be integer"),
    (dict(discrete="yes"), TypeError, "transitions.discrete must be a bool"),
    (dict(rewards=np.array(["1.0"] * 50)), TypeError, "transitions.rewards"),
    (dict(states=np.ones((50, 1)) * (1 + 1j)), TypeError, "transitions.states"),
])
def test_duck_typed_batches_are_validated_like_transitions(over, exc, match):
    from cvxlspi.bases import Quadratic

    with pytest.raises(exc, match=match):
        LSPI(Quadratic(1, 1), regularizer="none").fit(_duck(**over))


def test_duck_typed_discrete_false_reads_integer_actions_as_numbers():
    from cvxlspi.evaluation import BatchArrays

    b = BatchArrays.from_transitions(_duck(actions=np.arange(50).reshape(-1, 1), discrete=False))
    assert not b.discrete and b.actions.dtype == np.float64 and b.actions.shape == (50, 1)


# -- saved models ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["lspi_v1_quadratic.json", "lspi_v1_laplace_blocks.json"])
def test_models_saved_by_the_previous_version_still_load(name, tmp_path):
    m = LSPI.load(DATA / name)
    saved = json.loads((DATA / name).read_text())
    np.testing.assert_array_equal(m.weights_, np.asarray(saved["fitted"]["weights_"], dtype=float))
    assert len(m.history_) == saved["fitted"]["n_iter_"] and m.history_[0].rows_updated == 1.0
    m.save(tmp_path / "again.json")
    np.testing.assert_array_equal(LSPI.load(tmp_path / "again.json").weights_, m.weights_)


@pytest.mark.parametrize("edit, exc, match", [
    (lambda d: d["params"].update(gamma="abc"), TypeError, "saved model: gamma must be a real number"),
    (lambda d: d["params"].update(gamma=5.0), ValueError, r"saved model: gamma must be in \[0, 1\)"),
    (lambda d: d["params"].update(max_iter=-1), ValueError, "saved model: max_iter must be an int >= 1"),
    (lambda d: d["params"].update(solver=""), ValueError, "saved model: solver must be a non-empty solver name"),
    (lambda d: d["params"].update(solver=5), TypeError, "saved model: solver must be a registered name"),
    (lambda d: d["params"].update(regularizer="bogus"), ValueError, "saved model: regularizer must be one of"),
    (lambda d: d["params"].update(tol=float("nan")), ValueError, "saved model: tol"),
    (lambda d: d["params"].update(verbose="loud"), TypeError, "saved model: verbose must be a bool"),
    (lambda d: d.update(version=99), ValueError, "unsupported format version 99"),
    (lambda d: d.pop("version"), ValueError, "unsupported format version None"),
    (lambda d: d["fitted"].update(converged_="yes"), ValueError, "fitted.converged_ must be true or false"),
    (lambda d: d["params"]["basis"].update(type="ActionBlocks", n_actions=2,
                                           state_basis={"type": "ActionBlocks"}), ValueError, "ActionBlocks"),
])
def test_saved_model_parameters_are_validated_at_load_time(edit, exc, match):
    d = json.loads((DATA / "lspi_v1_quadratic.json").read_text())
    edit(d)
    with pytest.raises(exc, match=match):
        LSPI.from_dict(d)


def test_deeply_nested_saved_model_is_refused_without_recursion_error(tmp_path):
    d = json.loads((DATA / "lspi_v1_quadratic.json").read_text())
    deep = 1.0
    for _ in range(900):
        deep = [deep]
    d["fitted"]["weights_"] = deep
    with pytest.raises(ValueError, match="nested deeper than"):
        LSPI.from_dict(d)
    p = tmp_path / "deep.json"
    p.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(ValueError, match="not a saved cvxlspi.LSPI model"):
        LSPI.load(p)


def test_basis_registry_round_trip():
    b = ActionBlocks(Laplace(3), 2).fit(np.random.default_rng(0).uniform(-1, 1, (20, 2)))
    d = json.loads(json.dumps(basis_to_dict(b)))
    c = basis_from_dict(d)
    x = np.random.default_rng(1).uniform(-1, 1, (5, 2))
    np.testing.assert_array_equal(b(x, np.array([0, 1, 1, 0, 1])), c(x, np.array([0, 1, 1, 0, 1])))
    with pytest.raises(ValueError, match="unknown basis type"):
        basis_from_dict({"type": "Pickle"})


# -- files and LQR inputs ------------------------------------------------------------------------
def _saved_batch(tmp_path):
    rng = np.random.default_rng(0)
    n = 2000
    t = Transitions(rng.standard_normal((n, 2)), rng.integers(0, 2, n), rng.standard_normal(n),
                    rng.standard_normal((n, 2)), np.zeros(n, bool), np.zeros(n, bool))
    return t.save(tmp_path / "batch.npz")


def test_transitions_load_flipped_byte_is_a_value_error(tmp_path):
    path = _saved_batch(tmp_path)
    raw = bytearray(open(path, "rb").read())
    flipped = 0
    for pos in range(200, len(raw) - 200, max(1, len(raw) // 50)):  # bytes inside the members' data
        bad = bytearray(raw)
        bad[pos] ^= 0xFF
        p = tmp_path / f"bad{pos}.npz"
        p.write_bytes(bytes(bad))
        try:
            Transitions.load(p)
        except ValueError:
            flipped += 1
    assert flipped >= 1  # every corruption that is detected is a ValueError (never BadZipFile)


def test_transitions_load_truncated_member_is_reported_as_such(tmp_path):
    import zipfile

    path = _saved_batch(tmp_path)
    with zipfile.ZipFile(path) as z:
        members = {name: z.read(name) for name in z.namelist()}
    members["states.npy"] = members["states.npy"][: len(members["states.npy"]) // 2]
    p = tmp_path / "cut.npz"
    with zipfile.ZipFile(p, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    with pytest.raises(ValueError, match="'states' is truncated or corrupted"):
        Transitions.load(p)


@pytest.mark.parametrize("bad", [np.array([[1.0 + 2.0j]]), np.array([["1.0"]]),
                                 np.array(["2020-01-01"], dtype="datetime64[D]")])
def test_lqr_refuses_complex_string_and_date_inputs(bad):
    m = LQR.thesis_1d()
    with pytest.raises(TypeError, match="actions must be an array of real numbers"):
        m.reward(np.ones((1, 1)), bad)
    with pytest.raises(TypeError, match="states must be an array of real numbers"):
        m.sample(bad, np.ones((1, 1)), np.random.default_rng(0))


def test_one_quadratic_form_for_the_basis_and_the_lqr_oracle():
    from cvxlspi.bases import Quadratic, QuadraticForm

    m = LQR.thesis_1d()
    q = m.q_matrix(np.array([[0.3]]))
    assert isinstance(q, QuadraticForm) and q.sign == -1.0
    w = q.to_quadratic_weights()
    form = Quadratic(1, 1).quadratic_form(w)
    s, a = np.array([[0.7], [-1.2]]), np.array([[0.1], [2.0]])
    np.testing.assert_allclose(form(s, a), q(s, a), rtol=1e-12)
    np.testing.assert_allclose(form.H, -q.H, rtol=1e-12)


# -- chunked statistics (memory O(chunk * p + p^2)) and dask ---------------------------------------
def _gram_pieces(system):
    """(AᵀA, Aᵀb, bᵀb): what every regression on the pair (A, b) depends on."""
    return system.A.T @ system.A, system.A.T @ system.b, float(system.b @ system.b)


@pytest.mark.parametrize("evaluation", ["lstdq", "brm", "brm-double"])
def test_chunked_statistics_equal_the_in_memory_system(evaluation):
    t = _blocks_batch(n=500)
    basis = ActionBlocks(Laplace(4), 3).fit(np.concatenate([t.states, t.next_states, t.next_states2]))
    mem = EvaluationData(t, basis, 0.95)
    chk = EvaluationData(t, basis, 0.95, chunk_size=64)
    assert chk.Phi is None
    n_sets = 2 if evaluation == "brm-double" else 1
    rng = np.random.default_rng(3)
    acts = [rng.integers(0, 3, len(t)) for _ in range(n_sets)]
    ev_mem, ev_chk, ev_ref = Evaluator(mem, evaluation), Evaluator(chk, evaluation), \
        Evaluator(chk, evaluation, incremental=False)
    for k in range(4):
        if k:
            for j in range(n_sets):
                rows = rng.random(len(t)) < 0.2
                acts[j] = np.where(rows, rng.integers(0, 3, len(t)), acts[j])
        a, b, c = ev_mem.system(acts), ev_chk.system(acts), ev_ref.system(acts)
        for x, y in zip(_gram_pieces(a), _gram_pieces(b)):
            assert _rel(np.asarray(x), np.asarray(y)) <= 1e-9
        for x, y in zip(_gram_pieces(b), _gram_pieces(c)):  # incremental vs fresh, chunked
            assert _rel(np.asarray(x), np.asarray(y)) <= 1e-10
        np.testing.assert_allclose(a.spice_weights, b.spice_weights, rtol=1e-8)


def test_chunked_lspi_fit_matches_in_memory_fit():
    t = _blocks_batch(n=600, double=False)
    kw = dict(regularizer="ridge", lam=1e-3, max_iter=6, gamma=0.95)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        a = LSPI(ActionBlocks(Laplace(3), 3), **kw).fit(t)
        b = LSPI(ActionBlocks(Laplace(3), 3), chunk_size=50, **kw).fit(t)
    assert [r.changed for r in a.history_] == [r.changed for r in b.history_]
    np.testing.assert_allclose(b.weights_, a.weights_, rtol=1e-7, atol=1e-9)
    with pytest.raises(ValueError, match="chunk_size must be an int >= 1"):
        LSPI(ActionBlocks(Laplace(3), 3), chunk_size=0, **kw).fit(t)


def test_dask_statistics_on_a_local_cluster_equal_in_memory():
    distributed = pytest.importorskip("distributed")
    t = _blocks_batch(n=300)
    basis = ActionBlocks(Laplace(3), 3).fit(np.concatenate([t.states, t.next_states, t.next_states2]))
    acts = [np.random.default_rng(4).integers(0, 3, len(t))]
    mem = Evaluator(EvaluationData(t, basis, 0.95), "lstdq").system(acts)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        chk = Evaluator(EvaluationData(t, basis, 0.95, chunk_size=70), "lstdq", scheduler=client).system(acts)
    assert _rel(chk.A, mem.A) <= 1e-10 and _rel(chk.b, mem.b) <= 1e-10


def test_one_rollout_loop_lockstep_pool_equals_one_env_in_turn():
    from cvxlspi.envs.cartpole import CartPoleBalance
    from cvxlspi_reproduction.cartpole import rollouts
    from cvxlspi.policies import CallablePolicy, run_episodes

    def push(S):  # a deterministic feedback policy on [theta, theta_dot]
        return (S[:, 0] + 0.3 * S[:, 1] > 0).astype(np.int64)

    pool = run_episodes(push, [CartPoleBalance(max_episode_steps=60) for _ in range(3)], 7, seed=5, gamma=0.9)
    alone = CallablePolicy(push, discrete=True).evaluate(CartPoleBalance(max_episode_steps=60), 7, seed=5, gamma=0.9)
    for f in ("returns", "discounted_returns", "lengths", "terminated"):
        np.testing.assert_array_equal(getattr(pool, f), getattr(alone, f))
    np.testing.assert_array_equal(rollouts(push, 7, 60, 5), alone.lengths)
    # by hand, episode 0 with one env: the independent route
    env = CartPoleBalance(max_episode_steps=60)
    obs, _ = env.reset(seed=5)
    steps, done = 0, False
    while not done:
        obs, _, term, trunc, _ = env.step(int(push(np.asarray(obs)[None])[0]))
        steps, done = steps + 1, term or trunc
    assert alone.lengths[0] == steps


@pytest.mark.parametrize("kwargs, exc, match", [
    (dict(evaluation="LSTDQ"), ValueError, r"evaluation must be one of \['lstdq', 'brm', 'brm-double'\], got 'LSTDQ'"),
    (dict(evaluation=None), TypeError, "evaluation must be a string"),
    (dict(psd="bogus"), ValueError, r"psd must be one of \['clip', 'raise'\], got 'bogus'"),
    (dict(rebuild_share=float("nan")), ValueError, r"rebuild_share must be a finite number in \[0.0, 1.0\]"),
    (dict(rebuild_share=2.0), ValueError, r"rebuild_share must be a finite number in \[0.0, 1.0\]"),
    (dict(rebuild_share="half"), TypeError, "rebuild_share must be a real number"),
    (dict(incremental="yes"), TypeError, "incremental must be a bool"),
])
def test_evaluator_arguments_are_validated(kwargs, exc, match):
    t = _blocks_batch()
    basis = ActionBlocks(Laplace(4), 3).fit(np.concatenate([t.states, t.next_states]))
    data = EvaluationData(t, basis, 0.95)
    kwargs = {"evaluation": "lstdq", **kwargs}
    with pytest.raises(exc, match=match):
        Evaluator(data, kwargs.pop("evaluation"), **kwargs)
    with pytest.raises(TypeError, match="data must be an EvaluationData"):
        Evaluator(t, "lstdq")
