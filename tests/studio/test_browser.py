"""The studio in a real browser: Debian's chromium driven by Playwright (never a downloaded
browser). Open the demo recipe, move the lambda slider and see the preview's pixels change,
drag a region, paint the mask of a node whose mask comes from the scene (a new load_mask node
is wired in), save, reload and find the saved values, the new node and its file.

Skips, saying why, where /usr/bin/chromium or the playwright package is absent (.ci/run
installs chromium). The server runs in a thread on 127.0.0.1 and stops by itself.
"""

from __future__ import annotations

import io
import os
import pathlib
import re
import shutil

import numpy as np
import pytest

from tests.conftest import ROOT

CHROMIUM = pathlib.Path(os.environ.get("RELIEF_CHROMIUM", "/usr/bin/chromium"))
SIZE = 128  # the demo recipe, its sample scene rendered small


def _need_browser():
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} is absent (apt-get install -y chromium; .ci/run installs it)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("the playwright package is absent (pip install playwright; no browser "
                    "download is needed, Debian's chromium is used)")


@pytest.fixture()
def served(tmp_path):
    _need_browser()
    from graph.params import PRESET_DIR
    from graph.cache import DiskStore, MemoryStore
    from graph.live import Session
    from graph.registry import default_registry
    from studio.server import Studio, bind_socket, start_in_thread

    folder = tmp_path / "work"
    folder.mkdir()
    recipe = folder / "demo.yaml"
    shutil.copy(ROOT / "graphs" / "demo.yaml", recipe)
    text = recipe.read_text()
    recipe.write_text(text.replace("params: {name: scene, size: 512}",
                                   f"params: {{name: scene, size: {SIZE}}}"))
    store = MemoryStore(DiskStore(tmp_path / "cache"), max_bytes=256 << 20, write_behind=True)
    session = Session(recipe, default_registry(), store, preset_search=[PRESET_DIR])
    sock = bind_socket("127.0.0.1", 0)
    port = sock.getsockname()[1]
    studio = Studio(session, out_dir=tmp_path / "out", port=port)
    stop = start_in_thread(studio, sock, stop_after=240)
    try:
        yield studio, recipe, f"http://127.0.0.1:{port}/?token={studio.token}"
    finally:
        stop()
        session.close()
        store.close()


@pytest.fixture()
def page():
    _need_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM),
                                    args=["--no-sandbox", "--disable-gpu"])
        try:
            pg = browser.new_page(viewport={"width": 1400, "height": 900})
            errors = []
            pg.on("pageerror", lambda e: errors.append(str(e)))
            pg.errors = errors
            yield pg
        finally:
            browser.close()


def _pixels(pg) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(pg.locator("#preview").screenshot())).convert("L"),
                      dtype=np.int16)


def _wait_change(pg, n: int):
    pg.locator(f'#preview[data-change="{n}"]').wait_for(timeout=60000)


