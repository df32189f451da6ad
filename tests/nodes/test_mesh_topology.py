"""nodes.mesh.topology.solid_problem: the check every solid passes before a node hands it
on, against analytic solids and manifold3d as the referee."""

from __future__ import annotations

import numpy as np
import pytest

from graph.types import Mesh
from nodes.mesh import check_solid, relief_mesh
from nodes.mesh.topology import solid_problem

TETRA = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float64),
             np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int64))


def _volume(mesh):
    """An independent volume: trimesh's mass properties."""
    import trimesh

    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).volume


def test_a_tetrahedron_is_a_solid_of_one_sixth():
    assert solid_problem(TETRA) is None
    assert _volume(TETRA) == pytest.approx(1 / 6)


@pytest.mark.parametrize("broken, words", [
    (Mesh(TETRA.vertices, TETRA.faces[:, ::-1]), "not positive"),  # inside out
    (Mesh(TETRA.vertices, TETRA.faces[:3]), "not watertight"),  # one face missing
    (Mesh(TETRA.vertices, np.concatenate([TETRA.faces, TETRA.faces[:1]])), "not watertight"),
    (Mesh(TETRA.vertices, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 3, 2]])),
     "not watertight"),  # one face turned the wrong way
    (Mesh(TETRA.vertices, np.zeros((0, 3), np.int64)), "no triangles"),
    (Mesh(TETRA.vertices * np.array([1, 1, np.nan]), TETRA.faces), "not finite"),
    (Mesh(TETRA.vertices, TETRA.faces + 1), "does not have"),
    (Mesh(TETRA.vertices * np.array([1, 1, 1e-12]), TETRA.faces), "next to nothing"),
])
def test_broken_solids_are_named(broken, words):
    assert words in solid_problem(broken)


def test_two_solids_sharing_nothing_are_still_a_solid():
    two = Mesh(np.concatenate([TETRA.vertices, TETRA.vertices + 5]),
               np.concatenate([TETRA.faces, TETRA.faces + 4]))
    assert solid_problem(two) is None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_it_agrees_with_manifold3d_on_reliefs_and_their_damage(seed):
    rng = np.random.default_rng(seed)
    z = rng.normal(0, 1, (23, 31)).astype(np.float32)
    mask = rng.random(z.shape) > 0.3
    solid = relief_mesh(z, mask, crop="mask", simplify_mm=0.05 * seed)
    check_solid(solid)  # the referee accepts it
    assert solid_problem(solid) is None
    assert _volume(solid) > 0
    f = solid.faces.copy()
    i = rng.integers(len(f))
    for damaged in (np.delete(f, i, axis=0), np.concatenate([f[:i], f[i:i + 1, ::-1], f[i + 1:]])):
        with pytest.raises(ValueError):
            check_solid(Mesh(solid.vertices, damaged))
        assert "not watertight" in solid_problem(Mesh(solid.vertices, damaged))


def test_a_closed_shell_of_no_volume_is_named_as_not_positive():
    # two triangles back to back: every edge once each way, the enclosed volume exactly 0
    flat = Mesh(TETRA.vertices[:3], np.array([[0, 1, 2], [0, 2, 1]], np.int64))
    assert "is 0 mm^3, not positive" in solid_problem(flat)
    # a tetrahedron folded flat (its apex in the base's plane) is the same
    folded = Mesh(TETRA.vertices * np.array([1.0, 1.0, 0.0]), TETRA.faces)
    assert "not positive" in solid_problem(folded)


def _once_by_counting(faces):
    """The directed edges no other edge of ``faces`` joins the same two vertices with (either
    way round), by counting the unordered pairs in a dictionary."""
    count = {}
    edges = [(int(f[i]), int(f[(i + 1) % 3])) for f in faces for i in range(3)]
    for a, b in edges:
        count[frozenset((a, b))] = count.get(frozenset((a, b)), 0) + 1
    return [(a, b) for a, b in edges if count[frozenset((a, b))] == 1]


@pytest.mark.parametrize("seed", [0, 1])
def test_boundary_edges_are_the_edges_one_face_alone_uses_ordered_by_their_pair(seed):
    from nodes.mesh.topology import boundary_edges

    rng = np.random.default_rng(seed)
    n = 9  # a grid of n x n vertices, two triangles a cell, some cells cut out
    gid = np.arange(n * n).reshape(n, n)
    a, b, c, d = gid[:-1, :-1], gid[:-1, 1:], gid[1:, 1:], gid[1:, :-1]
    keep = (rng.random((n - 1, n - 1)) > 0.3).ravel()
    faces = np.concatenate([np.stack([a.ravel(), b.ravel(), c.ravel()], 1)[keep],
                            np.stack([a.ravel(), c.ravel(), d.ravel()], 1)[keep]])
    got = boundary_edges(faces, n * n)
    want = _once_by_counting(faces)
    assert sorted(map(tuple, got.tolist())) == sorted(want)
    pairs = [(min(p), max(p)) for p in got.tolist()]
    assert pairs == sorted(pairs)
    assert len(boundary_edges(TETRA.faces, 4)) == 0  # a closed solid has none
