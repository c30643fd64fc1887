"""`cvxlspi bench control`: the protocol's smoke run writes the two figures per setting as JSON."""

import json

import numpy as np
import pytest

from cvxlspi_bench import control as bc


def test_quick_run_writes_json(tmp_path):
    out = tmp_path / "control.json"
    assert bc.main(["--quick", "--n-datasets", "1", "--settings", "defaults,ridge-cv", "--out", str(out),
                    "--role", "held-out: a smoke run"]) == 0
    d = json.loads(out.read_text())
    assert d["benchmark"] == "control" and d["protocol"]["n_datasets"] == 1
    assert d["role"] == "held-out: a smoke run"  # what the seeds were for, written by the run itself
    names = [s["setting"] for s in d["settings"]]
    assert names == ["defaults", "ridge-cv", "mushroomrl-lspi", "mushroomrl-lspi-zeroed-terminal", "fqi-extra-trees"]
    assert all("not requested" in s["skipped"] for s in d["settings"][2:])  # the anchors run on request only
    for s in d["settings"][:2]:
        steps = np.array(s["runs"][0]["steps"])
        assert steps.shape == (3,) and 1 <= steps.min() and steps.max() <= 100
        assert s["share_episodes_at_limit"] == pytest.approx(np.mean(steps >= 100))
        assert s["datasets_at_limit"] == int(np.median(steps) >= 100)
        assert s["median_of_medians"] == pytest.approx(np.median(steps)) and s["data_seeds"] == [90001]
        lo, hi = s["share_datasets_wilson95"]
        assert 0.0 <= lo <= s["share_datasets_at_limit"] <= hi <= 1.0
    lams = d["settings"][1]["runs"][0]["lam"]
    assert lams is not None and all(v > 0 for v in lams)  # the chosen λ of every iteration


def test_unknown_setting_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit):
        bc.main(["--quick", "--settings", "nope", "--out", str(tmp_path / "x.json")])
    with pytest.raises(SystemExit):
        bc.main(["--quick", "--anchor-datasets", "0", "--out", str(tmp_path / "x.json")])
    assert "--anchor-datasets must be >= 1, got 0" in capsys.readouterr().err


def test_tied_average_refits_the_tied_runs():
    import warnings

    from cvxlspi import LSPI

    protocol = bc.ControlProtocol.quick()
    data = bc.control_dataset(protocol.n_episodes, protocol.data_seed)
    model = bc._fit({}, data, protocol, protocol.M)
    w, tied = bc.tied_average(model, data, protocol, protocol.M, {})
    s = model.lam_search_
    # independent route: the tie rule read off the search, and each tied λ fitted on its own
    expected = [float(lam) for lam, sc in zip(s.lams, s.scores) if sc >= s.scores.max() - s.std_errors[list(s.lams).index(lam)]]
    assert tied == expected and s.lam in tied
    W = []
    for lam in tied:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            W.append(LSPI(bc.make_basis(protocol.M), gamma=protocol.gamma, max_iter=protocol.max_iter, lam=lam).fit(data).weights_)
    np.testing.assert_allclose(w, np.mean(W, axis=0), rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="tied-average needs lam='auto'"):
        bc.tied_average(bc._fit({"lam": 1e-4}, data, protocol, protocol.M), data, protocol, protocol.M, {})


def test_test_episodes_are_seeded():
    a = bc.test_episodes(lambda s: (s[:, 1] > 0).astype(int), 3, 50, seed=5)
    b = bc.test_episodes(lambda s: (s[:, 1] > 0).astype(int), 3, 50, seed=5)
    assert np.array_equal(a, b) and a.max() <= 50


@pytest.mark.parametrize("k, n", [(9, 10), (0, 10), (10, 10), (22, 30), (27, 30)])
def test_wilson_interval_matches_scipy(k, n):
    stats = pytest.importorskip("scipy.stats")
    ref = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")  # independent route
    assert bc.wilson_interval(k, n) == pytest.approx((ref.low, ref.high), abs=1e-12)


def test_targets_and_figures_judge_the_defaults_row():
    from cvxlspi_bench.control import targets_and_figures

    def row(name, k, n, episodes, p10=500.0):
        return {"setting": name, "datasets_at_limit": k, "n_datasets": n, "share_datasets_at_limit": k / n,
                "share_episodes_at_limit": episodes, "p10_of_medians": p10}

    out = targets_and_figures([row("defaults", 27, 30, 0.91, 455.0), row("mushroomrl-lspi", 1, 30, 0.1),
                               row("fqi-extra-trees", 27, 30, 0.95), {"setting": "x", "skipped": "why"}])
    assert out["figures"] == {"defaults_share_datasets_at_limit_min": 0.9, "defaults_share_episodes_at_limit_min": 0.91,
                              "defaults_p10_of_medians_min": 455.0, "defaults_ahead_of_every_anchor": False}
    # an anchor run on fewer data sets does not count; no anchor at all: not measured
    assert targets_and_figures([row("defaults", 20, 30, 0.7), row("fqi-extra-trees", 10, 10, 1.0)])["figures"][
        "defaults_ahead_of_every_anchor"] is None
    assert targets_and_figures([row("none", 1, 2, 0.5)]) == {}


def test_choose_tie_rules_on_a_known_table():
    from cvxlspi.model_selection import choose_lambda, select_iterate

    base = np.random.default_rng(0).normal(size=50)
    e = 2.0 * (-1.0) ** np.arange(50)  # paired-difference noise: one standard error is 0.29

    def r(m, noisy=False):  # per-start returns of mean m, paired with every other run by the shared base
        return base - base.mean() + m + (e if noisy else 0.0)

    # λ runs in grid order (decreasing λ); the reference (default λ) is position 2
    returns = [[r(0.0), r(9.9, True)],                 # 0: the largest λ, its last iterate tied with the best
               [r(1.0), r(2.0)],                       # 1
               [r(3.0), r(10.1, True), r(10.0)],       # 2: the reference, the best last iterate; iterate 1 the best
               [r(10.2, True), r(0.0)]]                # 3: its first iterate the best of all pairs
    movable = [True, True, True, True]
    last = [x[-1] for x in returns]
    j = choose_lambda(last, 2)
    _, it, _ = select_iterate("model-return", [np.zeros(1)] * len(returns[j]), [], "max_iter", None, returns[j])
    assert bc.choose_tie("defaults", returns, movable, 2) == (j, it - 1) == (2, 2)
    assert bc.choose_tie("argmax", returns, movable, 2) == (2, 1)
    assert bc.choose_tie("larger-lam", returns, movable, 2) == (0, 1)
    assert bc.choose_tie("larger-lam-best-iter", returns, movable, 2) == (0, 1)
    assert bc.choose_tie("joint-argmax", returns, movable, 2) == (3, 0)
    assert bc.choose_tie("joint", returns, movable, 2) == (2, 2)  # tied with (3, 0): λ nearest the reference, latest
    assert bc.choose_tie("argmax", returns, [True, True, False, True], 2) == (2, 2)  # a converged run keeps its last
    with pytest.raises(ValueError, match="tie must be one of"):
        bc.choose_tie("nope", returns, movable, 2)


def test_tie_defaults_reproduces_the_fit():
    protocol = bc.ControlProtocol.quick()
    res = bc.run_tie_setting("tie-defaults", "defaults", protocol)  # raises unless it keeps the fit's (λ, iterate)
    t = bc.tie_table(protocol.data_seed, protocol, protocol.M)
    assert [len(x) for x in t["returns"]] == t["n_iter"] and len(t["lams"]) == 8
    assert all(run["same_as_defaults"] for run in res["runs"])
