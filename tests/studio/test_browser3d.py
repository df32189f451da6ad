"""The studio's 3D view, measuring, A/B and gestures in a real browser: Debian's chromium
through Playwright, WebGL through SwiftShader (no GPU). Skips, saying why, where chromium or
playwright is absent (as tests/studio/test_browser.py does).

Three tests, each on a small demo-like recipe: the 3D view renders and follows an orbit drag
and a lambda change (one slider drag, one undo step; Ctrl+Z with the focus on the slider), a
profile samples every pixel its line crosses, Hold then a change shows two different halves;
a missing mask file shows its error in the pane and "blocked" below, and Save after a
start-up --set leaves the file alone unless confirmed; on a larger picture a display copy shows
first, then the exact solid.
"""

from __future__ import annotations

import io
import shutil

import numpy as np
import pytest

from tests.conftest import ROOT
from tests.studio.test_browser import CHROMIUM, _need_browser

SIZE = 112
BACKGROUND = 17  # the 3D view's background grey (0x111111)


def _serve(tmp_path, recipe, sets=()):
    from graph.cache import DiskStore, MemoryStore
    from graph.live import Session
    from graph.params import PRESET_DIR
    from graph.registry import default_registry
    from studio.server import Studio, bind_socket, start_in_thread

    store = MemoryStore(DiskStore(tmp_path / "cache"), max_bytes=256 << 20, write_behind=True)
    session = Session(recipe, default_registry(), store, preset_search=[PRESET_DIR], sets=sets)
    sock = bind_socket("127.0.0.1", 0)
    port = sock.getsockname()[1]
    studio = Studio(session, out_dir=tmp_path / "out", port=port)
    stop = start_in_thread(studio, sock, stop_after=240)

    def close():
        stop()
        session.close()
        store.close()

    return studio, f"http://127.0.0.1:{port}/?token={studio.token}", close


def _demo(tmp_path, extra="", size=SIZE):
    folder = tmp_path / "work"
    folder.mkdir()
    recipe = folder / "demo.yaml"
    shutil.copy(ROOT / "graphs" / "demo.yaml", recipe)
    text = recipe.read_text().replace("params: {name: scene, size: 512}",
                                      f"params: {{name: scene, size: {size}}}")
    recipe.write_text(text + extra)
    return recipe


@pytest.fixture()
def browser():
    _need_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM),
                              args=["--no-sandbox", "--use-angle=swiftshader",
                                    "--enable-unsafe-swiftshader"])
        try:
            yield b
        finally:
            b.close()


def _page(browser):
    pg = browser.new_page(viewport={"width": 1400, "height": 950})
    pg.errors = []
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    return pg


def _opened(browser, url):
    """A new page on the studio at ``url``, once its first preview is there."""
    pg = _page(browser)
    pg.goto(url)
    pg.locator('#preview[data-change="0"]').wait_for(timeout=60000)
    return pg


def _shot(locator) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(locator.screenshot())).convert("L"), np.int16)


def _diff(a, b, cols) -> float:
    """Mean absolute difference of two screenshots over columns ``cols``, allowing the layout
    to have moved the picture by up to 2 pixels between them."""
    h = min(len(a), len(b))
    best = np.inf
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            x = slice(cols.start + dx, cols.stop + dx)
            best = min(best, float(np.abs(a[4 + dy:h - 4 + dy, x] - b[4:h - 4, cols]).mean()))
    return best


def _wait_mesh(pg, change: int, exact: bool = True):
    sel = f'#canvas3d[data-change="{change}"]' + ('[data-exact="1"]' if exact else "")
    pg.locator(sel).wait_for(state="attached", timeout=60000)
    pg.wait_for_timeout(150)  # the frame after it


def _drag_slider(pg, param, to_frac, moves=12):
    slider = pg.locator(f'input[type=range][data-param="{param}"]')
    box = slider.bounding_box()
    y = box["y"] + box["height"] / 2
    x0 = float(slider.evaluate("s => (s.value - s.min) / (s.max - s.min)"))
    pg.mouse.move(box["x"] + 8 + (box["width"] - 16) * x0, y)
    pg.mouse.down()
    for k in range(1, moves + 1):
        f = x0 + (to_frac - x0) * k / moves
        pg.mouse.move(box["x"] + 8 + (box["width"] - 16) * f, y)
        pg.wait_for_timeout(15)
    pg.mouse.up()
    return slider


def _type_lambda(pg, session, value: float) -> int:
    """Type ``value`` into the shown lambda field; the change number once the session has it."""
    num = pg.locator('.field[data-param="lambda"] input[type=number]')
    num.fill(str(value))
    num.press("Enter")
    for _ in range(100):
        if session.value("relief", "lambda") == pytest.approx(value):
            break
        pg.wait_for_timeout(100)
    return session.change


