"""Index analysis (Burger 2013, SS 2.2): Theorem 1, the example of eqs. 34-35, eq. 28.

References: Theorem 1 and eqs. 34-35 of M. Burger, Multibody Syst. Dyn. 2013 (index N
for the N-mass chain with acceleration output, +1 per missing damper, +1 for a velocity
and +2 for a position output, Sigma = d_N...d_2); the tire surrogate of eqs. 45-47 has
index 2 (paper SS 3.1). Cross-check: for a linear constant-coefficient DAE
E z' = F z the differentiation index equals the nilpotency index of the pencil, i.e.
the Drazin index of (lambda E - F)^-1 E (Kunkel & Mehrmann, Differential-Algebraic
Equations, 2006, Thm. 2.7 / Campbell 1980), computed here independently.
"""
import itertools

import numpy as np
import pytest

from roadcalc_ros.core.numerics.analysis import (
    chain_sigma,
    constraint_index,
    constraint_index_at,
    sigma_matrix,
    spring_damper_chain,
    variable_index,
)
from roadcalc_ros.core.models.surrogates.diagonal import SurrogateParams

RNG = np.random.default_rng(11)


def pencil_index(A, B, C, D, tol=1e-9):
    """Nilpotency index of E z' = F z, E = diag(I, 0), F = [[A, B], [C, D]]."""
    n_x, n_u = B.shape
    E = np.zeros((n_x + n_u,) * 2)
    E[:n_x, :n_x] = np.eye(n_x)
    F = np.block([[A, B], [C, D]])
    lam = 0.7123
    Eh = np.linalg.solve(lam * E - F, E)
    ranks, P = [], np.eye(n_x + n_u)
    for _ in range(n_x + n_u + 2):
        s = np.linalg.svd(P, compute_uv=False)
        ranks.append(int((s > tol * max(1.0, s[0])).sum()))
        if len(ranks) > 1 and ranks[-1] == ranks[-2]:
            return len(ranks) - 2
        P = Eh @ P
    raise AssertionError("pencil index not found")


@pytest.mark.parametrize("n", range(2, 7))
def test_theorem1_chain_acceleration_velocity_position(n):
    k, d = RNG.uniform(0.5, 2.0, n - 1), RNG.uniform(0.5, 2.0, n - 1)
    got = [constraint_index(*spring_damper_chain(n, k, d, output=o))
           for o in ("acceleration", "velocity", "position")]
    assert got == [n, n + 1, n + 2]


@pytest.mark.parametrize("n", range(2, 6))
def test_theorem1c_one_more_per_missing_damper(n):
    """Eq. 35 discussion: L missing dampers (springs kept) give index N + L."""
    for missing in itertools.chain.from_iterable(
            itertools.combinations(range(n - 1), r) for r in range(n)):
        k, d = np.ones(n - 1), RNG.uniform(0.5, 2.0, n - 1)
        d[list(missing)] = 0.0
        system = spring_damper_chain(n, k, d)
        idx = constraint_index(*system)
        assert idx == n + len(missing), (missing, idx)
        assert idx == pencil_index(*system)


