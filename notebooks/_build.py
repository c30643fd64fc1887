"""Generate the example notebooks from the cell lists below (outputs stripped).

Each notebook is a list of ``("md", text)`` / ``("code", source)`` cells, so the
notebooks can be reviewed as plain Python and regenerated after an edit:

    python notebooks/_build.py            # rewrite every notebook
    python notebooks/_build.py --check    # exit 1 if a committed notebook differs

The notebooks are executed by ``tests/test_notebooks.py``; each ends with assertions on
its headline result. They do not write files.
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat

HERE = Path(__file__).resolve().parent

KERNELSPEC = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}

# --------------------------------------------------------------------------------------------
NB01 = [
    ("md", r"""
# 1 — The 1-D discounted LQR with the exact quadratic basis

The example of thesis §6.1 (docs/errata.md item 23): $s' = 0.9\,s + a + w$, $\operatorname{Var} w = 0.01$,
reward $r = -(s^2 + a^2)$, discount $\gamma = 0.99$, linear policies $a = -Ks$.

1. The exact oracle `cvxlspi.lqr.LQR`: value $V_K(s) = -(P s^2 + c)$, Q-function (thesis 5.24),
   optimal gain $K^*$ — checked against python-control (`control.dare` on $(\sqrt\gamma A, \sqrt\gamma B)$).
2. LSPI (LSTD-Q evaluation) with the exact basis $(1, s^2, a^2, sa)$ on 2000 random transitions
   converges to $K^*$, like exact (Hewer) policy iteration.
3. BRPI (Bellman-residual evaluation) is **biased** under stochastic transitions: it converges to
   $\approx 0.5471$, not $K^* = 0.5352$ (docs/errata.md items 5, 24). Drawing a second, independent next state
   per $(s, a)$ (*double sampling*, `evaluation="brm-double"`) removes the bias.
"""),
    ("code", r"""
import warnings

import control
import matplotlib.pyplot as plt
import numpy as np

from cvxlspi.bases import Quadratic
from cvxlspi.envs import LQREnv
from cvxlspi.lqr import LQR
from cvxlspi.policy_iteration import LSPI, ConvergenceWarning
from cvxlspi.transitions import Transitions, collect
"""),
    ("md", r"""
## The oracle

`LQR.thesis_1d()` is the model above. `optimal_value()` solves the discounted Riccati equation;
`q_matrix(K)` gives $Q_K(s, a) = -([s; a]^\top H [s; a] + c)$.
"""),
    ("code", r"""
m = LQR.thesis_1d()
opt = m.optimal_value()
K_star = m.optimal_gain()
q_star = m.q_matrix(K_star)
print(m)
print(f"K* = {K_star[0, 0]:.10f}   P* = {opt.P[0, 0]:.10f}   c* = {opt.c:.10f}")
print("H (Q-function of K*) =\n", q_star.H)
print("Q-weights on (1, s², a², sa):", q_star.to_quadratic_weights())
"""),
    ("md", r"""
**Independent check with python-control.** The discounted problem is the standard DARE for the
scaled pair $(\sqrt\gamma A, \sqrt\gamma B)$; `control.dare` returns $(X, \text{eigenvalues}, G)$
with $G = K^*$. The value of a fixed gain solves a Lyapunov equation (`control.dlyap`, note the
transpose, docs/errata.md item 18).
"""),
    ("code", r"""
sg = np.sqrt(m.gamma)
X, eig, G = control.dare(sg * m.A, sg * m.B, m.Q, m.R)
P_lyap = control.dlyap(sg * (m.A - m.B @ K_star).T, m.Q + K_star.T @ m.R @ K_star)
print(f"python-control: K* = {G[0, 0]:.10f}, P* = {X[0, 0]:.10f}, P(K*) by dlyap = {P_lyap[0, 0]:.10f}")
print(f"|K*_cvxlspi - K*_control| = {abs(K_star - G).max():.2e}")
assert abs(K_star - G).max() < 1e-9
assert abs(opt.P - X).max() < 1e-9 and abs(opt.P - P_lyap).max() < 1e-9

exact_pi = m.policy_iteration(0.0, n_iter=6).gains[:, 0, 0]
print("exact policy iteration from K0 = 0:", np.round(exact_pi, 8))
"""),
    ("md", r"""
## Data, and LSPI / BRPI / double-sampled BRM

