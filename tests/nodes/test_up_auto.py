"""up: auto (nodes.render_mesh.find_up) on the shared meshes, turned every way, and the
`relief views` sheet of the six axes."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
import trimesh

from nodes.mesh_io import load_mesh
from nodes.render_mesh import UP_AXES, _R_UP, find_up, render_mesh, render_mesh_node
from nodes.samples import SAMPLES, sample_node
from tests.helpers import run_cli

SHARED = ["armadillo", "demosthenes-low-res", "hand_closed", "lionstatue", "spot",
          "stanford-bunny", "teapot"]
WITH_BASE = ["armadillo", "hand_closed", "stanford-bunny", "teapot"]  # flat feet, wrist, foot
PAWN = pathlib.Path(__file__).resolve().parents[2] / "graphs" / "data" / "pawn.ply"


@pytest.fixture(scope="module")
def meshes(shared_data):
    return {n: load_mesh(shared_data / "meshes" / f"{n}.obj") for n in SHARED}


def turned(vertices, up):
    """The model turned so that its axis ``up`` is where its +y was (R_UP[up] turns it back)."""
    return vertices @ np.array(_R_UP[up], dtype=np.float64)


def up_vector(up):
    """The model axis that the up mapping ``up`` sends to the picture's +y."""
    return np.array(_R_UP[up], dtype=np.float64)[1]


@pytest.mark.parametrize("name", SHARED)
def test_every_shared_mesh_is_found_y_up(meshes, name):
    """SOURCES.md: bunny and armadillo are Y-up; the six views of the others (relief views)
    show all seven upright with up y."""
    v, f = meshes[name]
    assert find_up(v, f, f"{name}.obj") == "y"


@pytest.mark.parametrize("name", WITH_BASE)
@pytest.mark.parametrize("up", UP_AXES)
def test_a_model_with_a_base_is_found_whichever_way_it_is_stored(meshes, name, up):
    v, f = meshes[name]
    for ext in ("obj", "stl"):  # the base decides, not the format
        assert find_up(turned(v, up), f, f"m.{ext}") == up


@pytest.mark.parametrize("up", UP_AXES)
def test_the_pawn_stands_on_its_foot(up):
    v, f = load_mesh(PAWN)
    assert find_up(v, f, PAWN) == "z"  # written Z-up (graphs/data/make_samples.py)
    # turned every way, the axis found is still the pawn's own up
    vv = v @ np.array(_R_UP[up], dtype=np.float64)
    found = find_up(vv, f, "pawn.ply")
    truth = np.array(_R_UP[up], dtype=np.float64).T @ up_vector("z")
    assert np.allclose(up_vector(found) @ truth, 1.0), (up, found)


@pytest.mark.parametrize("name", ["demosthenes-low-res", "lionstatue", "spot"])
def test_without_a_base_the_format_decides(meshes, name):
    v, f = meshes[name]
    assert find_up(v, f, "x.obj") == "y" and find_up(v, f, "x.ply") == "y"
    assert find_up(v, f, "x.STL") == "z"
    assert find_up(v, f) == "y"


def test_a_plaque_lying_flat_is_seen_from_above():
    plaque = trimesh.creation.box((100.0, 60.0, 5.0))
    v, f = np.asarray(plaque.vertices), np.asarray(plaque.faces)
    v = v + [0.0, 0.0, 2.5]
    # a box is flat on all six faces alike: nothing stands out, the format decides
    assert find_up(v, f, "p.stl") == "z"
    # a plaque with a relief on top: its flat underside is the base, and it is thin
    bump = trimesh.creation.icosphere(subdivisions=3, radius=20.0)
    bv = np.asarray(bump.vertices) * [1.0, 1.0, 0.3] + [0.0, 0.0, 5.0]
    vv = np.concatenate([v, bv])
    ff = np.concatenate([f, np.asarray(bump.faces) + len(v)])
    assert find_up(vv, ff, "p.stl") == "y"  # looked at from +z, its face toward the viewer
    assert find_up(turned(vv, "-z"), ff, "p.obj") == "-z"  # lying on -y: seen from +y
    r = render_mesh(vv, ff, size=64, up="auto")  # no file: y, from above (edge-on: ~12 rows)
    assert 35 <= r.mask.shape[0] <= 45


def test_the_node_picks_the_axis_from_the_file(meshes, tmp_path):
    v, f = meshes["teapot"]
    path = tmp_path / "teapot_z_up.stl"
    trimesh.Trimesh(turned(v, "z"), f, process=False).export(path)
    kw = dict(size=96, yaw=0.0, pitch=0.0, roll=0.0, margin=0.05, smooth=True, crease=45.0)
    auto = render_mesh_node.spec.call(path=str(path), up="auto", **kw)
    want = render_mesh_node.spec.call(path=str(path), up="z", **kw)
    assert np.array_equal(auto["mask"], want["mask"])
    assert np.array_equal(auto["normals"], want["normals"])
    sampled = sample_node.spec.call(name="golf", path=str(path), up="auto", **kw)
    assert np.array_equal(sampled["mask"], want["mask"])


@pytest.mark.parametrize("name", SAMPLES)
def test_built_in_scenes_keep_their_view(name):
    kw = dict(size=48, yaw=0.0, pitch=0.0, roll=0.0, margin=0.05, smooth=True, crease=45.0)
    auto = sample_node.spec.call(name=name, up="auto", **kw)
    assert np.array_equal(auto["mask"], sample_node.spec.call(name=name, up="y", **kw)["mask"])


def test_views_writes_the_six_axes(shared_data, tmp_path, capsys):
    sheet = tmp_path / "views.png"
    code, out, err = run_cli(["views", shared_data / "meshes" / "teapot.obj", sheet,
                              "--size", "64"], capsys)
    assert code == 0, err
    assert "up: auto picks y" in out
    from nodes.imageio import read_raster

    img = read_raster(sheet, 10**7)
    assert img.ndim == 3 and img.shape[1] > 3 * 64 and img.shape[0] > 2 * 64
    code, _, err = run_cli(["views", tmp_path / "absent.obj", sheet], capsys)
    assert code == 2 and err.startswith("error:") and "absent.obj" in err
    code, _, err = run_cli(["views", shared_data / "meshes" / "teapot.obj", tmp_path], capsys)
    assert code == 2 and "folder" in err
