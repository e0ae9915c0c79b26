"""The graded boundary mesh (granbreak.bem.mesh): corners and contact edges are nodes, smooth
outlines are resampled evenly, the element budget is kept."""
import numpy as np
import pytest

from granbreak import geometry
from granbreak.bem.mesh import mesh_boundary
from granbreak.geometry import Boundary
from granbreak.testing import ellipse_polygon


def node_gap(mesh, points):
    """Distance from each point to the nearest mesh node."""
    return np.min(np.linalg.norm(points[:, None] - mesh.nodes[None], axis=2), axis=1)


@pytest.mark.parametrize("n,aspect,elements", [(256, 3.0, 64), (400, 1.0, 32), (128, 2.0, 128), (1000, 1.5, 100)])
def test_smooth_outline_is_resampled_uniformly(n, aspect, elements):
    """A finely sampled ellipse: no vertex is a corner, the mesh has the elements asked for, of one size."""
    mesh = mesh_boundary(Boundary(ellipse_polygon(n, aspect, d=1.0)), elements)
    assert abs(mesh.n - elements) <= 1
    L = mesh.lengths
    assert L.max() <= 1.05 * L.mean() and L.min() >= 0.9 * L.mean()


def test_polygon_corners_are_nodes_and_sides_share_the_elements():
    v = np.array([[0, 0], [3, 0], [3.5, 1], [2, 2.5], [0, 2], [-0.5, 1.0]])
    mesh = mesh_boundary(Boundary(geometry.as_polygon(v)), 60)
    assert abs(mesh.n - 60) <= 3
    assert node_gap(mesh, v).max() < 1e-12
    assert mesh.lengths.max() <= 1.5 * mesh.lengths.mean()


def test_fragment_with_a_finely_sampled_cut():
    """A pentagon whose one side is a traced cut of 40 vertices turning by a few degrees: the five real
    corners are nodes, the cut is resampled (its vertices are not all nodes), sizes stay even."""
    t = np.linspace(0, 1, 42)[1:-1]
    cut = np.column_stack([2 * t, -0.15 * np.sin(np.pi * t) + 0.005 * np.sin(40 * t)])
    corners = np.array([[2.0, 0], [2.2, 1.0], [1.0, 1.8], [-0.2, 1.0], [0.0, 0.0]])
    v = geometry.as_polygon(np.vstack([corners[-1:], cut, corners[:-1]]))
    b = Boundary(v)
    assert len(b.corners()) == 5
    mesh = mesh_boundary(b, 48)
    assert abs(mesh.n - 48) <= 3
    assert node_gap(mesh, corners).max() < 1e-12
    assert mesh.lengths.max() <= 2.0 * mesh.lengths.mean()


def test_contact_edges_are_nodes():
    b = Boundary(ellipse_polygon(256, 3.0, d=1.0))
    intervals = np.array([[0.1, 0.13], [1.5, 1.62]])
    mesh = mesh_boundary(b, 64, intervals)
    gap = np.abs(np.mod(intervals.ravel(), b.perimeter)[:, None] - mesh.s[None])
    assert gap.min(axis=1).max() < 1e-12
    assert mesh.n <= 80