Ten data sets, each one trajectory of 2000 steps with random actions $a \sim \mathcal N(0, 1)$
(the thesis' protocol). `double_sample=True` also records a second independent next state
(`next_states2`), needed only by `"brm-double"`. The exact basis makes the greedy step a closed
form, $K = w_{sa} / (2 w_{a^2})$ (docs/errata.md item 24), and `LSPI.history_` records the gain per iteration.
"""),
    ("code", r"""
N_SETS, MAX_ITER = 10, 8
datasets = [collect(LQREnv(), n_steps=2000, seed=i, double_sample=True) for i in range(N_SETS)]
print(datasets[0].summary())


def gains_per_iteration(t, evaluation):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model = LSPI(Quadratic(1, 1), gamma=m.gamma, evaluation=evaluation, regularizer="none",
                     solver="closed-form", max_iter=MAX_ITER).fit(t)
    g = [rec.gain[0, 0] for rec in model.history_]
    return np.array(g + [g[-1]] * (MAX_ITER - len(g)))  # a converged run keeps its gain


gains = {ev: np.array([gains_per_iteration(t, ev) for t in datasets]) for ev in ("lstdq", "brm", "brm-double")}
final = {ev: G[:, -1] for ev, G in gains.items()}
for ev, g in final.items():
    print(f"{ev:>10}: final K mean {g.mean():.4f} ± {g.std(ddof=1) / np.sqrt(N_SETS):.4f} (s.e.),"
          f" bias {g.mean() - K_star[0, 0]:+.4f}")
"""),
    ("code", r"""
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
it = np.arange(MAX_ITER + 1)
colors = {"lstdq": "C0", "brm": "C3", "brm-double": "C2"}
labels = {"lstdq": "LSPI (LSTD-Q)", "brm": "BRPI (Bellman residual)", "brm-double": "BRM, double sampling"}
for ax, ylim, title in [(axes[0], (-0.03, 0.8), "gain per iteration (10 data sets)"),
                        (axes[1], (0.525, 0.575), "zoom: the fixed points")]:
    ax.plot(it[:len(exact_pi)], exact_pi, "k--", marker="x", label="exact policy iteration")
    for ev, G in gains.items():
        curves = np.hstack([np.zeros((N_SETS, 1)), G])  # iteration 0: K0 = 0
        for c in curves:
            ax.plot(it, c, color=colors[ev], alpha=0.15, lw=0.8)
        ax.plot(it, curves.mean(axis=0), color=colors[ev], marker="o", ms=3, label=labels[ev])
    ax.axhline(K_star[0, 0], color="k", lw=0.8, label=f"K* = {K_star[0, 0]:.4f}")
    ax.axhline(0.5471032, color="C3", lw=0.8, ls=":", label="BRPI population limit 0.5471")
    ax.set(xlabel="iteration", ylabel="gain K", ylim=ylim, title=title)
axes[1].legend(fontsize=8)
fig.tight_layout()
"""),
    ("md", r"""
## BRPI's bias is not a small-sample effect

With many samples the sample Bellman residual converges to the model residual **plus**
$\gamma^2 E[\operatorname{Var}(\phi(s', \pi(s')) \mid s, a)]$ (docs/errata.md item 5), so BRPI's fixed point
stays at $\approx 0.5471$ however much data we have, while double sampling converges to $K^*$.
Here: 200 000 transitions with $s$ drawn from the stationary distribution of the data-collecting
trajectory, $s \sim \mathcal N(0, 1.01/0.19)$.
"""),
    ("code", r"""
rng = np.random.default_rng(0)
N = 200_000
s = rng.normal(0.0, np.sqrt(1.01 / 0.19), (N, 1))
a = rng.normal(0.0, 1.0, (N, 1))
big = Transitions(s, a, m.reward(s, a), m.sample(s, a, rng), np.zeros(N, bool), np.zeros(N, bool),
                  next_states2=m.sample(s, a, rng))
big_gain = {}
for ev in ("brm", "brm-double"):
    model = LSPI(Quadratic(1, 1), gamma=m.gamma, evaluation=ev, regularizer="none", solver="closed-form",
                 max_iter=20, tol=1e-10).fit(big)
    big_gain[ev] = model.gain_[0, 0]
    print(f"{ev:>10}, N = {N}: K = {big_gain[ev]:.4f}")
"""),
    ("md", "## Headline checks"),
    ("code", r"""
k = K_star[0, 0]
# LSPI with the exact basis reaches K* on every data set
assert np.all(np.abs(final["lstdq"] - k) < 5e-3), final["lstdq"]
# BRPI is biased upwards by a clear margin (population limit 0.5471, docs/errata.md item 24)
assert final["brm"].mean() - k > 0.008, final["brm"].mean()
assert abs(big_gain["brm"] - 0.5471032) < 2e-3 and big_gain["brm"] - k > 0.008
# double sampling removes the bias
assert abs(final["brm-double"].mean() - k) < abs(final["brm"].mean() - k)
assert abs(big_gain["brm-double"] - k) < 2e-3
print("all checks passed")
"""),
]

# --------------------------------------------------------------------------------------------
NB02 = [
    ("md", r"""
# 2 — Regularization: RBF and Laplace bases on the LQR

The same LQR as notebook 1, but with generic bases that do not contain the true Q-function, as in
thesis §6.1.2: Gaussian RBFs on $z = [s, a]$ (101 features) and Laplace eigenfunctions with
$M = 10$ (101 features). The greedy step searches the 201-point action grid on $[-3, 3]$.

Each policy-evaluation step is a convex regression on $(A, b)$ (`cvxlspi.evaluation`). We compare

| regularizer | objective | parameter |
|---|---|---|
| `"none"` | $\lVert b - Aw\rVert^2$ | — |
| `"ridge"` | $\lVert b - Aw\rVert^2 + \lambda\lVert w\rVert^2$ | λ |
| `"sqrt-lasso"` | $\lVert b - Aw\rVert + \lambda\lVert w\rVert_1$ | λ |
| `"wsqrt-lasso"` | $\lVert b - Aw\rVert + \sum_i \lambda_i \lvert w_i\rvert$, $\lambda_i = \lVert a_i\rVert/\sqrt n$ | none (SPICE weights, docs/errata.md item 8) |

The learned greedy policy is compared with the optimal $a = -K^* s$ on $s \in [-4, 4]$.
"""),
    ("code", r"""
import warnings

import matplotlib.pyplot as plt
import numpy as np

import solvers
from cvxlspi.bases import GaussianRBF, Laplace
from cvxlspi.envs import LQREnv
from cvxlspi.evaluation import build_problem
from cvxlspi.lqr import LQR
from cvxlspi.policies import LinearPolicy
from cvxlspi.policy_iteration import LSPI, ConvergenceWarning
from cvxlspi.transitions import collect

