"""Nested-dissection multifrontal Cholesky against scipy's sparse LU."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from sdm_logic.errors import InputError, ObservabilityError
from sdm_logic.graph import build_graph
from sdm_logic.solver.multifrontal import NestedDissectionCholesky


def block_spd(points: np.ndarray, block: int, seed: int, shift: float = 1e-3) -> sp.csr_matrix:
    """Random SPD matrix whose blocks couple graph neighbors only: B^T B + shift I."""
    rng = np.random.default_rng(seed)
    g = build_graph(points, neighbors=8)
    i, j = g.edges.T
    rows, cols, vals = [], [], []
    for e, (a, c) in enumerate(zip(i, j, strict=True)):  # one row block per edge
        for r in range(block):
            row = block * e + r
            rows += [row] * 2 * block
            cols += list(block * a + np.arange(block)) + list(block * c + np.arange(block))
            vals += list(rng.normal(size=2 * block))
    B = sp.csr_matrix((vals, (rows, cols)), shape=(block * len(i), block * len(points)))
    return (B.T @ B + shift * sp.eye(B.shape[1])).tocsr()


@pytest.mark.parametrize("n, block, leaf", [(300, 4, 16), (500, 2, 48), (40, 3, 48)])
def test_solves_match_sparse_lu(n, block, leaf):
    rng = np.random.default_rng(n)
    pts = rng.normal(size=(n, 3)) * [3.0, 1.0, 0.5]
    A = block_spd(pts, block, seed=n)
    f = NestedDissectionCholesky(A, pts, block=block, leaf=leaf)
    B = rng.normal(size=(A.shape[0], 5))
    X_ref = spl.splu(A.tocsc()).solve(B)
    X = f.solve(B)
    assert np.abs(X - X_ref).max() <= 1e-8 * np.abs(X_ref).max()
    x = f.solve(B[:, 0])  # a vector right-hand side keeps its shape
    assert x.shape == (A.shape[0],)
    assert np.allclose(x, X_ref[:, 0], rtol=0, atol=1e-8 * np.abs(X_ref).max())
    B0 = B.copy()  # the input is not overwritten
    f.solve(B)
    assert np.array_equal(B, B0)


def test_separators_split_the_tree():
    """Every front's updates reach only later fronts, and the tree dissects the points."""
    rng = np.random.default_rng(1)
    pts = rng.uniform(size=(2000, 3))
    f = NestedDissectionCholesky(block_spd(pts, 1, seed=1), pts, block=1, leaf=32)
    starts = np.array([fr.start for fr in f._fronts])
    assert np.array_equal(np.sort(f.perm), np.arange(len(pts)))
    for fr in f._fronts:
        assert np.all(fr.update >= fr.stop)
        for c in fr.children:
            assert starts[c] < fr.start
    # far fewer factor entries than a dense factor: the dissection found small separators
    entries = sum(fr.L_oo.size / 2 + fr.L_uo.size for fr in f._fronts if fr.L_oo is not None)
    assert entries < 0.1 * len(pts) ** 2 / 2


def test_disconnected_clusters_and_duplicate_points():
    """Far-apart clusters (empty separators) and coincident points with no coupling."""
    rng = np.random.default_rng(2)
    a = rng.normal(size=(150, 3))
    pts = np.vstack([a, a + 100.0, np.zeros((60, 3))])
    A = sp.block_diag(
        [block_spd(a, 4, seed=3), block_spd(a, 4, seed=5), 2.0 * sp.eye(240)]
    ).tocsr()
    f = NestedDissectionCholesky(A, pts, block=4, leaf=16)
    b = rng.normal(size=A.shape[0])
    x_ref = spl.splu(A.tocsc()).solve(b)
    assert np.abs(f.solve(b) - x_ref).max() <= 1e-8 * np.abs(x_ref).max()


def test_indefinite_matrix_raises():
    pts = np.random.default_rng(4).normal(size=(100, 3))
    A = block_spd(pts, 4, seed=4)
    with pytest.raises(ObservabilityError, match="singular"):
        NestedDissectionCholesky(-A, pts, block=4)


def test_shape_mismatch_is_rejected():
    pts = np.zeros((10, 3))
    with pytest.raises(ValueError, match="shape"):
        NestedDissectionCholesky(sp.eye(30), pts, block=4)


def test_inverse_gram_matches_dense_solve():
    """``B^T A^-1 B`` from the forward sweep equals it from LU solves, empty columns included."""
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(400, 3)) * [3.0, 1.0, 0.5]
    A = block_spd(pts, 4, seed=7)
    f = NestedDissectionCholesky(A, pts, block=4, leaf=16)
    owners = rng.choice(len(pts), size=60)  # repeated points too
    rows = (4 * owners[:, None] + np.arange(4)).ravel()
    cols = np.repeat(np.arange(60), 4)
    B = sp.csc_matrix((rng.normal(size=rows.size), (rows, cols)), shape=(A.shape[0], 61))
    ref = B.T @ spl.splu(A.tocsc()).solve(B.toarray())
    gram = f.inverse_gram(B)
    assert np.abs(gram - ref).max() <= 1e-9 * np.abs(ref).max()
    assert np.array_equal(gram[:, 60], np.zeros(61))


def test_inverse_gram_rejects_columns_across_points():
    pts = np.random.default_rng(8).normal(size=(100, 3))
    f = NestedDissectionCholesky(block_spd(pts, 4, seed=8), pts, block=4)
    B = sp.csc_matrix(([1.0, 1.0], ([0, 4 * 99], [0, 0])), shape=(400, 1))
    with pytest.raises(InputError, match="one point"):
        f.inverse_gram(B)
