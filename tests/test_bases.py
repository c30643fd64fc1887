"""Tests of cvxlspi.bases.

Expected values come from independent routes: the docs/errata.md reference values, quadrature
(orthonormality), finite differences (Laplacian eigenfunctions), explicit per-feature loops
written here from the formulas, brute-force grid maximisation, and the exact LQR Q weights.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cvxlspi.bases import (
    ActionBlocks,
    Basis,
    GaussianRBF,
    Laplace,
    Polynomial,
    Quadratic,
    QuadraticForm,
)

RNG = np.random.default_rng(20240601)


def _data(n, ds, da, rng=RNG, scale=1.0):
    S = scale * rng.standard_normal((n, ds))
    A = scale * rng.standard_normal((n, da)) if da else None
    return S, A


# --------------------------------------------------------------------------- fixtures
def _continuous_bases():
    """(id, fitted basis, state_dim, action_dim) for every continuous (s, a) basis flavour."""
    out = []
    S, A = _data(60, 2, 1)
    out.append(("poly3-2+1", Polynomial(3).fit(S, A), 2, 1))
    out.append(("poly2-nc", Polynomial(2, constant=False, state_dim=1, action_dim=2), 1, 2))
    out.append(("rbf-uniform", GaussianRBF.uniform(15, [-2, -2, -1], [2, 2, 1], seed=0).fit(S, A), 2, 1))
    out.append(("rbf-grid-scalar", GaussianRBF.grid([3, 4], [-1, -2], [1, 2], width=0.7, state_dim=1), 1, 1))
    out.append(("laplace-2+1", Laplace(4).fit(S, A), 2, 1))
    out.append(("laplace-1+1-nc", Laplace(5, bounds=[3.0, 2.5], constant=False, action_dim=1), 1, 1))
    out.append(("quad-2+2", Quadratic(2, 2), 2, 2))
    out.append(("quad-1+1-nc", Quadratic(1, 1, constant=False), 1, 1))
    out.append(("laplace-state-only", Laplace(3).fit(S), 2, 0))
    out.append(("poly-state-only", Polynomial(3, action_dim=0, state_dim=2), 2, 0))
    return out


CONT = _continuous_bases()


def _discrete_bases():
    S = RNG.standard_normal((40, 2))
    return [
        ("blocks-laplace", ActionBlocks(Laplace(3), 3).fit(S, RNG.integers(0, 3, 40)), 2, 3),
        ("blocks-rbf", ActionBlocks(GaussianRBF.uniform(7, [-2, -2], [2, 2], seed=1), 2).fit(S), 2, 2),
        ("blocks-poly", ActionBlocks(Polynomial(2, state_dim=2), 4), 2, 4),
    ]


DISC = _discrete_bases()


# --------------------------------------------------------------------------- identity and q_grid
@pytest.mark.parametrize("name,basis,ds,da", CONT, ids=[c[0] for c in CONT])
@pytest.mark.filterwarnings("ignore:Laplace basis evaluated outside its bounds")  # random test data, algebra only
def test_identity_continuous(name, basis, ds, da):
    S, A = _data(33, ds, da)
    Phi = basis(S, A)
    assert Phi.shape == (33, basis.n_features) and Phi.dtype == np.float64
    prod = basis.state_factor(S) * (basis.action_factor(A) if da else basis.action_factor(None))
    np.testing.assert_allclose(Phi, prod, rtol=1e-12, atol=1e-14)
    assert len(basis.feature_names) == basis.n_features
    assert basis.state_dim == ds and basis.action_dim == da


@pytest.mark.parametrize("name,basis,ds,na", DISC, ids=[c[0] for c in DISC])
@pytest.mark.filterwarnings("ignore:Laplace basis evaluated outside its bounds")  # random test data, algebra only
def test_identity_discrete(name, basis, ds, na):
    S = RNG.standard_normal((25, ds))
    a = RNG.integers(0, na, 25)
    Phi = basis(S, a)
    np.testing.assert_array_equal(Phi, basis.state_factor(S) * basis.action_factor(a))
    assert basis.discrete and basis.n_actions == na


@pytest.mark.parametrize("name,basis,ds,da", [c for c in CONT if c[3] > 0], ids=[c[0] for c in CONT if c[3] > 0])
def test_q_grid_equals_naive(name, basis, ds, da):
    S, _ = _data(17, ds, da)
    Acts = RNG.standard_normal((9, da))
    w = RNG.standard_normal(basis.n_features)
    naive = np.column_stack([basis(S, np.repeat(Acts[j : j + 1], len(S), axis=0)) @ w for j in range(len(Acts))])
    np.testing.assert_allclose(basis.q_grid(w, S, Acts), naive, rtol=1e-11, atol=1e-11)
    # the generic separable route agrees with any specialised override (Laplace low-rank path)
    np.testing.assert_allclose(Basis.q_grid(basis, w, S, Acts), naive, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("name,basis,ds,na", DISC, ids=[c[0] for c in DISC])
@pytest.mark.filterwarnings("ignore:Laplace basis evaluated outside its bounds")  # random test data, algebra only
def test_q_grid_discrete(name, basis, ds, na):
    S = RNG.standard_normal((11, ds))
    w = RNG.standard_normal(basis.n_features)
    naive = np.column_stack([basis(S, np.full(11, j)) @ w for j in range(na)])
    np.testing.assert_allclose(basis.q_values(w, S), naive, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(basis.q_grid(w, S), naive, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Basis.q_grid(basis, w, S, np.arange(na)), naive, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(basis.q_grid(w, S, [na - 1, 0]), naive[:, [na - 1, 0]])


@settings(deadline=None, derandomize=True, max_examples=40)
@given(
    kind=st.sampled_from(["laplace", "rbf", "poly", "quad"]),
    ds=st.integers(1, 3),
    da=st.integers(0, 2),
    seed=st.integers(0, 2**16),
)
def test_identity_property(kind, ds, da, seed):
    rng = np.random.default_rng(seed)
    S, A = _data(8, ds, da, rng, scale=2.0)
    d = ds + da
    if kind == "laplace":
        basis = Laplace(int(rng.integers(1, 4)), constant=bool(rng.integers(2))).fit(S, A)
    elif kind == "rbf":
        basis = GaussianRBF(rng.uniform(-2, 2, (5, d)), width=rng.uniform(0.5, 2, d)).fit(S, A)
    elif kind == "poly":
        basis = Polynomial(int(rng.integers(1, 4))).fit(S, A)
    else:
        basis = Quadratic(ds, da)
    Af = basis.action_factor(A)
    np.testing.assert_allclose(basis(S, A), basis.state_factor(S) * Af, rtol=1e-12, atol=1e-14)


# --------------------------------------------------------------------------- Laplace
def test_laplace_errata_reference_values():
    # docs/errata.md reference values, "Laplace basis, L = [2, 3], M = 3, x = [0.3, -1.1], with constant"
    basis = Laplace(M=3, bounds=[2, 3], state_dim=1, action_dim=1)
    phi = basis(np.array([0.3]), np.array([-1.1]))[0]
    np.testing.assert_allclose(phi[:4], [1, 0.332925678, 0.36264864, 0.0620995327], rtol=1e-8)
    np.testing.assert_allclose(basis.eigenvalues[1:4], [0.8910059529, 1.7134729863, 3.0842513753], rtol=1e-9)
    assert basis.eigenvalues[0] == 0.0
    np.testing.assert_array_equal(basis.multi_indices[1:4], [[1, 1], [1, 2], [1, 3]])
    # the same input seen as a 2-d state (state-only basis) gives the same features
    phi2 = Laplace(3, bounds=[2, 3], action_dim=0)(np.array([[0.3, -1.1]]))[0]
    np.testing.assert_allclose(phi2, phi, rtol=1e-14)


def test_laplace_matches_explicit_formula():
    M, L = 3, np.array([1.5, 2.0, 0.7])
    basis = Laplace(M, bounds=L, state_dim=2)
    Z = RNG.uniform(-1, 1, (10, 3)) * L
    Phi = basis(Z[:, :2], Z[:, 2:])
    expected = [np.ones(10)]
    for k in itertools.product(range(1, M + 1), repeat=3):  # C order, last index fastest
        f = np.ones(10)
        for j in range(3):
            f = f * np.sin(np.pi * k[j] * (Z[:, j] + L[j]) / (2 * L[j])) / np.sqrt(L[j])
        expected.append(f)
    np.testing.assert_allclose(Phi, np.column_stack(expected), rtol=1e-12, atol=1e-14)
    lam = [sum((np.pi * k[j] / (2 * L[j])) ** 2 for j in range(3)) for k in itertools.product(range(1, M + 1), repeat=3)]
    np.testing.assert_allclose(basis.eigenvalues[1:], lam, rtol=1e-13)


def test_laplace_1d_orthonormal_dirichlet_and_eigen():
    L, M = 1.7, 8
    basis = Laplace(M, bounds=[L], constant=False, action_dim=0)
    x, wq = np.polynomial.legendre.leggauss(200)
    x, wq = L * x, L * wq
    Phi = basis(x)
    np.testing.assert_allclose(Phi.T @ (wq[:, None] * Phi), np.eye(M), atol=1e-12)
    np.testing.assert_allclose(basis(np.array([-L, L])), 0.0, atol=1e-13)
    # -phi'' = lambda phi by central finite differences
    xs = np.linspace(-L, L, 37)[1:-1]
    h = 1e-4
    d2 = (basis(xs + h) - 2 * basis(xs) + basis(xs - h)) / h**2
    lam = basis.eigenvalues
    np.testing.assert_allclose(-d2, basis(xs) * lam, atol=2e-5 * lam.max())
    np.testing.assert_allclose(lam, (np.pi * np.arange(1, M + 1) / (2 * L)) ** 2)


def test_laplace_2d_orthonormal_by_tensor_quadrature():
    L = np.array([1.0, 2.5])
    basis = Laplace(4, bounds=L, constant=False, state_dim=1, action_dim=1)
    g, wg = np.polynomial.legendre.leggauss(60)
    X, Y = np.meshgrid(L[0] * g, L[1] * g, indexing="ij")
    W = np.outer(L[0] * wg, L[1] * wg).ravel()
    Phi = basis(X.ravel(), Y.ravel())
    np.testing.assert_allclose(Phi.T @ (W[:, None] * Phi), np.eye(16), atol=1e-11)


def test_laplace_default_bounds_and_refit():
    S = np.array([[1.0, -4.0], [-2.0, 0.5], [0.3, 3.0]])
    A = np.array([0.2, -0.1, 0.05])
    basis = Laplace(2).fit(S, A)
    np.testing.assert_allclose(basis.bounds_, 1.1 * np.array([2.0, 4.0, 0.2]))
    assert basis.state_dim == 2 and basis.action_dim == 1 and basis.n_features == 9
    basis.fit(10 * S, 10 * A)
    np.testing.assert_allclose(basis.bounds_, 11 * np.array([2.0, 4.0, 0.2]))
    basis.fit(S)  # refit as state-only
    assert basis.action_dim == 0 and basis.n_features == 5


@pytest.mark.parametrize("M,count", [(5, 26), (10, 101), (20, 401), (30, 901)])
def test_laplace_counts_lqr(M, count):
    s, a = RNG.standard_normal(50), RNG.standard_normal(50)
    basis = Laplace(M).fit(s, a)
    assert basis.n_features == count
    assert basis(s, a).shape == (50, count)


@pytest.mark.parametrize("M,count", [(10, 202), (20, 802)])
def test_action_blocks_counts_cartpole(M, count):
    S = RNG.standard_normal((30, 2))
    a = RNG.integers(0, 2, 30)
    basis = ActionBlocks(Laplace(M), 2).fit(S, a)
    assert basis.n_features == count == 2 * (M**2 + 1)
    assert basis(S, a).shape == (30, count)


@pytest.mark.parametrize("n", [100, 200, 500])
def test_rbf_counts_lqr(n):
    basis = GaussianRBF.uniform(n, low=[-8, -4], high=[8, 4], seed=0, constant=False, state_dim=1)
    assert basis.n_features == n
    assert np.all(basis.centers >= [-8, -4]) and np.all(basis.centers <= [8, 4])
    assert GaussianRBF.uniform(n, [-8, -4], [8, 4], seed=0).n_features == n + 1


@pytest.mark.parametrize("n", [100, 200, 400])
def test_rbf_counts_cartpole(n):
    basis = ActionBlocks(GaussianRBF.uniform(n, [-0.3, -2], [0.3, 2], seed=3, constant=False), 2)
    assert basis.n_features == 2 * n


# --------------------------------------------------------------------------- RBF / Polynomial formulas
def test_rbf_explicit_formula_and_default_width():
    C = np.array([[0.0, 1.0], [2.0, -1.0], [1.0, 0.0]])
    basis = GaussianRBF(C, width=[0.5, 2.0], state_dim=1)
    z = np.array([[0.3, 0.4], [1.7, -0.2]])
    expected = np.ones((2, 4))
    for i in range(2):
        for j in range(3):
            expected[i, j + 1] = math.exp(-((z[i, 0] - C[j, 0]) ** 2) / (2 * 0.25) - (z[i, 1] - C[j, 1]) ** 2 / (2 * 4.0))
    np.testing.assert_allclose(basis(z[:, 0], z[:, 1]), expected, rtol=1e-13)
    # isotropic scalar width = thesis' exp(-|x - mu|^2 / l) with l = 2 width^2
    iso = GaussianRBF(C, width=0.8, constant=False, state_dim=2, action_dim=0)
    d2 = ((z[:, None, :] - C[None]) ** 2).sum(-1)
    np.testing.assert_allclose(iso(z), np.exp(-d2 / (2 * 0.8**2)), rtol=1e-13)
    # documented default width rules
    np.testing.assert_allclose(GaussianRBF(C).width, np.array([2.0, 2.0]) / 3 ** 0.5)
    np.testing.assert_allclose(GaussianRBF.uniform(100, [-8, -4], [8, 4]).width, [1.6, 0.8])
    g = GaussianRBF.grid([3, 5], [-1, 0], [1, 2])
    np.testing.assert_allclose(g.width, [1.0, 0.5])
    assert g.n_centers == 15
    np.testing.assert_allclose(g.centers[:2], [[-1, 0], [-1, 0.5]])


def test_rbf_uniform_seeded():
    a = GaussianRBF.uniform(20, [-8, -4], [8, 4], seed=7)
    b = GaussianRBF.uniform(20, [-8, -4], [8, 4], seed=7)
    c = GaussianRBF.uniform(20, [-8, -4], [8, 4], seed=8)
    np.testing.assert_array_equal(a.centers, b.centers)
    assert not np.array_equal(a.centers, c.centers)


def test_polynomial_monomial_set():
    # 1-D (state-only): exactly the powers of the thesis' eq. (3.32)
    x = np.array([0.5, -2.0, 3.0])
    P = Polynomial(3, action_dim=0, state_dim=1)
    np.testing.assert_allclose(P(x), np.column_stack([x**0, x, x**2, x**3]))
    assert P.feature_names == ["1", "s", "s^2", "s^3"]
    # (s, a): all monomials of total degree <= D, graded order
    s, a = RNG.standard_normal(6), RNG.standard_normal(6)
    P2 = Polynomial(2, state_dim=1, action_dim=1)
    np.testing.assert_allclose(P2(s, a), np.column_stack([np.ones(6), s, a, s * s, s * a, a * a]))
    assert P2.feature_names == ["1", "s", "a", "s^2", "s*a", "a^2"]
    # general d: count and values against an explicit enumeration
    Z = RNG.standard_normal((5, 4))
    P3 = Polynomial(3, constant=False, state_dim=3, action_dim=1)
    cols = [np.prod(Z[:, list(c)], axis=1) for deg in (1, 2, 3) for c in itertools.combinations_with_replacement(range(4), deg)]
    assert P3.n_features == math.comb(7, 3) - 1
    np.testing.assert_allclose(P3(Z[:, :3], Z[:, 3:]), np.column_stack(cols), rtol=1e-13)


# --------------------------------------------------------------------------- Quadratic
def test_quadratic_layout_1d():
    q = Quadratic(1, 1)
    assert q.feature_names == ["1", "s^2", "a^2", "s*a"]
    s, a = np.array([2.0, -1.0]), np.array([3.0, 0.5])
    np.testing.assert_allclose(q(s, a), np.column_stack([np.ones(2), s**2, a**2, s * a]))
    H, c = q.quadratic_form([1.0, 2.0, -3.0, 4.0])
    np.testing.assert_allclose(H, [[2.0, 2.0], [2.0, -3.0]])
    assert c == 1.0
    assert Quadratic(2, 1).n_features == 1 + 6 and Quadratic(3, 2, constant=False).n_features == 15


@pytest.mark.parametrize("ds,da,constant", [(1, 1, True), (2, 2, True), (3, 1, False), (2, 0, True)])
def test_quadratic_form_reproduces_features(ds, da, constant):
    q = Quadratic(ds, da, constant=constant)
    w = RNG.standard_normal(q.n_features)
    S, A = _data(20, ds, da)
    form = q.quadratic_form(w)
    assert isinstance(form, QuadraticForm)
    np.testing.assert_allclose(form.H, form.H.T)
    Z = S if A is None else np.hstack([S, A])
    direct = np.einsum("ni,ij,nj->n", Z, form.H, Z) + form.c
    np.testing.assert_allclose(direct, q(S, A) @ w, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(form(S, A), direct, rtol=1e-13)


def test_greedy_gain_exact_lqr_weights():
    # docs/errata.md reference Q weights (1, s^2, a^2, sa) at L = 0: greedy step is the first PI iterate
    q = Quadratic(1, 1)
    K = q.greedy_gain([-4.9974760222, -5.0479555780, -5.9974760222, -8.9954568400])
    assert K.shape == (1, 1)
    np.testing.assert_allclose(K[0, 0], 0.74993687, rtol=1e-7)
    # at L*, the greedy gain is L* itself (fixed point)
    K = q.greedy_gain([-1.4668264646, -2.1881294364, -2.4668264646, -2.6402876363])
    np.testing.assert_allclose(K[0, 0], 0.5351587706, rtol=1e-8)


@pytest.mark.parametrize("ds,da", [(1, 1), (2, 1), (2, 2)])
def test_greedy_gain_brute_force(ds, da):
    rng = np.random.default_rng(ds * 10 + da)
    q = Quadratic(ds, da)
    d = ds + da
    # random weights with a negative definite action block: build H, read off w
    M = rng.standard_normal((d, d))
    H = (M + M.T) / 2
    G = rng.standard_normal((da, da))
    H[ds:, ds:] = -(G @ G.T + 0.5 * np.eye(da))
    w = [0.3] + [H[i, i] for i in range(d)] + [2 * H[i, j] for i, j in itertools.combinations(range(d), 2)]
    K = q.greedy_gain(w)
    assert K.shape == (da, ds)
    grid_1d = np.linspace(-6, 6, 601 if da == 1 else 121)
    grid = np.stack(np.meshgrid(*[grid_1d] * da, indexing="ij"), -1).reshape(-1, da)
    S = rng.uniform(-1, 1, (5, ds))
    Qg = q.q_grid(w, S, grid)
    best = grid[Qg.argmax(axis=1)]
    step = grid_1d[1] - grid_1d[0]
    np.testing.assert_allclose(best, -S @ K.T, atol=step)


def test_greedy_gain_refuses_nonnegative_action_curvature():
    q = Quadratic(1, 1)
    with pytest.raises(ValueError, match=r"greedy step undefined.*a\^2 weight w must be < 0, got 0\.5"):
        q.greedy_gain([-1.0, -2.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="greedy step undefined"):
        q.greedy_gain([-1.0, -2.0, 0.0, 1.0])
    q2 = Quadratic(1, 2)
    # H_aa = [[-1, 1.5], [1.5, -1]] is indefinite
    with pytest.raises(ValueError, match="largest eigenvalue is 0.5"):
        q2.greedy_gain([0, -1, -1, -1, 0, 0, 3.0])
    with pytest.raises(ValueError, match="state-only"):
        Quadratic(2, 0).greedy_gain(np.zeros(4))


# --------------------------------------------------------------------------- ActionBlocks
def test_action_blocks_layout():
    psi = Polynomial(2, state_dim=1)  # (1, s, s^2)
    basis = ActionBlocks(psi, 3)
    s = np.array([2.0, -1.0, 0.5, 3.0])
    a = np.array([0, 2, 1, 2])
    Phi = basis(s, a)
    assert Phi.shape == (4, 9) and basis.n_state_features == 3
    for i in range(4):
        for b in range(3):
            block = Phi[i, 3 * b : 3 * b + 3]
            expected = [1, s[i], s[i] ** 2] if b == a[i] else [0, 0, 0]
            np.testing.assert_array_equal(block, expected)
    np.testing.assert_array_equal(basis.state_features(s), np.column_stack([np.ones(4), s, s**2]))
    assert basis.feature_names[:4] == ["[a=0] 1", "[a=0] s", "[a=0] s^2", "[a=1] 1"]
    assert basis.state_dim == 1 and basis.action_dim == 1
    # float actions holding integers and (n, 1) columns are accepted
    np.testing.assert_array_equal(basis(s, a.astype(float)[:, None]), Phi)


def test_action_blocks_copies_and_fits_state_basis():
    lap = Laplace(3)
    blocks = ActionBlocks(lap, 2)
    assert not hasattr(lap, "state_dim_")  # the user's object is not mutated
    S = RNG.standard_normal((20, 2))
    blocks.fit(S, RNG.integers(0, 2, 20))
    np.testing.assert_allclose(blocks.state_basis.bounds_, 1.1 * np.abs(S).max(axis=0))
    assert repr(blocks).startswith("ActionBlocks(Laplace(M=3, bounds=[") and repr(blocks).endswith("[20 features]")


# --------------------------------------------------------------------------- input conventions / repr
def test_one_dimensional_inputs_reshaped():
    q = Quadratic(1, 1)
    np.testing.assert_array_equal(q(np.array([1.0, 2.0]), np.array([3.0, 4.0])), q([[1.0], [2.0]], [[3.0], [4.0]]))
    assert q(np.zeros((0, 1)), np.zeros((0, 1))).shape == (0, 4)


def test_repr():
    s, a = np.array([4.0, -1.0]), np.array([1.0, -3.0])
    assert repr(Laplace(M=20, bounds=[4.4, 3.3], state_dim=1)).startswith("Laplace(M=20, bounds=[4.4, 3.3], constant=True")
    assert repr(Laplace(M=20).fit(s, a)) == "Laplace(M=20, bounds=[4.4, 3.3], constant=True) [401 features]"
    assert repr(Laplace(M=20)) == "Laplace(M=20, bounds=None, constant=True) [unfitted]"
    assert repr(Quadratic(1, 1)) == "Quadratic(state_dim=1, action_dim=1, constant=True) [4 features]"
    assert "n_centers=5" in repr(GaussianRBF(np.zeros((5, 2))))


# --------------------------------------------------------------------------- bad input
def test_bad_parameters():
    with pytest.raises(ValueError, match=r"M must be an int >= 1, got 0"):
        Laplace(0)
    with pytest.raises(TypeError, match=r"M must be an int, got float 2.5"):
        Laplace(2.5)
    with pytest.raises(ValueError, match=r"bounds must be > 0, got -1.0"):
        Laplace(3, bounds=[2.0, -1.0])
    with pytest.raises(ValueError, match=r"width must be > 0, got -0.5"):
        GaussianRBF(np.zeros((3, 2)), width=-0.5)
    with pytest.raises(ValueError, match=r"width must be > 0, got 0.0"):
        GaussianRBF(np.zeros((3, 2)), width=[1.0, 0.0])
    with pytest.raises(ValueError, match=r"width must have length 2, got length 3"):
        GaussianRBF(np.zeros((3, 2)), width=[1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"centers must be finite, got nan"):
        GaussianRBF(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match=r"high must be > low in every dimension, got low\[1\]=4.0, high\[1\]=4.0"):
        GaussianRBF.uniform(10, [-8, 4], [8, 4])
    with pytest.raises(ValueError, match=r"n_centers must be an int >= 1, got 0"):
        GaussianRBF.uniform(0, [-8, -4], [8, 4])
    with pytest.raises(ValueError, match=r"degree must be an int >= 0, got -1"):
        Polynomial(-1)
    with pytest.raises(ValueError, match=r"state_dim \+ action_dim must equal the input dimension 2"):
        Laplace(3, bounds=[1, 1], state_dim=2, action_dim=1)
    with pytest.raises(ValueError, match=r"n_actions must be an int >= 1, got 0"):
        ActionBlocks(Laplace(3), 0)
    with pytest.raises(TypeError, match=r"state_basis must be a Basis"):
        ActionBlocks(np.sin, 2)
    with pytest.raises(ValueError, match=r"state_basis must be a state-only basis \(action_dim=0\)"):
        ActionBlocks(Quadratic(1, 1), 2)
    with pytest.raises(TypeError, match=r"constant must be a bool"):
        Laplace(3, constant=1)


def test_bad_inputs():
    q = Quadratic(2, 1)
    with pytest.raises(ValueError, match=r"states must have 2 columns \(state_dim\), got shape \(4, 3\)"):
        q(np.zeros((4, 3)), np.zeros((4, 1)))
    with pytest.raises(ValueError, match=r"states must have shape \(n, 2\) \(state_dim\), got shape \(4,\)"):
        q(np.zeros(4), np.zeros(4))
    with pytest.raises(ValueError, match=r"actions must have 4 rows, got shape \(3, 1\)"):
        q(np.zeros((4, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"actions must be an array of shape \(n, 1\) \(action_dim\), got None"):
        q(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"states must be finite, got nan at index \(1, 0\)"):
        q(np.array([[0.0, 0.0], [np.nan, 1.0]]), np.zeros((2, 1)))
    with pytest.raises(ValueError, match=r"actions must be finite, got inf"):
        q.state_factor(np.zeros((2, 2))), q.action_factor(np.array([[np.inf]]))
    with pytest.raises(ValueError, match=r"w must have length 7, got length 6"):
        q.q_grid(np.zeros(6), np.zeros((2, 2)), np.zeros((3, 1)))
    with pytest.raises(TypeError, match=r"states must be an array of real numbers, got dtype <U1"):
        q(np.array([["a", "b"]]), np.zeros((1, 1)))
    state_only = Laplace(3, bounds=[1.0], action_dim=0)
    with pytest.raises(ValueError, match=r"actions must be None for a state-only basis \(action_dim=0\)"):
        state_only(np.zeros(3), np.zeros(3))


def test_unfitted_and_fit_errors():
    with pytest.raises(ValueError, match=r"is not fitted: bounds=None are set from the data; call fit"):
        Laplace(3, state_dim=1, action_dim=1)(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match=r"is not fitted: state_dim/action_dim are unknown"):
        Laplace(3, bounds=[1.0, 2.0])(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match=r"n_features is unknown"):
        _ = Polynomial(2).n_features
    with pytest.raises(ValueError, match=r"states must have at least one row, got shape \(0, 1\)"):
        Laplace(3).fit(np.zeros((0, 1)), np.zeros((0, 1)))
    with pytest.raises(ValueError, match=r"input column 1 of \[states, actions\] is identically 0"):
        Laplace(3).fit(np.ones(4), np.zeros(4))
    with pytest.raises(ValueError, match=r"states and actions must have 2 columns in total.*got state_dim=2 \+ action_dim=1"):
        Laplace(3, bounds=[1.0, 1.0]).fit(np.ones((4, 2)), np.ones(4))
    with pytest.raises(ValueError, match=r"actions must have 2 columns \(action_dim\), got shape \(4, 1\)"):
        Polynomial(2, action_dim=2).fit(np.ones((4, 2)), np.ones((4, 1)))
    blocks = ActionBlocks(Laplace(2), 2).fit(np.ones((4, 2)))
    with pytest.raises(ValueError, match=r"actions must be in \[0, 2\) \(n_actions=2\), got 2"):
        blocks(np.ones((2, 2)), [0, 2])
    with pytest.raises(ValueError, match=r"actions must be integer action indices, got 0.5"):
        blocks(np.ones((2, 2)), [0, 0.5])
    with pytest.raises(ValueError, match=r"actions must have 2 entries \(one per state\), got shape \(3,\)"):
        blocks(np.ones((2, 2)), [0, 1, 1])


# --------------------------------------------------------------------------- review fixes
@pytest.mark.parametrize("ds,da,constant", [(1, 1, True), (2, 2, True), (3, 1, False), (2, 0, True)])
def test_weights_from_q_round_trips(ds, da, constant):
    q = Quadratic(ds, da, constant=constant)
    # weights -> quadratic_form -> weights
    w = RNG.standard_normal(q.n_features)
    form = q.quadratic_form(w)
    np.testing.assert_allclose(q.weights_from_q(form.H, form.c), w, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(q.weights_from_q(form), w, rtol=1e-14, atol=1e-14)
    # (H, c) -> weights -> features: phi(s, a) @ w == z^T H z + c, also for a non-symmetric H
    d = ds + da
    H = RNG.standard_normal((d, d))
    c = 1.7 if constant else 0.0
    w2 = q.weights_from_q(H, c)
    S, A = _data(15, ds, da)
    Z = S if A is None else np.hstack([S, A])
    np.testing.assert_allclose(q(S, A) @ w2, np.einsum("ni,ij,nj->n", Z, H, Z) + c, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(q.quadratic_form(w2).H, (H + H.T) / 2, rtol=1e-14, atol=1e-15)


def test_weights_from_q_errors():
    q = Quadratic(1, 1)
    with pytest.raises(ValueError, match=r"H must have 2 columns"):
        q.weights_from_q(np.eye(3), 0.0)
    with pytest.raises(ValueError, match="H must be finite"):
        q.weights_from_q([[np.nan, 0.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="c must be a finite real number"):
        q.weights_from_q(np.eye(2), np.inf)
    with pytest.raises(ValueError, match="c must be 0 for a Quadratic basis without constant"):
        Quadratic(1, 1, constant=False).weights_from_q(np.eye(2), 1.0)


def test_laplace_warns_outside_bounds_once_per_call():
    import warnings

    lap = Laplace(5, bounds=[2.0, 1.0], state_dim=1)
    inside_s, inside_a = np.linspace(-2, 2, 9), np.linspace(-1, 1, 9)
    w = RNG.standard_normal(lap.n_features)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # in-range data are silent, including the exact bounds
        lap(inside_s, inside_a)
        lap.q_grid(w, inside_s, inside_a)
        lap.state_factor(inside_s), lap.action_factor(inside_a)
        ActionBlocks(Laplace(4, bounds=[2.0]), 2)(inside_s, np.zeros(9, dtype=int))
    # the sines are periodic (period 4L): a = 0.3 - 4 gives the same features as a = 0.3
    L1 = np.array([1.0])
    np.testing.assert_allclose(lap._khatri_rao(np.array([[0.3 - 4.0]]), L1), lap._khatri_rao(np.array([[0.3]]), L1), atol=1e-12)
    grid = np.linspace(-3, 3, 61)  # action grid beyond the action bound L = 1
    with pytest.warns(UserWarning, match=r"input column 1 .* > L = 1") as rec:
        lap.q_grid(w, inside_s, grid)
    assert len(rec) == 1
    with pytest.warns(UserWarning, match=r"input column 0 .* > L = 2") as rec:
        lap.q_grid(w, 3 * inside_s, grid)  # states and actions outside: still one warning
    assert len(rec) == 1
    with pytest.warns(UserWarning, match="outside its bounds") as rec:
        lap(inside_s, 2 * inside_a)
    assert len(rec) == 1
    with pytest.warns(UserWarning, match="outside its bounds"):
        ActionBlocks(Laplace(4, bounds=[2.0]), 2).q_values(np.zeros(10), [5.0])
    # fitted bounds: the batch itself never warns
    S, A = _data(200, 2, 1)
    fitted = Laplace(3).fit(S, A)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fitted(S, A)


def test_action_blocks_repr_hides_inner_action_dim():
    r = repr(ActionBlocks(Laplace(M=10, bounds=[1.0, 2.0]), 2))
    assert r == "ActionBlocks(Laplace(M=10, bounds=[1, 2], constant=True), n_actions=2) [202 features]"
    assert "action_dim" not in repr(ActionBlocks(Polynomial(2, state_dim=2), 3))
    assert "state_dim=2" in repr(ActionBlocks(Polynomial(2, state_dim=2), 3))
    assert repr(ActionBlocks(Laplace(M=10), 2)) == "ActionBlocks(Laplace(M=10, bounds=None, constant=True), n_actions=2) [unfitted]"


@pytest.mark.parametrize("basis", [Quadratic(1, 1), Polynomial(2, state_dim=1, action_dim=1)])
def test_features_that_overflow_are_a_named_error(basis):
    with np.errstate(over="ignore"), pytest.raises(ValueError, match=r"features of the states \(and actions\) overflow: row 1"):
        basis(np.array([[1.0], [1e160]]), np.ones((2, 1)))