m = LQR.thesis_1d()
K_star = m.optimal_gain()[0, 0]
t = collect(LQREnv(), n_steps=2000, seed=0)   # one trajectory, a ~ N(0, 1)
S_GRID = np.linspace(-4, 4, 81)[:, None]
"""),
    ("md", r"""
## Learned policy vs optimal, per basis and regularizer

LSPI (LSTD-Q) with the RBF basis and BRPI (Bellman residual) with the Laplace basis — the pairings
of the thesis' Fig. 6.3 and 6.4. `solver="auto"` picks the closed form for none/ridge and
coordinate descent (`"cd"`) for the L1 kinds. Policy iteration with a grid greedy step may not
settle within `max_iter` (it can chatter between nearby policies); as in the thesis we keep the
last iterate (`select="last"`; the default, `"auto"`, keeps the iterate whose policy earns most in
a linear model of the batch).
"""),
    ("code", r"""
BASES = {
    "RBF (LSPI)": (GaussianRBF.uniform(100, low=[-8, -4], high=[8, 4], seed=0), "lstdq"),
    "Laplace M=10 (BRPI)": (Laplace(M=10), "brm"),
}
REGULARIZERS = [("none", None), ("ridge", 1e-3), ("sqrt-lasso", 1e-3), ("wsqrt-lasso", None)]

models, rows = {}, []
for bname, (basis, evaluation) in BASES.items():
    for reg, lam in REGULARIZERS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            model = LSPI(basis, gamma=m.gamma, evaluation=evaluation, regularizer=reg, lam=lam,
                         solver="auto", max_iter=10, select="last").fit(t)
        err = model.predict(S_GRID)[:, 0] + K_star * S_GRID[:, 0]
        models[bname, reg] = model
        rows.append((bname, reg, np.sqrt(np.mean(err ** 2)), np.abs(err).max(),
                     int(np.sum(model.weights_ != 0)), model.n_features_, model.n_iter_))

print(f"{'basis':<20} {'regularizer':<12} {'rms err':>8} {'max err':>8} {'nonzeros':>9} {'iters':>6}")
for bname, reg, rms, mx, nnz, p, nit in rows:
    print(f"{bname:<20} {reg:<12} {rms:8.3f} {mx:8.3f} {nnz:>5}/{p:<3} {nit:>6}")
"""),
    ("code", r"""
fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
for ax, bname in zip(axes, BASES):
    ax.plot(S_GRID, -K_star * S_GRID, "k", lw=2.5, label="optimal $-K^*s$")
    for reg, _ in REGULARIZERS:
        ax.plot(S_GRID, models[bname, reg].predict(S_GRID), label=reg)
    ax.set(title=bname, xlabel="state s", ylim=(-3.2, 3.2))
    ax.legend(fontsize=8)
axes[0].set_ylabel("greedy action a(s)")
fig.tight_layout()
"""),
    ("md", r"""
On this data set the Laplace/BRPI fits with an L1 penalty follow $-K^*s$ closely, while the
unregularized and ridge fits jump to the edges of the action grid. None of the RBF/LSPI fits is
close (sqrt-LASSO is the least bad): a single 2000-step data set and 100 random centers are a hard
setting for the LSTD-Q fixed point, which is not a regression. Notebook 1 shows what LSPI does
when the basis contains the true Q-function.
"""),
    ("code", r"""
fig, axes = plt.subplots(1, 2, figsize=(11, 3.2))
for ax, bname in zip(axes, BASES):
    for reg in ("none", "wsqrt-lasso"):
        w = models[bname, reg].weights_
        ax.semilogy(np.abs(w) + 1e-16, ".", label=f"{reg}: {np.sum(w != 0)} nonzeros")
    ax.set(title=f"|w|, {bname}", xlabel="feature index", ylim=(1e-17, None))
    ax.legend(fontsize=8)
fig.tight_layout()
"""),
    ("md", r"""
## A regularization path over λ (warm started) vs the hyper-parameter-free weighted sqrt-LASSO

One evaluation problem — the Bellman residual of the optimal policy $a = -K^*s$ in the Laplace
basis — built with `build_problem` and solved for a decreasing sequence of λ, each solve warm
started at the previous solution (`solvers.solve(..., warm_start=prev.w)`). Above
$\lambda_{\max} = \lVert A^\top b\rVert_\infty / \lVert b\rVert$ the solution is $w = 0$.
"""),
    ("code", r"""
basis = Laplace(M=10).fit(np.concatenate([t.states, t.next_states]), np.concatenate([t.actions, t.actions]))
policy = LinearPolicy(K_star)
p_ls = build_problem(t, basis, policy, m.gamma, "brm")                    # the least-squares problem
A, b = p_ls.A, p_ls.b
lam_max = np.max(np.abs(A.T @ b)) / np.linalg.norm(b)
lams = lam_max * np.logspace(0, -3, 16)

path, prev = [], None
for lam in lams:
    sol = solvers.solve(solvers.SqrtLasso(A, b, lam=lam), solver="cd",
                        warm_start=None if prev is None else prev.w)
    path.append(sol)
    prev = sol
cold = [solvers.solve(solvers.SqrtLasso(A, b, lam=lam), solver="cd") for lam in lams]
nnz = np.array([np.sum(s.w != 0) for s in path])
warm_iters, cold_iters = sum(s.iterations for s in path), sum(s.iterations for s in cold)
print("nonzeros along the path:", nnz.tolist())
print(f"CD sweeps: warm-started path {warm_iters}, cold starts {cold_iters}")

