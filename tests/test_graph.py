"""Tests of sdm_logic.graph: symmetric neighbor graphs against brute-force constructions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from sdm_logic.errors import GraphError, InputError
from sdm_logic.graph import build_graph


@pytest.fixture(scope="module")
def cloud():
    """A random cloud (no equidistant neighbors), mm."""
    return np.random.default_rng(7).uniform(0, 10, (200, 3))


def _edge_set(graph):
    return set(map(tuple, graph.edges.tolist()))


def _brute_knn(pts, k):
    """Symmetrised k-NN edges from the full distance matrix (no tree)."""
    d = cdist(pts, pts)
    np.fill_diagonal(d, np.inf)
    nearest = np.argsort(d, axis=1, kind="stable")[:, :k]
    edges = {(i, int(j)) for i, row in enumerate(nearest) for j in row}
    return edges | {(j, i) for i, j in edges}


def _laplacian(graph):
    a = graph.adjacency().toarray()
    return np.diag(a.sum(axis=1)) - a


@pytest.mark.parametrize("k", [3, 12])
def test_knn_graph_is_the_symmetrised_brute_force_knn(cloud, k):
    graph = build_graph(cloud, neighbors=k)
    assert _edge_set(graph) == _brute_knn(cloud, k)
    assert len(_edge_set(graph)) == len(graph.edges)  # no edge twice
    assert graph.n_points == len(cloud)
    assert np.all(graph.degree() >= k)
    np.testing.assert_array_equal(graph.degree(), np.bincount(graph.edges[:, 0]))


def test_radius_graph_is_every_pair_within_the_radius(cloud):
    radius = 2.5
    graph = build_graph(cloud, radius=radius)
    d = cdist(cloud, cloud)
    i, j = np.nonzero((d <= radius) & (d > 0))
    assert _edge_set(graph) == set(zip(i.tolist(), j.tolist(), strict=True))


def test_distances_and_weights_are_the_documented_gaussian(cloud):
    graph = build_graph(cloud, neighbors=8)
    i, j = graph.edges.T
    d = np.sqrt(np.sum((cloud[i] - cloud[j]) ** 2, axis=1))
    np.testing.assert_allclose(graph.distances, d, rtol=1e-12)
    h = np.median(d)
    assert graph.median_distance == pytest.approx(h)
    np.testing.assert_allclose(graph.weights, np.exp(-(d**2) / (2 * h**2)), rtol=1e-12)
    assert np.all((graph.weights > 0) & (graph.weights <= 1))


def test_laplacian_is_symmetric_with_zero_row_sums_and_one_null_vector(cloud):
    graph = build_graph(cloud, neighbors=6)
    L = _laplacian(graph)
    np.testing.assert_allclose(L, L.T, atol=0)  # symmetric neighborhoods (module docstring)
    np.testing.assert_allclose(L.sum(axis=1), 0, atol=1e-12)
    eig = np.linalg.eigvalsh(L)
    assert eig[0] > -1e-10  # positive semi-definite
    assert eig[1] > 1e-6  # connected: only the constants are in the null space


def test_graph_is_invariant_under_similarity_transforms(cloud):
    """Edges and (dimensionless) weights do not change when the cloud is rotated,
    translated and scaled (mm -> any unit): the weights use the median edge."""
    q, _ = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))
    moved = 10.0 * cloud @ q.T + np.array([5.0, -3.0, 100.0])
    a, b = build_graph(cloud, neighbors=10), build_graph(moved, neighbors=10)
    np.testing.assert_array_equal(a.edges, b.edges)
    np.testing.assert_allclose(b.distances, 10.0 * a.distances, rtol=1e-10)
    np.testing.assert_allclose(b.weights, a.weights, rtol=1e-10)


def test_affine_field_differences_are_exact_along_edges(cloud):
    """A field u = A x + b differs along each edge by exactly A (x_j - x_i): the graph's
    edges are oriented (i, j) consistently with its positions."""
    graph = build_graph(cloud, neighbors=8)
    A = np.random.default_rng(4).normal(size=(3, 3))
    u = cloud @ A.T + 1.5
    i, j = graph.edges.T
    np.testing.assert_allclose(u[j] - u[i], (cloud[j] - cloud[i]) @ A.T, atol=1e-12)
    # the Laplacian of a constant field vanishes; of a linear one it is the weighted
    # sum of edge vectors, computed here independently of the adjacency matrix
    L = _laplacian(graph)
    np.testing.assert_allclose(L @ np.full(len(cloud), 3.0), 0, atol=1e-12)
    expected = np.zeros_like(cloud)
    np.add.at(expected, i, graph.weights[:, None] * (cloud[i] - cloud[j]))
    np.testing.assert_allclose(L @ cloud, expected, atol=1e-10)


def test_lattice_ties_are_broken_by_index_at_any_scale():
    """On a regular lattice many neighbors are equidistant: the graph takes them in index
    order, so the same lattice in other units gets the same graph."""
    g = np.arange(5.0)
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    k = 7  # cuts the 6 face neighbors + 12 edge neighbors tie group
    graph = build_graph(lattice, neighbors=k)
    d = np.round(cdist(lattice, lattice), 8)
    np.fill_diagonal(d, np.inf)
    n = len(lattice)
    order = np.lexsort((np.broadcast_to(np.arange(n), (n, n)), d), axis=1)[:, :k]
    edges = {(i, int(j)) for i, row in enumerate(order) for j in row}
    assert _edge_set(graph) == edges | {(j, i) for i, j in edges}
    for scale in (10.0, 0.1):
        np.testing.assert_array_equal(build_graph(scale * lattice, neighbors=k).edges,
                                      graph.edges)


@pytest.mark.parametrize(
    "case,error,match",
    [
        ("shape", InputError, r"\(n, 3\)"),
        ("nan", InputError, "NaN or inf"),
        ("duplicate", InputError, "duplicate"),
        ("few", InputError, "at least 5"),
        ("neighbors", GraphError, "neighbors"),
        ("radius", GraphError, "radius must be positive"),
        ("isolated", GraphError, "isolated"),
        ("disconnected", GraphError, "disconnected"),
    ],
)
def test_bad_input_gets_a_clear_error(cloud, case, error, match):
    pts, kwargs = cloud[:50].copy(), {}
    if case == "shape":
        pts = pts[:, :2]
    elif case == "nan":
        pts[3, 1] = np.nan
    elif case == "duplicate":
        pts[4] = pts[9]
    elif case == "few":
        pts = pts[:4]
    elif case == "neighbors":
        kwargs = {"neighbors": 50}
    elif case == "radius":
        kwargs = {"radius": 0.0}
    elif case == "isolated":
        pts = np.vstack([pts, [[100.0, 100.0, 100.0]]])
        kwargs = {"radius": 3.0}
    else:
        pts = np.vstack([pts, pts + 100.0])
        kwargs = {"neighbors": 5}
    with pytest.raises(error, match=match) as info:
        build_graph(pts, **kwargs)
    assert "\n" not in str(info.value)