def _settled(studio, pg, timeout=60.0):
    """Wait until the page's sends are done (the session's change stops moving)."""
    import time

    last, t0 = -1, time.time()
    while time.time() - t0 < timeout:
        pg.wait_for_timeout(300)
        if studio.session.change == last:
            return last
        last = studio.session.change
    return last


def test_3d_view_profile_hold_and_one_step_per_drag(tmp_path, browser):
    recipe = _demo(tmp_path)
    studio, url, close = _serve(tmp_path, recipe)
    s = studio.session
    try:
        pg = _opened(browser, url)

        # the 3D view of the mesh node renders: over 10% of the canvas is not background
        pg.locator('#graph g[data-node="solid"]').click()
        _wait_mesh(pg, 0)
        canvas = pg.locator("#canvas3d")
        first = _shot(canvas)
        assert (np.abs(first - BACKGROUND) > 6).mean() > 0.10
        info = pg.locator("#info3d").inner_text()
        assert "triangles" in info and "watertight" in info and "mm" in info and "STL" in info
        assert canvas.get_attribute("data-triangles") == str(len(s.result("solid")
                                                                  .values["mesh"].faces))
        # an orbit drag turns it
        box = canvas.bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        pg.mouse.move(cx, cy)
        pg.mouse.down()
        pg.mouse.move(cx + 120, cy + 30, steps=6)
        pg.mouse.up()
        pg.wait_for_timeout(200)
        orbited = _shot(canvas)
        assert np.abs(orbited - first).mean() > 2

        # pinned, the solid follows a lambda change made on the solve node; the camera stays
        pg.locator("#pin").click()
        pg.locator('#graph g[data-node="relief"]').click()
        undo0 = s.status()["undo"]
        slider = _drag_slider(pg, "lambda", 0.9)
        change = _settled(studio, pg)
        assert change > 1  # the drag sent several changes ...
        assert s.status()["undo"] == undo0 + 1  # ... and they are one undo step
        assert s.value("relief", "lambda") > 0.3
        _wait_mesh(pg, change)
        moved = _shot(canvas)
        assert np.abs(moved - orbited).mean() > 0.5 and np.abs(moved - first).mean() > 2
        # Ctrl+Z with the focus on the slider takes the whole drag back
        slider.focus()
        pg.keyboard.press("Control+z")
        for _ in range(50):
            if s.value("relief", "lambda") == pytest.approx(0.05):
                break
            pg.wait_for_timeout(100)
        assert s.value("relief", "lambda") == pytest.approx(0.05)
        assert s.status()["undo"] == undo0 and s.status()["redo"] == 1
        pg.locator("#pin").click()  # unpinned: the relief's picture

        # a profile drawn on the relief's picture: one sample per pixel the line crosses
        pg.locator('#graph g[data-node="relief"]').click()
        n = s.change
        pg.locator(f'#preview[data-node="relief"][data-change="{n}"]').wait_for(timeout=60000)
        pg.locator("#profile").click()
        ov = pg.locator("#overlay").bounding_box()
        pg.mouse.move(ov["x"] + ov["width"] * 0.12, ov["y"] + ov["height"] * 0.3)
        pg.mouse.down()
        pg.mouse.move(ov["x"] + ov["width"] * 0.85, ov["y"] + ov["height"] * 0.62, steps=5)
        pg.mouse.up()
        pg.locator("#profile-plot[data-samples]").wait_for(timeout=20000)
        prof = pg.evaluate("() => window.reliefProfile")
        (x0, y0), (x1, y1) = prof["from"], prof["to"]
        count = max(abs(x1 - x0), abs(y1 - y0)) + 1
        assert count > 40 and len(prof["pixels"]) == count == len(prof["values"])
        assert int(pg.locator("#profile-plot").get_attribute("data-samples")) == count
        assert x0 == pytest.approx(0.12 * SIZE, abs=2) and x1 == pytest.approx(0.85 * SIZE, abs=2)
        steps = np.abs(np.diff(np.asarray(prof["pixels"]), axis=0))
        assert steps.max() == 1 and (steps.max(axis=1) == 1).all()  # every pixel, no gaps
        height = s.result("relief", n).values["height"]
        want = [float(height[y, x]) for x, y in prof["pixels"]]
        assert np.allclose(prof["values"], want, rtol=1e-6, atol=1e-6)
        assert prof["unit"] == "mm" and len(prof["mm"]) == count  # the solid's mapping

        # Hold, then a lambda change: A on the left half, B on the right
        pg.locator("#profile").click()  # done drawing
        stage = pg.locator("#view2d")
        held = _shot(stage)
        pg.locator("#hold").click()
        pg.locator("#split-box").wait_for()
        n2 = _type_lambda(pg, s, 0.6)
        pg.locator(f'#preview[data-change="{n2}"]').wait_for(timeout=60000)
        pg.wait_for_timeout(200)
        split = _shot(stage)
        pg.locator("#hold").click()  # released: B alone
        pg.wait_for_timeout(200)
        live = _shot(stage)
        w = split.shape[1]
        left, right = slice(4, w // 2 - 4), slice(w // 2 + 4, w - 4)
        assert _diff(split, held, left) < 1.0  # A there
        assert _diff(split, live, right) < 1.0  # B there
        assert _diff(held, live, left) > 2 and _diff(held, live, right) > 2  # and they differ
        assert pg.errors == []
    finally:
        close()


def test_failed_input_is_said_in_the_pane_and_save_asks_about_startup_values(tmp_path,
                                                                             browser):
    from PIL import Image

    recipe = _demo(tmp_path)
    text = recipe.read_text()
    text = text.replace("    in: {height: relief}\n    params: {width_mm: 120",
                        "    in: {height: relief, mask: cut}\n    params: {width_mm: 120")
    text = text.replace("  solid:\n", "  cut:\n    type: load_mask\n    params: {path: cut.png}\n"
                        "  solid:\n")
    recipe.write_text(text)
    Image.fromarray(np.full((SIZE * 3 // 4, SIZE), 255, np.uint8)).save(recipe.parent / "cut.png")
    original = recipe.read_bytes()
    studio, url, close = _serve(tmp_path, recipe, sets=["relief.lambda=0.2"])
    try:
        pg = _opened(browser, url)
        assert "relief.lambda=0.2" in pg.locator("#startup").inner_text()

        # the mask file is gone before the solid is made: its error in the pane, the solid
        # marked blocked by it
        (recipe.parent / "cut.png").unlink()
        pg.locator('#graph g[data-node="solid"]').click()
        pane = pg.locator("#pane-error")
        pane.wait_for(timeout=60000)
        assert "cut.png" in pane.inner_text()
        pg.locator('#graph g[data-node="solid"][data-state="blocked"]').wait_for(timeout=20000)
        assert pg.locator('#graph g[data-node="solid"] text.secs').text_content() == \
            "blocked by cut"
        assert pg.locator('#graph g[data-node="cut"]').get_attribute("data-state") == "failed"

        # Save after a start-up --set (the mask file back: a recipe whose file is missing is
        # refused when it is read again): the file is unchanged unless the user confirms
        Image.fromarray(np.full((SIZE * 3 // 4, SIZE), 255, np.uint8)).save(
            recipe.parent / "cut.png")
        pg.once("dialog", lambda d: d.dismiss())
        pg.keyboard.press("Control+s")  # the page's Save, not the browser's dialog
        pg.locator("#msg-save", has_text="not written").wait_for(timeout=20000)
        assert recipe.read_bytes() == original
        pg.once("dialog", lambda d: d.accept())
        pg.locator("#save").click()
        pg.locator("#msg-save", has_text="with the start-up values").wait_for(timeout=20000)
        assert "lambda: 0.2" in recipe.read_text()
        assert pg.errors == []
    finally:
        close()


def test_a_display_copy_shows_first_then_the_exact_solid(tmp_path, browser):
    """On a picture over 256 samples a side the view shows a display copy, then the exact
    solid (the one the mesh node made), for the first show and after a change."""
    recipe = _demo(tmp_path, size=300)  # every second sample makes the display copy
    studio, url, close = _serve(tmp_path, recipe)
    s = studio.session
    try:
        pg = _opened(browser, url)
        # every mesh the canvas shows, in order: (change, exact, triangles, display label)
        pg.evaluate("""() => {
          const c = document.getElementById("canvas3d");
          window.shownMeshes = [];
          new MutationObserver(() => {
            const last = window.shownMeshes[window.shownMeshes.length - 1];
            const now = [c.dataset.change, c.dataset.exact, c.dataset.triangles,
                         c.dataset.display];
            if (c.dataset.change && (!last || last.join() !== now.join()))
              window.shownMeshes.push(now);
          }).observe(c, {attributes: true});
        }""")
        pg.locator('#graph g[data-node="solid"]').click()
        _wait_mesh(pg, 0)
        faces = {0: len(s.result("solid", 0).values["mesh"].faces)}
        pg.locator("#pin").click()
        pg.locator('#graph g[data-node="relief"]').click()
        n = _type_lambda(pg, s, 0.4)
        _wait_mesh(pg, n)
        faces[n] = len(s.result("solid", n).values["mesh"].faces)
        assert faces[n] != faces[0]
        shown = pg.evaluate("() => window.shownMeshes")
        for change, exact in faces.items():
            seen = [m for m in shown if m[0] == str(change)]
            assert seen[0][1] == "0" and "simplified to" in seen[0][3]  # the copy first ...
            assert seen[-1][1:3] == ["1", str(exact)] and seen[-1][3] == ""  # ... then the solid
        assert pg.errors == []
    finally:
        close()