# the weighted sqrt-LASSO: no λ to choose
p_w = build_problem(t, basis, policy, m.gamma, "brm", regularizer="wsqrt-lasso")
w_cd = solvers.solve(p_w, solver="cd")
w_ref = solvers.solve(p_w, solver="clarabel")
rel = abs(w_cd.objective - w_ref.objective) / w_ref.objective
print(f"wsqrt-lasso: cd objective {w_cd.objective:.12g}, Clarabel {w_ref.objective:.12g} (rel. diff {rel:.1e});"
      f" exact zeros: {np.sum(w_cd.w == 0)}/{p_w.p}; certificate (duality gap) {w_cd.gap:.1e}")
"""),
    ("code", r"""
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.6))
W = np.array([s.w for s in path])
ax1.semilogx(lams, W, lw=0.8)
ax1.set(xlabel="λ", ylabel="$w_i$", title="sqrt-LASSO path (warm-started CD)")
ax1.invert_xaxis()
ax2.semilogx(lams, nnz, "o-", label="sqrt-LASSO(λ)")
ax2.axhline(np.sum(w_cd.w != 0), color="C3", ls="--", label="weighted sqrt-LASSO (no λ)")
ax2.set(xlabel="λ", ylabel="nonzeros of w", title="sparsity")
ax2.invert_xaxis()
ax2.legend(fontsize=8)
fig.tight_layout()
"""),
    ("md", "## Headline checks"),
    ("code", r"""
from scipy.stats import spearmanr

# sparsity increases with λ along the path (rank correlation), w = 0 at λ_max
assert nnz[0] == 0 and nnz[-1] > 50
assert spearmanr(lams, nnz).statistic < -0.95
# warm starts save coordinate-descent sweeps
assert warm_iters < cold_iters
# the hyper-parameter-free solution is sparse and CD matches Clarabel
assert np.sum(w_cd.w == 0) >= 20
assert rel < 1e-8
# the learned policies: regularized BRPI-Laplace stays close to a = -K* s, unregularized does not
err = {(bn, reg): rms for bn, reg, rms, *_ in rows}
assert err["Laplace M=10 (BRPI)", "wsqrt-lasso"] < 0.5
assert err["Laplace M=10 (BRPI)", "wsqrt-lasso"] < 0.5 * err["Laplace M=10 (BRPI)", "none"]
assert err["RBF (LSPI)", "sqrt-lasso"] < 0.5 * err["RBF (LSPI)", "none"]
print("all checks passed")
"""),
]

# --------------------------------------------------------------------------------------------
NB03 = [
    ("md", r"""
# 3 — Cart-Pole balancing and the Lagoudakis & Parr pendulum

**Cart-Pole** (`cvxlspi/CartPoleBalance-v0`, thesis §6.2): gymnasium's CartPole dynamics, observation
$[\theta, \dot\theta]$, reward $-\theta^2$, actions {0: push left, 1: push right}, failure at
$|\theta| > 12°$ or $|x| > 2.4$, success = 200 steps (docs/errata.md item 25). We collect 200 episodes of a random
policy, fit LSPI and BRPI with the basis `ActionBlocks(Laplace(M=10), 2)` (2 × 101 = 202 features:
one block of Laplace functions of the state per action), and roll out the greedy policy.

Choices the thesis leaves open (docs/errata.md item 26), made explicit here:

