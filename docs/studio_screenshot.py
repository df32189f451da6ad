"""The studio's pictures in docs/studio.md: the demo recipe open, the solve node selected
(studio.png); the mesh node's solid in 3D (studio_3d.png); a profile, the histogram and the
colour map of the solve node's height (studio_profile.png); A|B after a lambda change
(studio_ab.png).

    .venv/bin/python docs/studio_screenshot.py [FOLDER]   (default docs/)

Starts the studio on 127.0.0.1 in this process (it stops by itself), opens Debian's chromium
(/usr/bin/chromium, WebGL through SwiftShader) through Playwright and writes the screenshots.
"""

from __future__ import annotations

import pathlib
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(folder="docs"):
    from playwright.sync_api import sync_playwright

    from graph.params import PRESET_DIR
    from graph.cache import DiskStore, MemoryStore, default_cache_dir
    from graph.live import Session
    from graph.registry import default_registry
    from studio.server import Studio, bind_socket, start_in_thread

    import os

    os.chdir(ROOT)  # the page shows the recipe's path as given
    store = MemoryStore(DiskStore(default_cache_dir()), write_behind=True)
    session = Session("graphs/demo.yaml", default_registry(), store, preset_search=[PRESET_DIR])
    sock = bind_socket("127.0.0.1", 0)
    port = sock.getsockname()[1]
    studio = Studio(session, out_dir=tempfile.mkdtemp(), port=port)
    stop = start_in_thread(studio, sock, stop_after=300)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium",
                                        args=["--no-sandbox", "--use-angle=swiftshader",
                                              "--enable-unsafe-swiftshader"])
            pg = browser.new_page(viewport={"width": 1360, "height": 720})
            pg.goto(f"http://127.0.0.1:{port}/?token={studio.token}")
            pg.locator('#preview[data-change="0"]').wait_for(timeout=300000)
            pg.locator('#graph g[data-node="relief"]').click()
            pg.locator('#preview[data-node="relief"]').wait_for(timeout=300000)
            pg.wait_for_timeout(800)
            pg.screenshot(path=f"{folder}/studio.png")

            # the solid in 3D, turned a little
            pg.locator('#graph g[data-node="solid"]').click()
            pg.locator('#canvas3d[data-exact="1"]').wait_for(state="attached", timeout=300000)
            box = pg.locator("#canvas3d").bounding_box()
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            pg.mouse.move(cx, cy)
            pg.mouse.down()
            pg.mouse.move(cx - 60, cy - 25, steps=5)
            pg.mouse.up()
            pg.wait_for_timeout(500)
            pg.screenshot(path=f"{folder}/studio_3d.png")

            # a profile across the height, its histogram and colour map
            pg.set_viewport_size({"width": 1360, "height": 1100})
            pg.locator('#graph g[data-node="relief"]').click()
            pg.locator('#preview[data-node="relief"]').wait_for(timeout=300000)
            pg.locator("#profile").click()
            ov = pg.locator("#overlay").bounding_box()
            pg.mouse.move(ov["x"] + ov["width"] * 0.08, ov["y"] + ov["height"] * 0.33)
            pg.mouse.down()
            pg.mouse.move(ov["x"] + ov["width"] * 0.92, ov["y"] + ov["height"] * 0.42, steps=6)
            pg.mouse.up()
            pg.locator("#profile-plot[data-samples]").wait_for(timeout=60000)
            pg.locator("#colour").click()
            pg.locator("#histogram").click()
            pg.locator("#legend").wait_for(timeout=60000)
            pg.mouse.move(ov["x"] + ov["width"] * 0.3, ov["y"] + ov["height"] * 0.35)
            pg.wait_for_timeout(800)
            pg.screenshot(path=f"{folder}/studio_profile.png")

            # A|B: the shaded picture held, lambda changed
            pg.locator("#colour").click()
            pg.locator("#histogram").click()
            pg.locator("#profile").click()
            pg.set_viewport_size({"width": 1360, "height": 820})
            pg.locator('#graph g[data-node="look"]').click()
            pg.locator('#preview[data-node="look"]').wait_for(timeout=300000)
            pg.locator("#pin").click()
            pg.locator("#hold").click()
            pg.locator('#graph g[data-node="relief"]').click()
            num = pg.locator('.field[data-param="lambda"] input[type=number]')
            num.fill("0.5")
            num.press("Enter")
            pg.wait_for_timeout(300)
            pg.locator(f'#preview[data-change="{session.change}"]').wait_for(timeout=300000)
            pg.wait_for_timeout(800)
            pg.screenshot(path=f"{folder}/studio_ab.png")
            browser.close()
    finally:
        stop()
        session.close()
        store.close()
    print(folder)


if __name__ == "__main__":
    main(*sys.argv[1:])
