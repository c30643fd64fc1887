"""LSPI on dask (scheduler=), on shards (Transitions.from_shards) and with parallel λ candidates (n_jobs=).

Every expected value is the serial in-memory fit of the same batch.
"""

import copy
import warnings

import numpy as np
import pytest

from cvxlspi import LSPI, Transitions
from cvxlspi.bases import ActionBlocks, Laplace
from cvxlspi.policy_iteration import ConvergenceWarning
from cvxlspi.transitions import ShardedTransitions

distributed = pytest.importorskip("distributed")


def _batch(n=600, seed=0, double=False):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (n, 2))
    a = rng.integers(0, 3, n)
    s1 = s + 0.1 * rng.standard_normal((n, 2)) + 0.05 * (a[:, None] - 1)
    s2 = s + 0.1 * rng.standard_normal((n, 2)) + 0.05 * (a[:, None] - 1)
    return Transitions(s, a, -s[:, 0] ** 2, s1, np.abs(s1[:, 0]) > 0.95, np.zeros(n, bool),
                       next_states2=s2 if double else None, rewards2=-s[:, 0] ** 2 if double else None,
                       terminated2=np.abs(s2[:, 0]) > 0.95 if double else None)


def _fit(t, **kw):
    # select="last": shards have no batch model, so the in-memory fit returns its last iterate too
    kw = {"gamma": 0.95, "regularizer": "ridge", "lam": 1e-3, "max_iter": 6, "select": "last", **kw}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return LSPI(ActionBlocks(Laplace(3), 3), **kw).fit(t)


def _shards(t, tmp_path, sizes):
    paths, start = [], 0
    for i, k in enumerate(sizes):
        paths.append(t[start: start + k].save(tmp_path / f"shard{i}.npz"))
        start += k
    assert start == len(t)
    return Transitions.from_shards(paths)


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) \
            as cluster, distributed.Client(cluster) as c:
        yield c


def _same_fit(a, b, tol):
    assert [r.changed for r in a.history_] == [r.changed for r in b.history_]
    scale = np.abs(a.weights_).max()
    assert np.abs(b.weights_ - a.weights_).max() <= tol * scale


@pytest.mark.parametrize("evaluation", ["lstdq", "brm"])
def test_lspi_on_a_local_cluster_equals_the_in_memory_fit(client, evaluation):
    t = _batch(n=400)
    kw = {"evaluation": evaluation, "terminal": "bootstrap"} if evaluation == "brm" else {}
    ref = _fit(t, chunk_size=None, **kw)
    local = _fit(t, chunk_size=100, **kw)
    on_dask = _fit(t, chunk_size=100, scheduler=client, **kw)
    assert on_dask.chunk_size_ == 100
    _same_fit(local, on_dask, 1e-10)  # the same statistics, summed by a tree of tasks
    if evaluation == "lstdq":
        _same_fit(ref, on_dask, 1e-10)
        assert ref.brm_route_ is None and on_dask.brm_route_ is None
    else:  # BRM chunked goes through the Gram CᵀC, which the fit says
        _same_fit(ref, on_dask, 1e-7)
        assert (ref.brm_route_, on_dask.brm_route_) == ("rows", "gram")


def test_auto_chunks_with_a_scheduler_name_and_matches_in_memory():
    t = _batch(n=400)
    ref = _fit(t)
    threads = _fit(t, scheduler="sync")
    assert ref.chunk_size_ is None and threads.chunk_size_ == 50  # 400 rows in SCHEDULER_PARTS = 8 parts
    _same_fit(ref, threads, 1e-10)


def test_sharded_batch_on_workers_equals_the_in_memory_fit(client, tmp_path):
    t = _batch(n=700)
    shards = _shards(t, tmp_path, [250, 200, 250])
    assert isinstance(shards, ShardedTransitions) and len(shards) == 700 and shards.n_shards == 3
    ref = _fit(t)
    on_disk = _fit(shards, chunk_size=64)  # shards read here, one after another
    on_dask = _fit(shards, chunk_size=64, scheduler=client)  # shards read by the workers
    np.testing.assert_array_equal(on_disk.basis_.state_basis.bounds_, ref.basis_.state_basis.bounds_)
    _same_fit(ref, on_disk, 1e-10)
    _same_fit(ref, on_dask, 1e-10)
    assert ref.predict(t.states).tolist() == on_dask.predict(t.states).tolist()


def test_sharded_brm_double_equals_in_memory(tmp_path):
    t = _batch(n=500, double=True)
    kw = {"evaluation": "brm-double", "max_iter": 4}
    ref = _fit(t, chunk_size=60, **kw)
    on_disk = _fit(_shards(t, tmp_path, [300, 200]), chunk_size=60, **kw)
    _same_fit(ref, on_disk, 1e-9)


def test_shards_refuse_what_needs_the_batch_in_memory(tmp_path):
    shards = _shards(_batch(n=300), tmp_path, [150, 150])
    with pytest.raises(ValueError, match="lam='auto' scores policies in a model of the whole batch"):
        _fit(shards, lam="auto")
    with pytest.raises(ValueError, match="chunk_size must be 'auto' or an int for a ShardedTransitions .* got None"):
        _fit(shards, chunk_size=None)
    with pytest.raises(ValueError, match="select='model-return'"):
        _fit(shards, select="model-return")


def test_select_auto_is_last_for_shards(tmp_path):
    t = _batch(n=300)
    shards = _shards(t, tmp_path, [150, 150])
    auto, last = _fit(shards, select="auto", chunk_size=64), _fit(shards, select="last", chunk_size=64)
    np.testing.assert_array_equal(auto.weights_, last.weights_)
    assert auto.selected_iteration_ == last.selected_iteration_


