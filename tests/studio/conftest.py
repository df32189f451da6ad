"""A small demo-like recipe (the demo's graph on a 96-pixel scene) and a studio over it."""

from __future__ import annotations

import pathlib

import pytest

RECIPE = """\
# a studio test recipe: the demo's graph, small
version: 1
name: small
nodes:
  scene:
    type: sample
    params: {name: scene, size: 96}   # small, for speed
  split:
    type: bilateral_split
    in: {normals: scene.normals}
    params: {sigma_c: 6.0, sigma_s: 0.9}
  body:
    type: edit_region
    in: {normals: split.base, mask: scene.mask}
    params: {op: smooth, sigma: 4.0, strength: 1.0}
  boost:
    type: tune_detail
    in: {detail: split.detail}
    params:
      beta: 1.2     # boost
      gamma: 0.6
  merged:
    type: compose
    in: {detail: boost, base: body}
  grad:
    type: gradient
    in: {normals: merged}
    params: {alpha: 1.0}
  relief:
    type: solve
    in: {gradient: grad, mask: scene.mask}
    params: {lambda: 0.05, boundary: zero}

  solid:
    type: mesh
    in: {height: relief}
    params: {width_mm: 40, depth_mm: 3, base_mm: 1}
  look:
    type: shade
    in: {height: relief}
outputs:
  small.stl: solid
  preview.png: look
  height.npy: relief
"""


def make_recipe(folder: pathlib.Path) -> pathlib.Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "small.yaml"
    path.write_text(RECIPE)
    return path


@pytest.fixture()
def recipe(tmp_path) -> pathlib.Path:
    return make_recipe(tmp_path / "work")


def open_studio(recipe: pathlib.Path, tmp_path: pathlib.Path):
    """A studio over ``recipe`` (cache and output folder in ``tmp_path``); close it with
    ``close_studio``."""
    from graph.params import PRESET_DIR
    from graph.cache import DiskStore, MemoryStore
    from graph.live import Session
    from graph.registry import default_registry
    from studio.server import Studio

    store = MemoryStore(DiskStore(tmp_path / "cache"), max_bytes=64 << 20, write_behind=True)
    session = Session(recipe, default_registry(), store, preset_search=[PRESET_DIR])
    return Studio(session, out_dir=tmp_path / "out", hosts={"testserver"})


def close_studio(st):
    st.session.close()
    st.session.store.close()


def client_of(st):
    from starlette.testclient import TestClient

    return TestClient(st.app, base_url="http://testserver",
                      headers={"X-Relief-Token": st.token})


@pytest.fixture()
def studio(recipe, tmp_path):
    st = open_studio(recipe, tmp_path)
    yield st
    close_studio(st)


@pytest.fixture()
def client(studio):
    with client_of(studio) as c:
        yield c