* **γ = 0.95** (the LSPI paper's value).
* **Terminal handling.** `terminal="zero"` (default, gymnasium's convention): a *terminated*
  transition does not bootstrap, $Q(\text{terminal}) = 0$. With rewards $-\theta^2 \le 0$ this makes
  falling look *better* than living on, which BRPI exploits. `terminal="bootstrap"` bootstraps every
  transition and removes that incentive. *Truncated* transitions (time limit) always bootstrap.
"""),
    ("code", r"""
import warnings

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np

import cvxlspi  # noqa: F401  (registers the cvxlspi/* environments)
from cvxlspi.bases import ActionBlocks, Laplace
from cvxlspi.policies import RandomPolicy
from cvxlspi.policy_iteration import LSPI, ConvergenceWarning
from cvxlspi.transitions import collect

CARTPOLE = "cvxlspi/CartPoleBalance-v0"
data = collect(CARTPOLE, n_episodes=200, seed=0)
print(data.summary())
"""),
    ("code", r"""
def fit(transitions, n_actions, M, evaluation, terminal="zero", gamma=0.95):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # discrete policies may chatter; keep the last
        return LSPI(ActionBlocks(Laplace(M=M), n_actions), gamma=gamma, evaluation=evaluation,
                    terminal=terminal, regularizer="none", solver="closed-form", max_iter=20).fit(transitions)


random_cp = RandomPolicy(2, seed=0).evaluate(CARTPOLE, n_episodes=20, seed=1000)
results, cp_models = {}, {}
for evaluation in ("lstdq", "brm"):
    for terminal in ("zero", "bootstrap"):
        model = fit(data, 2, 10, evaluation, terminal)
        cp_models[evaluation, terminal] = model
        results[evaluation, terminal] = model.evaluate(CARTPOLE, n_episodes=20, seed=1000)

print(f"random policy: {random_cp.mean_length:.1f} steps balanced (20 episodes)")
for (ev, term), res in results.items():
    name = "LSPI" if ev == "lstdq" else "BRPI"
    print(f"{name} terminal={term:<9}: {res.mean_length:6.1f} steps, {int(res.terminated.sum())}/20 episodes failed")
"""),
    ("md", r"""
A rollout by hand, recording $\theta(t)$: `policy.act(obs)` gives the action for one observation.
"""),
    ("code", r"""
def rollout_theta(policy, env_id, seed, max_steps=None):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    thetas = [obs[0]]
    for _ in range(max_steps or 10**9):
        obs, _, terminated, truncated, _ = env.step(policy.act(obs))
        thetas.append(obs[0])
        if terminated or truncated:
            break
    env.close()
    return np.array(thetas)


best = cp_models["lstdq", "zero"].policy()
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw={"width_ratios": [2, 1]})
dt = 0.02  # CartPole time step
for label, pol in [("LSPI (greedy)", best), ("random", RandomPolicy(2, seed=1))]:
    th = rollout_theta(pol, CARTPOLE, seed=1000)
    ax1.plot(np.arange(len(th)) * dt, np.degrees(th), label=f"{label}: {len(th) - 1} steps")
ax1.axhline(12, color="k", lw=0.6, ls=":")
ax1.axhline(-12, color="k", lw=0.6, ls=":")
ax1.set(xlabel="time (s)", ylabel="θ (degrees)", title="Cart-Pole: pole angle")
ax1.legend(fontsize=8)
names = ["random"] + [f"{'LSPI' if ev == 'lstdq' else 'BRPI'}\n{term}" for ev, term in results]
means = [random_cp.mean_length] + [r.mean_length for r in results.values()]
ax2.bar(names, means, color=["gray", "C0", "C0", "C3", "C3"])
ax2.axhline(200, color="k", lw=0.6, ls=":")
ax2.set(ylabel="mean steps balanced (20 episodes)", title="steps balanced")
ax2.tick_params(axis="x", labelsize=8)
fig.tight_layout()
"""),
    ("md", r"""
## The Lagoudakis & Parr inverted pendulum

`cvxlspi/InvertedPendulum-v0` (LSPI paper, §9.1): state $(\theta, \dot\theta)$, three noisy forces
(−50, 0, +50 N plus $U(-10, 10)$ N noise), reward −1 on falling ($|\theta| > \pi/2$) and 0 otherwise,
γ = 0.95. Training data: 1000 episodes of the random policy, which fall after ≈ 9 steps. Basis:
`ActionBlocks(Laplace(M=5), 3)` (3 × 26 features). We cap evaluation episodes at 1000 steps (100 s);
Lagoudakis & Parr use 3000.
"""),
    ("code", r"""
PENDULUM = "cvxlspi/InvertedPendulum-v0"
pdata = collect(PENDULUM, n_episodes=1000, seed=0)
print(pdata.summary())
random_pd = RandomPolicy(3, seed=0).evaluate(PENDULUM, n_episodes=20, seed=1000)
pd_models = {ev: fit(pdata, 3, 5, ev) for ev in ("lstdq", "brm")}
pd_results = {ev: mdl.evaluate(PENDULUM, n_episodes=5, seed=1000, max_steps=1000) for ev, mdl in pd_models.items()}
print(f"random policy: {random_pd.mean_length:.1f} steps")
for ev, res in pd_results.items():
    print(f"{'LSPI' if ev == 'lstdq' else 'BRPI'}: {res.mean_length:.1f} steps (cap 1000), "
          f"{int(res.terminated.sum())}/5 episodes failed")

fig, ax = plt.subplots(figsize=(7, 3.2))
for label, pol in [("LSPI (greedy)", pd_models["lstdq"].policy()), ("random", RandomPolicy(3, seed=1))]:
    th = rollout_theta(pol, PENDULUM, seed=1000, max_steps=300)
    ax.plot(np.arange(len(th)) * 0.1, np.degrees(th), label=label)
ax.set(xlabel="time (s)", ylabel="θ (degrees)", title="Inverted pendulum: first 30 s")
ax.legend(fontsize=8)
fig.tight_layout()
"""),
    ("md", r"""
What these seeds show: on Cart-Pole, LSPI with `terminal="zero"` and BRPI with
`terminal="bootstrap"` balance all 20 episodes for the full 200 steps; the other two combinations
balance for a while and then fail (BRPI with `"zero"` fails in every episode, the incentive of
docs/errata.md item 26). On the pendulum LSPI balances every episode up to the cap while BRPI, on this basis and
data, does no better than random.

## Headline checks
(bars from measurements with these seeds: random ≈ 22 steps on Cart-Pole and ≈ 9 on the pendulum;
LSPI balances the full 200 / 1000 steps.)
"""),
    ("code", r"""
assert random_cp.mean_length < 35
assert results["lstdq", "zero"].mean_length > 150 > 5 * random_cp.mean_length
assert max(r.mean_length for r in results.values()) >= 190
assert random_pd.mean_length < 20
assert pd_results["lstdq"].mean_length > 500 > 25 * random_pd.mean_length
print("all checks passed")
"""),
]

# --------------------------------------------------------------------------------------------
NB04 = [
    ("md", r"""
# 4 — Solvers: one evaluation step, many solvers, and your own

A policy-evaluation step of LSPI/BRPI is one convex regression problem of the `solvers` package.
Here: BRPI on the 1-D LQR with the Laplace basis ($M = 10$, 101 features), evaluating the optimal
policy. We

1. look at it as a cvxpy problem (`problem.to_cvxpy()`),
2. solve it with Clarabel (the reference, tight tolerances), OSQP (for the LASSO, a QP), SCS
   (`"cvxpy:SCS"`, a first-order conic solver) and our Gram coordinate descent `"cd"`,
3. write a small FISTA (accelerated proximal gradient) solver, check it with
   `solvers.testing.check_solver`, register it, and use it inside `LSPI`.
"""),
    ("code", r"""
import time
import warnings

import cvxpy as cp
import numpy as np

import solvers
from cvxlspi.bases import Laplace, Quadratic
from cvxlspi.envs import LQREnv
from cvxlspi.evaluation import build_problem
from cvxlspi.lqr import LQR
from cvxlspi.policies import LinearPolicy
from cvxlspi.policy_iteration import LSPI, ConvergenceWarning
from cvxlspi.transitions import collect

m = LQR.thesis_1d()
t = collect(LQREnv(), n_steps=2000, seed=0)
basis = Laplace(M=10).fit(np.concatenate([t.states, t.next_states]), np.concatenate([t.actions, t.actions]))
policy = LinearPolicy(m.optimal_gain())

problems = {
    "wsqrt-lasso": build_problem(t, basis, policy, m.gamma, "brm", regularizer="wsqrt-lasso"),
    "lasso": build_problem(t, basis, policy, m.gamma, "brm", regularizer="lasso", lam=1e-3),
}
for p in problems.values():
    print(p)
"""),
    ("md", r"""
## The same problem in cvxpy

`to_cvxpy()` returns `(cvxpy.Problem, cvxpy.Variable)`; solving it with any installed backend gives
the same optimum as `solvers.solve` — handy for adding constraints or prototyping a new regularizer.
"""),
    ("code", r"""
prob, w = problems["wsqrt-lasso"].to_cvxpy()
print("cvxpy problem is DCP:", prob.is_dcp(), "| variables:", w.shape, "| installed:", cp.installed_solvers())
prob.solve(solver="CLARABEL")
print(f"cvxpy + Clarabel optimum: {prob.value:.10f}")
"""),
    ("md", r"""
## Several solvers on one problem

`solvers.solve` recomputes the objective and an optimality certificate (a duality gap for the L1
kinds, docs/errata.md item 15) from the returned `w` the same way for every solver, so the numbers below are
comparable. Times are wall-clock of one solve on this machine, first-call overheads included
(cvxpy's problem compilation, loading numba's compiled kernels); they are for orientation, not a
benchmark (`python -m cvxlspi_bench.solve`).
"""),
    ("code", r"""
SOLVERS = ["clarabel", "cd", "osqp", "cvxpy:SCS"]
table = []
for kind, p in problems.items():
    ref = solvers.solve(p, solver="clarabel")
    for name in SOLVERS:
        if not solvers.get_solver(name).supports(p):
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", solvers.ConvergenceWarning)
            sol = solvers.solve(p, solver=name)
        rel = (sol.objective - ref.objective) / ref.objective
        table.append((kind, name, str(sol.status), sol.objective, rel, sol.gap, sol.solve_time))

print(f"{'problem':<12} {'solver':<10} {'status':<19} {'objective':>16} {'rel. diff':>10} {'gap':>9} {'time (s)':>9}")
for kind, name, status, obj, rel, gap, sec in table:
    print(f"{kind:<12} {name:<10} {status:<19} {obj:16.10f} {rel:10.1e} {gap:9.1e} {sec:9.3f}")
"""),
    ("md", r"""
## Writing and registering a solver

A solver needs a `name`, `supports(problem)` and `solve(problem, *, warm_start=None, **options)`
returning a `solvers.Solution`; `solvers.BaseSolver` provides `supports` from a set of `kinds`.
Below: FISTA with adaptive restart for the LASSO $\min_w \lVert b - Aw\rVert^2 + \sum_i\lambda_i\lvert w_i\rvert$,
run on the cached Gram matrix (`problem.gram`) in column-scaled variables (a diagonal
preconditioner), stopping on the package's duality-gap certificate.
"""),
    ("code", r"""
class FISTA(solvers.BaseSolver):
    name = "fista"
    kinds = frozenset({"lasso"})

    def solve(self, problem, *, warm_start=None, tol=1e-10, max_iter=100_000, check_every=50):
        t0 = time.perf_counter()
        g = problem.gram                                  # G = AᵀA, Atb = Aᵀb, bb = bᵀb
        d = np.sqrt(np.maximum(np.diag(g.G), 1e-300))     # w = v / d: unit-norm columns
        G, c, lam = g.G / np.outer(d, d), g.Atb / d, problem.weights / d
        L = 2.0 * np.linalg.eigvalsh(G)[-1]               # Lipschitz constant of the gradient
        v = np.zeros(problem.p) if warm_start is None else warm_start * d
        y, tk, status = v.copy(), 1.0, solvers.Status.MAX_ITER
        for k in range(1, max_iter + 1):
            z = y - 2.0 * (G @ y - c) / L
            v_new = np.sign(z) * np.maximum(np.abs(z) - lam / L, 0.0)   # soft thresholding
            if (y - v_new) @ (v_new - v) > 0:                           # restart if not descending
                tk = 1.0
            t_new = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * tk * tk))
            y = v_new + (tk - 1.0) / t_new * (v_new - v)
            v, tk = v_new, t_new
            if k % check_every == 0 and solvers.certificate(problem, v / d) <= tol * max(g.bb, 1e-300):
                status = solvers.Status.OPTIMAL
                break
        if status is not solvers.Status.OPTIMAL:
            warnings.warn(f"fista: max_iter={max_iter} reached", solvers.ConvergenceWarning, stacklevel=2)
        w = v / d
        return solvers.Solution(w=w, objective=problem.objective(w), status=status, solver=self.name,
                                iterations=k, gap=solvers.certificate(problem, w),
                                solve_time=time.perf_counter() - t0)


