"""Index analysis of the control-constraint DAE (Burger 2013, SS 2.2, eqs. 13-17, 28).

For the linear (or linearised) inverse control problem

    x' = A x + B u,        0 = C x + D u - y_ref(t)        (eqs. 13-14)

with ``n_u = n_y``, the differentiation index (eq. 17) is the number of time
derivatives of the constraint needed to obtain an ODE for ``u``. It is found by
Silverman's structure algorithm ("differentiate the constraint until the
u-coefficient is nonsingular"): at level ``j`` the rows whose u-coefficient is
(numerically) zero are differentiated once more along eq. 13; rows that already
contain ``u`` are kept. If the u-coefficient of all rows has full rank after
``j`` levels, ``u`` is an algebraic function of ``x`` and the derivatives of
``y_ref``, and one more derivative gives ``u'``: the index is ``j + 1``. This
handles rows reaching their relative degree at different levels and rows whose
u-coefficients become dependent (decoupling matrix singular). For a vector
relative degree ``(r_1, ..., r_n)`` with nonsingular decoupling matrix, the
index is ``max r_i + 1``. The algorithm stops after ``n_x + 1`` levels: then the
transfer matrix ``C (sI - A)^-1 B + D`` is singular and there is no finite index.

Theorem 1 (force chains): the N-body chain with force input on body 1 and
acceleration output of body N has index >= N, = N if
``Sigma = H_N J^v_{N,N-1} ... J^v_{2,1} b_1`` (eq. 28) is nonsingular.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "constraint_index",
    "constraint_levels",
    "constraint_index_at",
    "linearize",
    "variable_index",
    "sigma_matrix",
    "chain_sigma",
    "spring_damper_chain",
]


def _matrix(a, name, shape=None):
    try:
        arr = np.array(a, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a numeric matrix") from None
    if arr.ndim == 1 and shape is not None and shape[1] == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D matrix, got shape {arr.shape}")
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and arr.shape[axis] != want:
                raise ValueError(f"{name}: expected shape {tuple('n' if w is None else w for w in shape)}"
                                 f" with {want} along axis {axis}, got {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{name}[{bad[0][0]}, {bad[0][1]}] is not finite")
    return arr


def _check_system(A, B, C, D):
    A = _matrix(A, "A")
    n_x = A.shape[0]
    if A.shape != (n_x, n_x):
        raise ValueError(f"A: expected a square matrix, got shape {A.shape}")
    B = _matrix(B, "B", (n_x, None))
    n_u = B.shape[1]
    C = _matrix(C, "C", (None, n_x))
    n_y = C.shape[0]
    if n_y != n_u:
        raise ValueError(f"C, B: the control-constraint DAE must be square (n_y = n_u), "
                         f"got n_y = {n_y} outputs and n_u = {n_u} inputs")
    D = np.zeros((n_y, n_u)) if D is None else _matrix(D, "D", (n_y, n_u))
    return A, B, C, D


def _normalise(c, d):
    s = np.sqrt((c ** 2).sum(1) + (d ** 2).sum(1))
    s[s == 0] = 1.0
    return c / s[:, None], d / s[:, None]


def constraint_levels(A, B, C, D=None, *, tol=1e-9):
    """Structure algorithm for ``x' = A x + B u, 0 = C x + D u - y_ref``.

    Parameters
    ----------
    A : (n_x, n_x)
    B : (n_x, n_u)
    C : (n_y, n_x), n_y = n_u
    D : (n_y, n_u), optional (zero)
    tol : float
        Relative rank tolerance for the u-coefficients (rows normalised to 1).

    Returns
    -------
    index : int
        Differentiation index (>= 1).
    levels : list of (n_y_j, n_x) arrays
        ``levels[j]``: the (orthonormalised) constraint rows differentiated at
        level j, i.e. the x-directions fixed by the j-th derivative of eq. 14
        (hidden constraints for j >= 1).

    Raises
    ------
    ValueError
        Not square, non-finite entries, or no finite index (transfer matrix
        singular).
    """
    A, B, C, D = _check_system(A, B, C, D)
    n_x, n_y = A.shape[0], C.shape[0]
    if n_y == 0:
        raise ValueError("C: no constraint rows")
    ck, dk = _normalise(C, D)
    levels = []
    for level in range(n_x + 1):
        u_mat, s, _ = np.linalg.svd(dk)
        rank = int((s > tol * max(1.0, s[0] if s.size else 0.0)).sum())
        if rank == n_y:
            return level + 1, levels
        ct, dt = u_mat.T @ ck, u_mat.T @ dk
        free = ct[rank:]  # rows c x = (known): u-coefficient zero
        if np.any(np.sqrt((free ** 2).sum(1)) <= tol):
            break  # a combination of outputs is identically constant
        levels.append(np.linalg.qr(free.T)[0].T)
        # d/dt (c x) = c A x + c B u   (eq. 13 inserted)
        ck = np.vstack([ct[:rank], free @ A])
        dk = np.vstack([dt[:rank], free @ B])
        ck, dk = _normalise(ck, dk)
    raise ValueError(
        "no finite index: the transfer matrix C (sI - A)^-1 B + D is singular "
        f"(after {len(levels)} differentiations of the constraint the u-coefficient still has "
        "rank < n_u), so y_ref does not determine u")


def constraint_index(A, B, C, D=None, *, tol=1e-9) -> int:
    """Differentiation index of ``x' = A x + B u, 0 = C x + D u - y_ref``.

    Parameters
    ----------
    A : (n_x, n_x) ; B : (n_x, n_u) ; C : (n_y, n_x) ; D : (n_y, n_u), optional
        ``n_y = n_u`` (square inverse problem, paper SS 2.2).
    tol : float
        Relative rank tolerance.

    Returns
    -------
    int
        1 if D is nonsingular, otherwise (vector relative degree) + 1 as found by
        the structure algorithm (see module docstring).

    Raises
    ------
    ValueError
        If the system is not square or has no finite index.
    """
    return constraint_levels(A, B, C, D, tol=tol)[0]


def variable_index(A, B, C, D=None, *, tol=1e-9):
    """Per-variable index of z = (x, u) for a RADAU5-type solver (NIND1/2/3).

    A state gets ``1 + j`` if it first enters the level-j constraint
    (``constraint_levels``), ``u`` gets the DAE index, states in no constraint
    get 1 (so for index 2 Hessenberg problems: x -> 1, u -> 2; for the
    mechanical index-3 case: positions 1, velocities 2, multipliers 3).

    Returns
    -------
    index : int ; per_variable : (n_x + n_u,) int array
    """
    index, levels = constraint_levels(A, B, C, D, tol=tol)
    n_x, n_u = np.shape(A)[0], np.shape(B)[1]
    per = np.ones(n_x + n_u, dtype=int)
    seen = np.zeros(n_x, dtype=bool)
    for j, rows in enumerate(levels):
        here = np.abs(rows).max(axis=0) > 1e-8
        per[:n_x][here & ~seen] = 1 + j
        seen |= here
    per[n_x:] = index
    return index, per


def linearize(f, h, t, x, u, *, dfdx=None, dfdu=None, dhdx=None, dhdu=None, eps=None):
    """Jacobians ``(A, B, C, D) = (f_x, f_u, h_x, h_u)`` at ``(t, x, u)``.

    Given Jacobians (callables ``(t, x, u) -> array``) are used, the others come
    from central differences with steps ``eps * max(1, |z_i|)``
    (default ``eps = 6e-6`` ~ eps_machine^(1/3): error O(eps^2)).
    """
    x = np.atleast_1d(np.asarray(x, dtype=float))
    u = np.atleast_1d(np.asarray(u, dtype=float))
    if x.ndim != 1 or u.ndim != 1:
        raise ValueError(f"x, u: expected 1-D arrays, got shapes {x.shape}, {u.shape}")
    for name, arr in (("x", x), ("u", u)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise ValueError(f"{name}[{bad[0]}] is not finite")
    step = 6e-6 if eps is None else float(eps)

    def fd(fun, which):
        base = x if which == "x" else u
        cols = []
        for i in range(base.size):
            d = step * max(1.0, abs(base[i]))
            zp, zm = base.copy(), base.copy()
            zp[i] += d
            zm[i] -= d
            if which == "x":
                fp, fm = fun(t, zp, u), fun(t, zm, u)
            else:
                fp, fm = fun(t, x, zp), fun(t, x, zm)
            cols.append((np.asarray(fp, dtype=float) - np.asarray(fm, dtype=float)) / (2 * d))
        return np.array(cols).T.reshape(-1, base.size)

    A = _matrix(dfdx(t, x, u) if dfdx else fd(f, "x"), "dfdx", (x.size, x.size))
    B = _matrix(dfdu(t, x, u) if dfdu else fd(f, "u"), "dfdu", (x.size, u.size))
    C = _matrix(dhdx(t, x, u) if dhdx else fd(h, "x"), "dhdx", (None, x.size))
    D = _matrix(dhdu(t, x, u) if dhdu else fd(h, "u"), "dhdu", (C.shape[0], u.size))
    return A, B, C, D


def constraint_index_at(f, h, t, x, u, *, dfdx=None, dfdu=None, dhdx=None, dhdu=None,
                        eps=None, tol=None) -> int:
    """Index of the nonlinear DAE (13)-(14) from its linearisation at ``(t, x, u)``.

    Parameters
    ----------
    f : callable ``f(t, x, u) -> (n_x,)``; h : callable ``h(t, x, u) -> (n_y,)``
    t : float ; x : (n_x,) ; u : (n_u,)
    dfdx, dfdu, dhdx, dhdu : callables ``(t, x, u) -> matrix``, optional
    eps : float, optional; finite-difference step (see :func:`linearize`)
    tol : float, optional; rank tolerance (default 1e-9 with all Jacobians
        given, 1e-6 with finite differences)

    Notes
    -----
    This is the index of the linearisation; for the nonlinear DAE it is the
    index near that point as long as the ranks found stay constant there.
    """
    A, B, C, D = linearize(f, h, t, x, u, dfdx=dfdx, dfdu=dfdu, dhdx=dhdx, dhdu=dhdu, eps=eps)
    if tol is None:
        tol = 1e-9 if all(j is not None for j in (dfdx, dfdu, dhdx, dhdu)) else 1e-6
    return constraint_index(A, B, C, D, tol=tol)


def sigma_matrix(h_n, jv, b1):
    """Eq. 28: ``Sigma = H_N J^v_{N,N-1} J^v_{N-1,N-2} ... J^v_{2,1} b_1``.

    Parameters
    ----------
    h_n : (n_y, n_q) output matrix H_N of eq. 25
    jv : sequence of (n_q, n_q), ``[J^v_{N,N-1}, ..., J^v_{2,1}]`` (eq. 23,
        ``J^v_ij = M_i^-1 df_i/dv_j``), empty for N = 1
    b1 : (n_q, n_u) input matrix of body 1 (eq. 24)

    Returns
    -------
    (n_y, n_u) ndarray
    """
    b1 = _matrix(b1, "b1")
    h_n = _matrix(h_n, "h_n", (None, b1.shape[0]))
    out = b1
    for i, j in enumerate(reversed(list(jv))):
        out = _matrix(j, f"jv[{len(jv) - 1 - i}]", (b1.shape[0], b1.shape[0])) @ out
    return h_n @ out


def chain_sigma(A, B, n_bodies, n_q=1, h_n=None):
    """Sigma (eq. 28) of a force chain given in first-order form.

    ``A``, ``B`` of ``x = (q_1..q_N, v_1..v_N)`` (blocks of n_q), so that the
    velocity rows of A are ``M^-1 df/d(q, v)`` and ``J^v_{j+1,j}`` is the block
    (v_{j+1}, v_j) of A, ``b_1`` the v_1 block of B (M_1^-1 b_1 for M_1 != I).
    """
    A = _matrix(A, "A")
    B = _matrix(B, "B", (A.shape[0], None))
    N, nq = int(n_bodies), int(n_q)
    if A.shape[0] != 2 * N * nq:
        raise ValueError(f"A: expected {2 * N * nq} states for {N} bodies of {nq} DoF, got {A.shape[0]}")
    v0 = N * nq

    def blk(i):
        return slice(v0 + i * nq, v0 + (i + 1) * nq)

    jv = [A[blk(j), blk(j - 1)] for j in range(N - 1, 0, -1)]
    h_n = np.eye(nq) if h_n is None else h_n
    return sigma_matrix(h_n, jv, B[blk(0)])


def spring_damper_chain(n, k, d, m=None, output="acceleration"):
    """The 1-D N-mass spring-damper chain of eq. 34 (Fig. 1) in first-order form.

    Parameters
    ----------
    n : int, number of bodies N >= 1
    k, d : (N-1,) stiffness and damping of the element between bodies j-1 and j
        (``k_j, d_j`` for j = 2..N of eq. 34), ``(k_j, d_j) != (0, 0)``
    m : (N,) masses, default unit masses
    output : {"acceleration", "velocity", "position"} of body N

    Returns
    -------
    A : (2N, 2N), B : (2N, 1), C : (1, 2N), D : (1, 1)
        For ``x = (q_1..q_N, v_1..v_N)``, force input u on body 1.
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"n: need at least one body, got {n}")
    k = np.atleast_1d(np.asarray(k, dtype=float))
    d = np.atleast_1d(np.asarray(d, dtype=float))
    m = np.ones(n) if m is None else np.atleast_1d(np.asarray(m, dtype=float))
    for name, arr, size in (("k", k, n - 1), ("d", d, n - 1), ("m", m, n)):
        if arr.shape != (size,):
            raise ValueError(f"{name}: expected {size} values, got shape {arr.shape}")
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise ValueError(f"{name}[{bad[0]}] is not finite")
    if np.any(m <= 0):
        raise ValueError(f"m[{int(np.flatnonzero(m <= 0)[0])}]: masses must be > 0")
    both = np.flatnonzero((k == 0) & (d == 0))
    if both.size:
        raise ValueError(f"k, d: element {both[0] + 2} has neither spring nor damper (paper: (k_j, d_j) != (0, 0))")
    stiff = np.zeros((n, n))
    damp = np.zeros((n, n))
    for j in range(1, n):  # element j connects bodies j-1 and j (0-based), eq. 34
        for mat, c in ((stiff, k[j - 1]), (damp, d[j - 1])):
            mat[j, j] -= c
            mat[j, j - 1] += c
            mat[j - 1, j - 1] -= c
            mat[j - 1, j] += c
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = stiff / m[:, None]
    A[n:, n:] = damp / m[:, None]
    B = np.zeros((2 * n, 1))
    B[n, 0] = 1.0 / m[0]
    if output == "acceleration":
        C, D = A[-1:].copy(), B[-1:].copy()
    elif output == "velocity":
        C, D = np.eye(2 * n)[-1:], np.zeros((1, 1))
    elif output == "position":
        C, D = np.eye(2 * n)[n - 1:n], np.zeros((1, 1))
    else:
        raise ValueError(f"output: expected 'acceleration', 'velocity' or 'position', got {output!r}")
    return A, B, C, D