def test_sigma_eq35_equals_product_of_dampers():
    """Eq. 35: unit masses, H_N = 1: Sigma = d_N ... d_2, and index = N iff Sigma != 0."""
    for n in range(2, 7):
        d = RNG.uniform(0.5, 3.0, n - 1)
        A, B, _, _ = spring_damper_chain(n, np.ones(n - 1), d)
        assert chain_sigma(A, B, n)[0, 0] == pytest.approx(np.prod(d), rel=1e-14)
        d[n // 2 - 1] = 0.0
        A, B, C, D = spring_damper_chain(n, np.ones(n - 1), d)
        assert chain_sigma(A, B, n)[0, 0] == 0.0 and constraint_index(A, B, C, D) > n
    assert sigma_matrix([[2.0]], [], [[3.0]])[0, 0] == 6.0  # N = 1: H_1 b_1


def test_theorem1b_multi_dof_chain():
    """Bodies with n_q = 2: random SPD spring and damper matrices, Sigma nonsingular
    -> index N; a rank-1 damper makes Sigma singular and the index larger."""
    n, nq = 4, 2
    for rank1 in (False, True):
        kk = [(lambda a: a @ a.T + np.eye(nq))(RNG.standard_normal((nq, nq))) for _ in range(n - 1)]
        dd = [(lambda a: a @ a.T + np.eye(nq))(RNG.standard_normal((nq, nq))) for _ in range(n - 1)]
        if rank1:
            v = RNG.standard_normal((nq, 1))
            dd[1] = v @ v.T
        K, Dm = np.zeros((n * nq,) * 2), np.zeros((n * nq,) * 2)
        for j in range(1, n):
            a, b = slice(j * nq, (j + 1) * nq), slice((j - 1) * nq, j * nq)
            for M, c in ((K, kk[j - 1]), (Dm, dd[j - 1])):
                M[a, a] -= c
                M[a, b] += c
                M[b, b] -= c
                M[b, a] += c
        A = np.block([[np.zeros((n * nq,) * 2), np.eye(n * nq)], [K, Dm]])
        B = np.zeros((2 * n * nq, nq))
        B[n * nq:n * nq + nq] = np.eye(nq)
        C, D = A[-nq:], B[-nq:]
        sig = chain_sigma(A, B, n, nq)
        idx = constraint_index(A, B, C, D)
        assert idx == pencil_index(A, B, C, D)
        if rank1:
            assert np.linalg.matrix_rank(sig) < nq and n < idx <= n + 1  # Theorem 1(c), L = 1
        else:
            assert np.linalg.matrix_rank(sig) == nq and idx == n


def surrogate_system(params, d_body=None):
    p = params
    db = p.d_body if d_body is None else np.asarray(d_body, float)
    A = np.block([[np.zeros((6, 6)), np.eye(6)],
                  [np.diag(-(p.k_body + p.k_road) / p.mass), np.diag(-db / p.mass)]])  # eq. 45
    B = np.vstack([np.zeros((6, 6)), np.diag(p.k_road / p.mass)])
    C = np.hstack([np.diag(p.k_body), np.diag(db)])  # eq. 46: V = K_B qB + D_B vB + (given)
    return A, B, C, np.zeros((6, 6))


def test_tire_surrogate_has_index_2_and_3_without_damper():
    p = SurrogateParams(mass=[8] * 6, k_body=[5e5] * 6, d_body=[400] * 6, k_road=[3e5] * 6, hub_mass=[8] * 6)
    system = surrogate_system(p)
    assert all(np.array_equal(a, b) for a, b in zip(system, p.state_space()))
    assert constraint_index(*system) == 2 == pencil_index(*system, tol=1e-12)
    idx, per = variable_index(*system)
    assert idx == 2 and list(per) == [1] * 12 + [2] * 6  # x index 1, u index 2 (RADAU5 NIND2)
    # singular D_B: eq. 47 depends on qB only -> one more differentiation (index 3)
    assert constraint_index(*surrogate_system(p, d_body=[400, 400, 0, 400, 400, 400])) == 3


def test_rows_at_different_levels_and_singular_decoupling_matrix():
    # two chains side by side: rows reach u at levels 1 and 3 -> index 4 = max r_i + 1
    s2, s4 = spring_damper_chain(2, [1], [1]), spring_damper_chain(4, [1, 1, 1], [1, 1, 1])
    blk = [np.block([[a, np.zeros((a.shape[0], b.shape[1]))], [np.zeros((b.shape[0], a.shape[1])), b]])
           for a, b in zip(s2, s4)]
    assert constraint_index(*blk) == 4 == pencil_index(*blk)
    # relative degrees (1, 1) but decoupling matrix [[1, 0], [1, 0]] singular:
    # x1' = u1, x2' = u1 + x3, x3' = u2, y = (x1, x2): y2 - y1 = x3 must be differentiated
    A = np.array([[0, 0, 0], [0, 0, 1], [0, 0, 0]], float)
    B = np.array([[1, 0], [1, 0], [0, 1]], float)
    C = np.array([[1, 0, 0], [0, 1, 0]], float)
    assert constraint_index(A, B, C) == 3 == pencil_index(A, B, C, np.zeros((2, 2)))
    # direct feedthrough: index 1
    assert constraint_index(A, B, C, np.eye(2)) == 1


def test_random_systems_agree_with_pencil_index():
    for _ in range(40):
        n_x, n_u = int(RNG.integers(2, 7)), int(RNG.integers(1, 3))
        A = RNG.integers(-2, 3, (n_x, n_x)).astype(float)
        B = np.zeros((n_x, n_u))
        B[RNG.permutation(n_x)[:n_u], range(n_u)] = 1.0
        C = np.zeros((n_u, n_x))
        C[range(n_u), RNG.permutation(n_x)[:n_u]] = 1.0
        try:
            idx = constraint_index(A, B, C)
        except ValueError:
            continue  # singular transfer matrix
        assert idx == pencil_index(A, B, C, np.zeros((n_u, n_u)))


def test_nonlinear_pendulum_like_at_a_point():
    """x1' = x2, x2' = -sin(x1) + u: position output index 3, velocity 2, from finite
    differences and from given Jacobians."""
    f = lambda t, x, u: np.array([x[1], -np.sin(x[0]) + x[0] * u[0] + u[0]])
    x0, u0 = np.array([0.3, -0.1]), np.array([0.2])
    assert constraint_index_at(f, lambda t, x, u: x[:1], 0.0, x0, u0) == 3
    assert constraint_index_at(f, lambda t, x, u: x[1:], 0.0, x0, u0) == 2
    jac = dict(dfdx=lambda t, x, u: np.array([[0, 1], [-np.cos(x[0]) + u[0], 0]]),
               dfdu=lambda t, x, u: np.array([[0], [x[0] + 1]]),
               dhdx=lambda t, x, u: np.array([[1.0, 0]]), dhdu=lambda t, x, u: np.zeros((1, 1)))
    assert constraint_index_at(f, None, 0.0, x0, u0, **jac) == 3
    # where the input gain x1 + 1 vanishes the index is not finite at that point
    with pytest.raises(ValueError, match="no finite index"):
        constraint_index_at(f, lambda t, x, u: x[:1], 0.0, np.array([-1.0, 0.0]), u0)


def test_bad_input():
    A, B, C, D = spring_damper_chain(3, [1, 1], [1, 1])
    with pytest.raises(ValueError, match="must be square"):
        constraint_index(A, np.hstack([B, B]), C)
    with pytest.raises(ValueError, match=r"A\[0, 1\] is not finite"):
        constraint_index(np.where(np.eye(6, k=1) > 0, np.nan, A), B, C)
    with pytest.raises(ValueError, match="A: expected a square matrix"):
        constraint_index(A[:5], B, C)
    with pytest.raises(ValueError, match=r"D: expected shape"):
        constraint_index(A, B, C, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="no finite index"):
        constraint_index(A, B, np.zeros((1, 6)))  # output identically zero
    with pytest.raises(ValueError, match="no finite index"):  # dependent outputs
        constraint_index(np.zeros((2, 2)), np.eye(2), np.array([[1.0, 1.0], [2.0, 2.0]]))
    with pytest.raises(ValueError, match="element 3 has neither spring nor damper"):
        spring_damper_chain(3, [1, 0], [1, 0])
    with pytest.raises(ValueError, match=r"m\[1\]: masses must be > 0"):
        spring_damper_chain(2, [1], [1], m=[1, 0])
    with pytest.raises(ValueError, match="output"):
        spring_damper_chain(2, [1], [1], output="jerk")
