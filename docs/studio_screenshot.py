"""The studio's picture in docs/studio.md: the demo recipe open, the solve node selected.

    .venv/bin/python docs/studio_screenshot.py [docs/studio.png]

Starts the studio on 127.0.0.1 in this process (it stops by itself), opens Debian's chromium
(/usr/bin/chromium) through Playwright, waits for the preview and writes the screenshot.
"""

from __future__ import annotations

import pathlib
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(out="docs/studio.png"):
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
                                        args=["--no-sandbox", "--disable-gpu"])
            pg = browser.new_page(viewport={"width": 1360, "height": 720})
            pg.goto(f"http://127.0.0.1:{port}/?token={studio.token}")
            pg.locator('#preview[data-change="0"]').wait_for(timeout=300000)
            pg.locator('#graph g[data-node="relief"]').click()
            pg.locator('#preview[data-node="relief"]').wait_for(timeout=300000)
            pg.wait_for_timeout(800)
            pg.screenshot(path=out)
            browser.close()
    finally:
        stop()
        session.close()
        store.close()
    print(out)


if __name__ == "__main__":
    main(*sys.argv[1:])