solvers.register_solver("fista", FISTA(), overwrite=True)   # overwrite: the cell can be re-run
print(solvers.available_solvers(problems["lasso"]))
fista_sol = solvers.solve(problems["lasso"], solver="fista")
lasso_ref = solvers.solve(problems["lasso"], solver="clarabel")
fista_rel = abs(fista_sol.objective - lasso_ref.objective) / lasso_ref.objective
print(fista_sol, f"\nrelative objective difference to Clarabel: {fista_rel:.1e}")
"""),
    ("md", r"""
`solvers.testing.check_solver` runs a solver on the package's fixture set (tall, square, wide,
rank-deficient, zero-column, badly scaled and interpolating designs × several λ) against the
Clarabel reference, and checks statuses, certificates and warm starts — like scikit-learn's
`check_estimator`.
"""),
    ("code", r"""
from solvers.testing import check_solver

report = check_solver("fista", rtol=1e-8, raise_on_failure=False)
print(report.summary())
"""),
    ("md", r"""
## Using it inside LSPI

Any registered name (or a solver instance) can be passed as `LSPI(solver=...)`. With the exact
quadratic basis the greedy step is a closed form, so we can compare the learned gains directly.
"""),
    ("code", r"""
lspi_gain = {}
for name in ("fista", "cd", "clarabel"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model = LSPI(Quadratic(1, 1), gamma=m.gamma, evaluation="lstdq", regularizer="lasso", lam=1e-2,
                     solver=name, max_iter=8).fit(t)
    lspi_gain[name] = model.gain_[0, 0]
    print(f"{name:>9}: K = {model.gain_[0, 0]:.10f} after {model.n_iter_} iterations; per iteration: "
          f"solver iterations {[r.solver_iterations for r in model.history_]}, "
          f"statuses {[r.status for r in model.history_]}")
print(f"K* = {m.optimal_gain()[0, 0]:.10f}")
"""),
    ("md", r"""
The 4 × 4 LSTD-Q systems are badly scaled (the constant's column is $1-\gamma = 0.01$ times the
others, docs/errata.md item 24), so plain coordinate descent can need many sweeps; `"cd"` then falls back to
Clarabel and reports an honest status (`max_iter` when its own relative tolerance was not
certified), which `LSPI` turns into a `ConvergenceWarning` (silenced above). The preconditioned
FISTA does not mind the scaling.
"""),
    ("md", "## Headline checks"),
    ("code", r"""
# each solver's objective agrees with Clarabel within its own tolerance
TOL = {"clarabel": 1e-12, "cd": 1e-8, "osqp": 1e-6, "cvxpy:SCS": 1e-4}
for kind, name, status, _obj, rel, _gap, _sec in table:
    assert status in ("optimal", "optimal_inaccurate"), (kind, name, status)
    assert abs(rel) <= TOL[name], (kind, name, rel)
assert abs(prob.value - solvers.solve(problems["wsqrt-lasso"], solver="clarabel").objective) < 1e-7 * prob.value
# the custom solver: conformance, optimum and the same LSPI policy as cd and Clarabel
assert report.passed
assert fista_sol.status == "optimal" and fista_rel < 1e-8
assert abs(lspi_gain["fista"] - lspi_gain["cd"]) < 1e-6
assert abs(lspi_gain["fista"] - lspi_gain["clarabel"]) < 1e-6
print("all checks passed")
"""),
]

NB05 = [
    ("md", r"""
# 5 — Your own data: from a Minari dataset to a fitted policy

[Minari](https://minari.farama.org) is the Farama Foundation's format for offline RL datasets.
`cvxlspi.io.from_minari` turns a dataset into a `Transitions` batch, keeping Minari's
`terminations` (no bootstrapping) and `truncations` (time limits, bootstrapped) apart;
`cvxlspi.io.to_minari` writes a batch back. Then `cvxlspi.fitting.fit_batch` (what `cvxlspi fit`
runs) learns a policy and `evaluate_model` (what `cvxlspi evaluate` runs) rolls it out.

1. Record random episodes, store them as a Minari dataset, read it back, fit, evaluate.
2. Gymnasium's own `CartPole-v1` (4-D observation, +1 per step, 500 steps): an exploratory batch
   written as a Minari dataset, read back, LSPI with a Fourier basis, balanced for 500 steps.

Datasets go to a temporary `MINARI_DATASETS_PATH`; nothing is downloaded.
"""),
    ("code", r"""
import os
import tempfile
import warnings

os.environ["MINARI_DATASETS_PATH"] = tempfile.mkdtemp(prefix="minari-")

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np

import cvxlspi  # noqa: F401  (registers the cvxlspi/ environments)
from cvxlspi_bench.tasks import TASKS, explore
from cvxlspi.fitting import evaluate_model, fit_batch
from cvxlspi.io import from_minari, to_minari

warnings.filterwarnings("ignore", module="minari")
"""),
    ("md", r"""
## 1. Random episodes stored as a Minari dataset

200 episodes of uniformly random actions on the thesis' Cart-Pole (`cvxlspi/CartPoleBalance-v0`:
observation $(\theta, \dot\theta)$, reward $-\theta^2$, 200 steps), recorded by `cvxlspi.collect`
and stored with `to_minari`. A dataset recorded with `minari.DataCollector` (extra
`minari[create]`, which brings jax) reads the same way: `from_minari(dataset_or_id)`.
"""),
    ("code", r"""
recorded = cvxlspi.collect("cvxlspi/CartPoleBalance-v0", n_episodes=200, seed=0)
dataset = to_minari(recorded, "cartpole-balance/random-v0", env="cvxlspi/CartPoleBalance-v0",
                    algorithm_name="uniformly random actions")
batch = from_minari(dataset)
assert all(np.array_equal(getattr(batch, f), getattr(recorded, f)) for f in ("states", "actions", "terminated"))
print(batch, f"{dataset.total_episodes} episodes;", int(batch.terminated.sum()), "terminated,",
      int(batch.truncated.sum()), "truncated")
ep = next(iter(dataset.iterate_episodes([0])))
assert np.array_equal(batch.terminated[: len(ep.rewards)], ep.terminations)   # exactly Minari's flags

# to_minari writes a batch back; reading the copy gives the same batch
copy = from_minari(to_minari(batch, "cartpole-balance/copy-v0", algorithm_name="copy"))
assert all(np.array_equal(getattr(copy, f), getattr(batch, f)) for f in ("states", "actions", "terminated", "truncated"))

model, summary = fit_batch(batch, "fourier:3", evaluation="lstdq", regularizer="ridge", lam=1e-3, gamma=0.95,
                           max_iter=10)
balance = evaluate_model(model, "cvxlspi/CartPoleBalance-v0", episodes=10, seed=1)
print({k: summary[k] for k in ("n_features", "iterations", "stop_reason", "time_s")})
print("test episodes:", balance["lengths"])
"""),
    ("md", r"""
## 2. Gymnasium's `CartPole-v1`, as it ships

Random episodes from CartPole's start state fall within ~20 steps and never show the cart far
from the centre, but a 500-step episode needs the cart position under control too. The batch is
therefore *exploratory*: one random action from each of 30 000 states drawn uniformly over the
track and the angles (`cvxlspi_bench.tasks.explore`, the protocol of `cvxlspi bench tasks`).
(As a Minari dataset these would be 30 000 one-step episodes, which HDF5 writes slowly; the
batch goes to `fit_batch` directly.)
"""),
    ("code", r"""
protocol = TASKS["CartPole-v1"]
print(protocol)
batch = explore(protocol, seed=0)
print(batch, int(batch.terminated.sum()), "terminated")

model, summary = fit_batch(batch, f"fourier:{protocol.order}", evaluation="lstdq", regularizer="none",
                           gamma=protocol.gamma, max_iter=protocol.max_iter)
result = evaluate_model(model, "CartPole-v1", episodes=10, seed=1000)
print(f"{summary['n_features']} features, {summary['iterations']} iterations ({summary['stop_reason']})")
print("CartPole-v1 test episodes:", result["lengths"], " mean return", result["mean_return"])
"""),
    ("code", r"""
# the per-iteration history, the test episodes, and one episode's pole angle and cart position
policy = model.policy()
env = gym.make("CartPole-v1")
obs, _ = env.reset(seed=1000)
trace = [obs]
while True:
    obs, r, term, trunc, _ = env.step(int(policy(obs[None])[0]))
    trace.append(obs)
    if term or trunc:
        break
trace = np.array(trace)

rng = np.random.default_rng(0)
rand_env = gym.make("CartPole-v1")
random_lengths = []
for k in range(10):
    rand_env.reset(seed=1000 + k)
    n = 0
    while True:
        n += 1
        if any(rand_env.step(int(rng.integers(2)))[2:4]):
            break
    random_lengths.append(n)

fig, ax = plt.subplots(1, 3, figsize=(13, 3.4))
hist = model.history_
ax[0].plot([h.iteration for h in hist], [100 * h.changed for h in hist], "o-")
ax[0].set(title="greedy actions changed per iteration", xlabel="iteration", ylabel="%")
ax[1].bar(np.arange(10) - 0.2, result["lengths"], 0.4, label="LSPI + Fourier")
ax[1].bar(np.arange(10) + 0.2, random_lengths, 0.4, label="random actions")
ax[1].set(title="CartPole-v1 test episodes", xlabel="episode", ylabel="steps")
ax[1].legend()
ax[2].plot(trace[:, 2], label="pole angle θ (rad)")
ax[2].plot(trace[:, 0] / 10, label="cart position x / 10")
ax[2].set(title="one test episode", xlabel="step")
ax[2].legend()
fig.tight_layout()
plt.show()
"""),
    ("code", r"""
assert np.median(balance["lengths"]) == 200          # thesis Cart-Pole: random actions last ~23 steps
assert np.mean(np.array(result["lengths"]) == 500) >= 0.8   # CartPole-v1 balanced 500 steps in most episodes
assert max(random_lengths) < 100
print("all checks passed")
"""),
]

NOTEBOOKS = {
    "01_lqr_exact_basis.ipynb": NB01,
    "02_regularization.ipynb": NB02,
    "03_cartpole.ipynb": NB03,
    "04_solvers.ipynb": NB04,
    "05_your_data.ipynb": NB05,
}


def make_notebook(cells) -> nbformat.NotebookNode:
    """A notebook (nbformat 4, no outputs) from ``("md" | "code", source)`` pairs."""
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = dict(KERNELSPEC)
    nb.metadata["language_info"] = {"name": "python"}
    out = []
    for i, (kind, src) in enumerate(cells):
        src = src.strip("\n")
        cell = nbformat.v4.new_markdown_cell(src) if kind == "md" else nbformat.v4.new_code_cell(src)
        cell["id"] = f"cell-{i:02d}"  # stable ids: regenerating gives identical files
        out.append(cell)
    nb.cells = out
    return nb


def render(cells) -> str:
    return nbformat.writes(make_notebook(cells)) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    check = "--check" in argv
    stale = []
    for fname, cells in NOTEBOOKS.items():
        path = HERE / fname
        text = render(cells)
        if check:
            if not path.exists() or path.read_text(encoding="utf-8") != text:
                stale.append(fname)
        else:
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path}")
    if stale:
        print("out of date (run python notebooks/_build.py):", ", ".join(stale))
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