def test_tune_drag_paint_save_reload(served, page):
    studio, recipe, url = served
    pg = page
    pg.goto(url)
    _wait_change(pg, 0)
    pg.locator('#graph g[data-node="relief"]').click()
    pg.locator('#preview[data-node="relief"]').wait_for(timeout=60000)
    before = _pixels(pg)

    # move the lambda slider with the mouse: the preview's pixels change
    slider = pg.locator('input[type=range][data-param="lambda"]')
    box = slider.bounding_box()
    y = box["y"] + box["height"] / 2
    pg.mouse.move(box["x"] + 2, y)
    pg.mouse.down()
    for k in range(1, 9):
        pg.mouse.move(box["x"] + box["width"] * 0.09 * k, y)
    pg.mouse.up()
    lam = pg.locator('.field[data-param="lambda"] input[type=number]')
    pg.wait_for_timeout(200)
    value = float(lam.input_value())
    assert value > 0.3
    pg.locator("#preview[data-change]").wait_for()
    for _ in range(100):  # the preview of the newest change is painted
        if studio.session.change and pg.locator("#preview").get_attribute("data-change") == \
                str(studio.session.change):
            break
        pg.wait_for_timeout(200)
    assert pg.locator("#preview").get_attribute("data-change") == str(studio.session.change)
    after = _pixels(pg)
    assert after.shape == before.shape and np.abs(after - before).max() > 20
    assert studio.session.value("relief", "lambda") == pytest.approx(value)

    # drag a region on the preview of the edit_region node
    pg.locator('#graph g[data-node="body"]').click()
    pg.locator('#preview[data-node="body"]').wait_for(timeout=60000)
    pg.locator('button[data-rect="region"]').click()
    stage = pg.locator("#overlay").bounding_box()
    x0, y0 = stage["x"] + stage["width"] * 0.25, stage["y"] + stage["height"] * 0.2
    x1, y1 = stage["x"] + stage["width"] * 0.75, stage["y"] + stage["height"] * 0.7
    pg.mouse.move(x0, y0)
    pg.mouse.down()
    pg.mouse.move((x0 + x1) / 2, (y0 + y1) / 2)
    pg.mouse.move(x1, y1)
    pg.mouse.up()
    for _ in range(50):
        region = studio.session.value("body", "region")
        if region is not None:
            break
        pg.wait_for_timeout(100)
    assert isinstance(region, dict)
    fx, fy, fw, fh = region["frac"]
    assert fx == pytest.approx(0.25, abs=0.02) and fy == pytest.approx(0.2, abs=0.02)
    assert fw == pytest.approx(0.5, abs=0.02) and fh == pytest.approx(0.5, abs=0.02)

    # paint the mask of body (fed by scene.mask): the painting starts from the mask the port
    # reads now; a stroke erased across its middle; saved beside the recipe and wired in
    pg.locator('button[data-rect="region"]').click()  # done dragging
    pg.locator('.field.port[data-port="mask"] .src', has_text="scene.mask").wait_for()
    pg.locator('button[data-paint="mask"]').click()
    pg.locator('#paint-tools[data-from="scene.mask"]').wait_for(timeout=20000)
    pg.locator("#erase").check()
    pg.locator("#brush").evaluate("e => { e.value = 6; }")
    pg.mouse.move(stage["x"] + stage["width"] * 0.4, stage["y"] + stage["height"] * 0.5)
    pg.mouse.down()
    pg.mouse.move(stage["x"] + stage["width"] * 0.6, stage["y"] + stage["height"] * 0.5)
    pg.mouse.up()
    assert pg.locator("#paint-name").input_value() == "body_mask.png"
    pg.locator("#paint-name").fill("painted.png")
    pg.locator("#paint-save").click()
    pg.locator("#msg-paint", has_text="body.mask reads it").wait_for(timeout=20000)
    mask_file = recipe.parent / "painted.png"
    from PIL import Image

    m = np.asarray(Image.open(mask_file))
    scene = studio.session.result("scene").values["mask"]
    assert m.shape == scene.shape == studio.session.result("body").values["normals"].shape[:2]
    row = m[m.shape[0] // 2]
    assert row[int(m.shape[1] * 0.5)] == 0  # erased
    assert row[int(m.shape[1] * 0.25)] == 255 and scene[m.shape[0] // 2, m.shape[1] // 4]
    assert m[2, 2] == 0 and not scene[2, 2]
    assert ((m == 255) == scene).mean() > 0.9  # the rest is the scene's mask
    entry = studio.session.recipe.nodes["body_mask"]
    assert entry.type == "load_mask" and entry.params == {"path": "painted.png"}
    assert studio.session.recipe.nodes["body"].inputs["mask"] == "body_mask"
    assert studio.session.recipe.nodes["relief"].inputs["mask"] == "scene.mask"
    pg.locator('#graph g[data-node="body_mask"]').wait_for()

    # an unconnected mask input, painted on a picture of another size (the mesh's shaded
    # view): the painting takes the size of the node's height input
    pg.locator('#graph g[data-node="solid"]').click()
    pg.locator("#view-2d").click()  # a mesh opens in 3D
    pg.locator('#preview[data-node="solid"]').wait_for(timeout=60000)
    pg.locator('.field.port[data-port="mask"] .src', has_text="not connected").wait_for()
    pg.locator('button[data-paint="mask"]').click()
    pg.locator('#paint-tools[data-ready="1"]').wait_for(timeout=20000)
    pg.locator("#erase").uncheck()
    box = pg.locator("#overlay").bounding_box()
    pg.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.5)
    pg.mouse.down()
    pg.mouse.move(box["x"] + box["width"] * 0.7, box["y"] + box["height"] * 0.5, steps=4)
    pg.mouse.up()
    pg.locator("#paint-save").click()
    pg.locator("#msg-paint", has_text="solid.mask reads it").wait_for(timeout=20000)
    solid_mask = np.asarray(Image.open(recipe.parent / "solid_mask.png"))
    assert solid_mask.shape == studio.session.result("relief").values["height"].shape
    mid = solid_mask[solid_mask.shape[0] // 2]
    assert mid[solid_mask.shape[1] // 2] == 255 and mid[2] == 0 and solid_mask[2, 2] == 0
    assert studio.session.recipe.nodes["solid"].inputs == {"height": "relief",
                                                           "mask": "solid_mask"}

    # save, reload, find the saved values
    pg.locator("#save").click()
    # the mask step above also said "saved painted.png ...": wait for the recipe's own line
    pg.locator("#msg-save", has_text=re.compile(r"saved \S*" + re.escape(recipe.name))).wait_for(
        timeout=20000)
    text = recipe.read_text()
    assert f"lambda: {value}" in text and "region: {frac: [" in text
    assert text.startswith("# The headline demo")  # the comments are kept
    assert "  body_mask:\n    type: load_mask\n    params: {path: painted.png}\n  body:\n" in text
    assert "in: {normals: split.base, mask: body_mask}" in text
    assert "  solid_mask:\n    type: load_mask\n    params: {path: solid_mask.png}\n" \
           "  solid:\n    type: mesh\n    in: {height: relief, mask: solid_mask}\n" in text
    pg.reload()
    _wait_change(pg, studio.session.change)
    pg.locator('#graph g[data-node="relief"]').click()
    lam = pg.locator('.field[data-param="lambda"] input[type=number]')
    assert float(lam.input_value()) == pytest.approx(value)
    pg.locator('#graph g[data-node="body"]').click()
    field = pg.locator('.field[data-param="region"] input[type=text]').input_value()
    assert '"frac"' in field
    # the new node and its file, read back from the saved recipe
    pg.locator('.field.port[data-port="mask"] .src', has_text="body_mask.mask").wait_for()
    pg.locator('#graph g[data-node="body_mask"]').click()
    path = pg.locator('.field[data-param="path"] input[type=text]')
    assert path.input_value() == "painted.png"
    assert pg.locator('.field[data-param="path"] .src').inner_text() == "recipe"
    assert (recipe.parent / path.input_value()).is_file()
    assert pg.errors == []