def test_from_shards_reads_headers_and_names_bad_shards(tmp_path):
    t = _batch(n=100)
    good = t[:50].save(tmp_path / "a.npz")
    cont = Transitions(t.states[:10], t.states[:10, :1], t.rewards[:10], t.next_states[:10],
                       np.zeros(10, bool), np.zeros(10, bool)).save(tmp_path / "c.npz")
    with pytest.raises(ValueError, match="shard 1 .* has layout"):
        Transitions.from_shards([good, cont])
    with pytest.raises(ValueError, match="at least one .npz shard, got an empty list"):
        Transitions.from_shards([])
    with pytest.raises(TypeError, match="paths must be a list of .npz shard paths"):
        Transitions.from_shards(good)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        Transitions.from_shards([tmp_path / "missing.npz"])
    (tmp_path / "x.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not an .npz archive"):
        Transitions.from_shards([tmp_path / "x.npz"])
    s = Transitions.from_shards([good, good])
    assert s.lengths.tolist() == [50, 50] and s.discrete and s.state_dim == 2
    np.testing.assert_array_equal(s.shard(1).states, t.states[:50])


def _same_search(serial, parallel, tol):
    assert parallel.lam_search_.lam == serial.lam_search_.lam
    np.testing.assert_array_equal(parallel.lam_search_.n_iter, serial.lam_search_.n_iter)
    np.testing.assert_allclose(parallel.lam_search_.scores, serial.lam_search_.scores, rtol=tol)
    assert np.abs(parallel.weights_ - serial.weights_).max() <= tol * np.abs(serial.weights_).max()


@pytest.mark.parametrize("backend", ["threading", pytest.param("loky", marks=pytest.mark.slow)])
def test_parallel_lam_candidates_equal_the_serial_search(backend, monkeypatch):
    from cvxlspi import lam_selection

    monkeypatch.setattr(lam_selection, "N_JOBS_BACKEND", backend)
    t = _batch(n=300)
    seen = {1: [], 2: []}
    kw = {"lam": "auto", "max_iter": 3}
    serial = _fit(t, n_jobs=1, callback=seen[1].append, **kw)
    parallel = _fit(t, n_jobs=2, callback=seen[2].append, **kw)
    _same_search(serial, parallel, 1e-12)
    # every run's records reach the callback, in the grid's order
    assert [(r.lam, r.iteration) for r in seen[2]] == [(r.lam, r.iteration) for r in seen[1]]
    with warnings.catch_warnings(record=True) as rec:  # the kept run's warnings only, not one per λ
        warnings.simplefilter("always")
        m = LSPI(ActionBlocks(Laplace(3), 3), gamma=0.95, max_iter=1, n_jobs=2).fit(t)
    assert m.stop_reason_ == "max_iter" and sum(issubclass(w.category, ConvergenceWarning) for w in rec) == 1


def test_parallel_lam_candidates_with_a_scheduler_equal_the_serial_search():
    t = _batch(n=200)
    kw = {"lam": "auto", "max_iter": 2, "chunk_size": 100}
    serial = _fit(t, **kw)
    threads = _fit(t, scheduler="sync", n_jobs=2, **kw)  # threads here submit the tasks
    _same_search(serial, threads, 1e-10)


@pytest.mark.slow
def test_parallel_lam_candidates_on_a_cluster_equal_the_serial_search(client):
    t = _batch(n=400)
    serial = _fit(t, lam="auto", max_iter=4, chunk_size=80)
    on_dask = _fit(t, lam="auto", max_iter=4, chunk_size=80, scheduler=client, n_jobs=2)
    _same_search(serial, on_dask, 1e-10)


def test_scheduler_and_n_jobs_are_validated_by_name():
    t = _batch(n=100)
    with pytest.raises(TypeError, match="scheduler must be None, a distributed.Client or a dask scheduler name"):
        _fit(t, scheduler=3)
    with pytest.raises(ValueError, match="scheduler='sync' needs the chunked route .* got chunk_size=None"):
        _fit(t, scheduler="sync", chunk_size=None)
    with pytest.raises(ValueError, match="scheduler must be a dask scheduler name"):
        _fit(t, scheduler=" ")
    with pytest.raises(ValueError, match="n_jobs must be an int >= 1 or -1 .* got int 0"):
        _fit(t, n_jobs=0)
    with pytest.raises(TypeError, match="n_jobs must be an int >= 1 or -1 .* got float 2.0"):
        _fit(t, n_jobs=2.0)
    with pytest.raises(ValueError, match="lam='cv' needs the in-memory features, but scheduler='sync'"):
        _fit(t, lam="cv", scheduler="sync")


def test_a_model_fitted_on_a_cluster_saves_no_client_and_clones_sharing_it(client, tmp_path):
    t = _batch(n=300)
    m = _fit(t, chunk_size=100, scheduler=client, n_jobs=2, max_iter=2)
    assert m.get_params()["scheduler"] is client
    d = m.to_dict()
    assert d["params"]["scheduler"] is None and d["params"]["n_jobs"] == 2
    m.save(tmp_path / "m.json")
    back = LSPI.load(tmp_path / "m.json")
    assert back.scheduler is None and back.n_jobs == 2
    np.testing.assert_array_equal(back.weights_, m.weights_)
    c = m.__sklearn_clone__()  # what sklearn.base.clone calls (scikit-learn is not a test dependency)
    assert c.scheduler is client and not hasattr(c, "weights_") and c.basis is not m.basis
    assert c.set_params(scheduler=None).scheduler is None and m.scheduler is client
    with pytest.raises(TypeError):  # why clone shares it: a Client cannot be deep-copied
        copy.deepcopy(client)
