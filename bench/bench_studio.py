"""The studio: from a param change to the new preview, at 1024 px, against `relief run --set`.

Cases: the demo recipe with its sample scene rendered at 1024 px, and the lion scan
(../shared/data/meshes/lionstatue.obj rendered at 1024 px) through the same graph. For each of
lambda (solve -> shade), beta (tune -> compose -> gradient -> solve -> shade), alpha
(gradient -> solve -> shade) and sigma_c (everything after the render), 10 changes to values
never used before, each timed:

- over the JSON API: POST /api/set, then GET /api/preview?node=look&after=N until the PNG's last
  byte (a client in this process, over 127.0.0.1, one keep-alive connection), with no page
  open on the studio (the page is parked on about:blank: it would draw every status event);
- in the real browser (Debian's chromium through Playwright): the slider's input event until
  the new picture is painted (the page records the animation frame after the image loaded);
- the baseline: the same kind of change made with `relief run RECIPE --set ... -q` as a user
  runs it (a new process, same disk cache, so only the changed nodes and the outputs are
  computed, the STL written), median of 3 per param.

The 3D view: 10 more lambda changes each, from the change to the solid shown, over the API
(POST /api/set, GET /api/mesh?node=solid&after=N until its last byte: the display copy, then
GET ...&exact=1: the exact solid, as the page asks for them) and in chromium (WebGL through
SwiftShader; the slider's input event until the canvas has drawn the display copy, and then
the exact solid), against `relief run --set` writing the STL. And the first picture after
opening the page on a warm cache (everything computed before): navigation start to the first
preview painted, median of 5 reloads.

The studio's server runs in this process on 127.0.0.1 and stops by itself.
"""

from __future__ import annotations

import http.client
import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import ROOT, SHARED_DATA, table, write_section  # noqa: E402

SIZE = 1024
LION = SHARED_DATA / "meshes" / "lionstatue.obj"
CHROMIUM = pathlib.Path("/usr/bin/chromium")
N = 10
BASELINE_N = 3
# param: (node, name, first value, step, goal in seconds)
#: (label, node, param, first value, step between two new values, goal s): the API takes every
#: second step from the first value on, the browser the steps between (change_values)
MESH_LAMBDA = (0.3, 0.005)  # the 3D rows' lambda values: first, step (none used before)
MESH_GOALS = (1.0, 2.0, 0.3)  # display copy s, exact solid s, x the baseline
FIRST_GOAL = 1.0  # s, the first picture on a warm cache
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
PARAMS = [("lambda", "relief", "lambda", 0.06, 0.005, 0.5),
          ("beta", "boost", "beta", 1.25, 0.025, 0.5),
          ("alpha", "grad", "alpha", 1.05, 0.025, 0.5),
          ("sigma_c", "split", "sigma_c", 6.2, 0.1, 1.5)]


def demo_recipe(folder: pathlib.Path) -> pathlib.Path:
    text = (ROOT / "graphs" / "demo.yaml").read_text()
    text = text.replace("params: {name: scene, size: 512}",
                        f"params: {{name: scene, size: {SIZE}}}")
    assert f"size: {SIZE}" in text
    path = folder / "demo.yaml"
    path.write_text(text)
    return path


def lion_recipe(folder: pathlib.Path) -> pathlib.Path:
    text = (ROOT / "graphs" / "demo.yaml").read_text()
    text = text.replace("type: sample\n    params: {name: scene, size: 512}",
                        f'type: render_mesh\n    params: {{path: "{LION}", size: {SIZE}}}')
    assert "render_mesh" in text
    path = folder / "lion.yaml"
    path.write_text(text)
    return path


class Api:
    def __init__(self, port, token):
        self.port = port
        self.token = token
        self.fresh()

    def fresh(self):
        """A new keep-alive connection (the server closes one left idle for 5 s)."""
        self.conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=600)

    def call(self, method, path, body=None):
        headers = {"X-Relief-Token": self.token}
        data = None
        if body is not None:
            data = json.dumps(body).encode()
            headers["Content-Type"] = "application/json"
        self.conn.request(method, path, data, headers)
        r = self.conn.getresponse()
        payload = r.read()
        if r.status != 200:
            raise RuntimeError(f"{method} {path}: {r.status} {payload[:200]!r}")
        return r, payload


def api_latency(api, node, param, values):
    """Seconds from POST /api/set to the preview's last byte, and seconds of the nodes
    computed for it (the rest is the studio's own cost and the picture), for each value."""
    api.fresh()
    api.call("GET", "/api/status")
    times, nodes = [], []
    for v in values:
        t0 = time.perf_counter()
        _, body = api.call("POST", "/api/set", {"node": node, "param": param, "value": v})
        n = json.loads(body)["change"]
        r, png = api.call("GET", f"/api/preview?node=look&after={n}")
        times.append(time.perf_counter() - t0)
        assert int(r.getheader("X-Relief-Change")) >= n and png[:4] == b"\x89PNG"
        status = json.loads(api.call("GET", "/api/status")[1])
        nodes.append(sum(st["seconds"] for st in status["nodes"].values()
                         if st["state"] == "computed" and st["change"] == n))
    return times, nodes


#: ``until(el, ok)``: a promise resolved once ``ok()`` holds, tested whenever one of ``el``'s
#: attributes changes (the page sets data-painted-at in the frame that shows a result), so the
#: measuring costs the page nothing while it waits (a timer loop woke it every 4 ms).
UNTIL = """const until = (el, ok) => new Promise((resolve) => {
  if (ok()) { resolve(); return; }
  const seen = new MutationObserver(() => { if (ok()) { seen.disconnect(); resolve(); } });
  seen.observe(el, {attributes: true});
});"""


def browser_latency(page, node, param, values):
    """Slider input event -> the new preview painted, measured inside the page, seconds for
    each value."""
    page.locator(f'#graph g[data-node="{node}"]').click()
    slider = page.locator(f'input[type=range][data-param="{param}"]')
    slider.wait_for()
    times = []
    for v in values:  # the sliders of these params are linear: position = value
        took = page.evaluate(
            """async ([param, value]) => {
              %s
              const img = document.getElementById("preview");
              const s = document.querySelector(`input[type=range][data-param="${param}"]`);
              const change = +img.dataset.change;
              const t0 = performance.now();
              // the slider position that gives this value (log or linear scale)
              s.value = String(value);
              s.dispatchEvent(new Event("input", {bubbles: true}));
              const want = change + 1;
              await until(img, () => +img.dataset.change >= want && +img.dataset.paintedAt > t0);
              return (+img.dataset.paintedAt - t0) / 1000;
            }""" % UNTIL, [param, v])
        times.append(took)
        shown = float(page.locator(f'.field[data-param="{param}"] input[type=number]')
                      .input_value())
        assert abs(shown - v) <= 0.01 * abs(v), (param, v, shown)  # the value really changed
    return times


def api_mesh_latency(api, values):
    """Seconds from POST /api/set to the display copy's last byte, to the exact solid's
    (asked for after the display copy), and of the nodes computed, for each value."""
    api.fresh()
    disp, exact, nodes = [], [], []
    for v in values:
        t0 = time.perf_counter()
        _, body = api.call("POST", "/api/set", {"node": "relief", "param": "lambda", "value": v})
        n = json.loads(body)["change"]
        r, glb = api.call("GET", f"/api/mesh?node=solid&after={n}")
        disp.append(time.perf_counter() - t0)
        assert glb[:4] == b"glTF" and int(r.getheader("X-Relief-Change")) >= n

        def computed():  # the nodes computed for change n so far (a later run reads them
            # from memory: "cached"), read after the answer
            status = json.loads(api.call("GET", "/api/status")[1])
            return {k: st["seconds"] for k, st in status["nodes"].items()
                    if st["state"] == "computed" and st["change"] == n}

        seen = computed()  # (a few ms, inside the exact solid's figure)
        if r.getheader("X-Relief-Display"):
            r, glb = api.call("GET", f"/api/mesh?node=solid&after={n}&exact=1")
        exact.append(time.perf_counter() - t0)
        assert glb[:4] == b"glTF" and r.getheader("X-Relief-Display") is None
        nodes.append(sum({**seen, **computed()}.values()))
    return disp, exact, nodes


def browser_mesh_latency(page, values):
    """The lambda slider's input event -> the canvas drew the display copy, and the exact
    solid (the solid node pinned in 3D, the relief node's params shown), seconds for each
    value."""
    disp, exact = [], []
    for v in values:
        d, e = page.evaluate(
            """async (value) => {
              %s
              const c = document.getElementById("canvas3d");
              const s = document.querySelector('input[type=range][data-param="lambda"]');
              const want = +c.dataset.change + 1;
              const t0 = performance.now();
              s.value = String(value);
              s.dispatchEvent(new Event("input", {bubbles: true}));
              await until(c, () => +c.dataset.change >= want && +c.dataset.paintedAt > t0);
              const d = +c.dataset.paintedAt - t0;
              await until(c, () => +c.dataset.change >= want && +c.dataset.exactAt > t0);
              return [d / 1000, (+c.dataset.exactAt - t0) / 1000];
            }""" % UNTIL, v)
        disp.append(d)
        exact.append(e)
    return disp, exact


def first_picture(page, url, n=5):
    """Navigation start -> the first preview painted, on a warm cache; median of ``n``."""
    times = []
    for _ in range(n):
        page.goto(url)
        page.locator("#preview[data-painted-at]").wait_for(timeout=600000)
        times.append(float(page.locator("#preview").get_attribute("data-painted-at")) / 1000)
    return statistics.median(times)


def relief_run(recipe, cache, out, node, param, value):
    t0 = time.perf_counter()
    subprocess.run([sys.executable, str(ROOT / "cli.py"), "run", str(recipe), "--set",
                    f"{node}.{param}={value}", "--cache-dir", str(cache), "--out", str(out), "-q"],
                   check=True, cwd=ROOT)
    return time.perf_counter() - t0


def rounds(api_v, web_v, run_v):
    """The values in ``BASELINE_N`` rounds, each a share of the API's and the browser's
    changes and one baseline run: the baseline is timed among the studio's changes, not after
    them (the machine's speed drifts within minutes, and a ratio of two figures timed apart
    drifts with it)."""
    for j in range(BASELINE_N):
        yield api_v[j::BASELINE_N], web_v[j::BASELINE_N], run_v[j]


def change_values(start, step):
    """New values for the API, the browser and the baseline, spread over ONE range so that
    none of them gets the cheaper or the dearer end of it (a larger sigma_c costs more): the
    API takes the even slider positions start + 2k step, the browser the odd ones, and the
    baseline's runs fall between them (half positions, evenly spread), so every value is
    new to the disk cache."""
    api = [round(start + step * 2 * k, 6) for k in range(N)]
    web = [round(start + step * (2 * k + 1), 6) for k in range(N)]
    run = [round(start + step * (round(2 * N * (j + 0.5) / BASELINE_N) + 0.5), 6)
           for j in range(BASELINE_N)]
    return api, web, run


def run_case(name, recipe, tmp: pathlib.Path, browser, only=()):
    from graph.params import PRESET_DIR
    from graph.cache import DiskStore, MemoryStore
    from graph.live import Session
    from graph.registry import default_registry
    from studio.server import Studio, bind_socket, start_in_thread

    cache = tmp / f"cache-{name}"
    store = MemoryStore(DiskStore(cache), write_behind=True)
    session = Session(recipe, default_registry(), store, preset_search=[PRESET_DIR])
    sock = bind_socket("127.0.0.1", 0)
    port = sock.getsockname()[1]
    studio = Studio(session, out_dir=tmp / f"out-{name}", port=port)
    stop = start_in_thread(studio, sock, stop_after=3000)
    rows = []
    warm = None
    try:
        api = Api(port, studio.token)
        t0 = time.perf_counter()
        api.call("GET", "/api/preview?node=look&after=0")
        first = time.perf_counter() - t0
        page = None
        url = f"http://127.0.0.1:{port}/?token={studio.token}"
        if browser is not None:
            page = browser.new_page(viewport={"width": 1500, "height": 1000}, bypass_csp=True)
        for label, node, param, start, step, goal in PARAMS:
            if only and label not in only:
                continue
            api_t, nodes_t, web_t, base_t = [], [], [], []
            for api_v, web_v, run_v in rounds(*change_values(start, step)):
                park(page)
                times, nodes = api_latency(api, node, param, api_v)
                api_t += times
                nodes_t += nodes
                if page is not None:
                    open_pinned(page, url, "look")
                    web_t += browser_latency(page, node, param, web_v)
                store.flush()  # the studio's cache writes wait for idle moments: not now
                base_t.append(relief_run(recipe, cache, tmp / f"cli-{name}", node, param, run_v))
            api_s, nodes_s, base = map(statistics.median, (api_t, nodes_t, base_t))
            web_s = statistics.median(web_t) if web_t else None
            rows.append([name, label, nodes_s, api_s, web_s if web_s is not None else "n/a", base,
                         api_s / base, (web_s / base) if web_s is not None else "n/a", goal,
                         "yes" if max(api_s, web_s or 0) <= goal and
                         max(api_s, web_s or 0) <= 0.25 * base else "no"])
            print(rows[-1], flush=True)
        if not only or "mesh" in only:
            rows += mesh_rows(name, recipe, tmp, api, page, url, store, cache)
        if page is not None:
            warm = first_picture(page, url)
            page.close()
    finally:
        stop()
        session.close()
        store.close()
    return rows, first, warm


def open_pinned(page, url, node, shown=None):
    """The studio's page opened at ``url`` with ``node`` shown (``shown``: the selector that
    tells it is, if any) and pinned, so that it stays shown while another node's params are."""
    page.goto(url)
    page.locator("#preview[data-change]").wait_for(timeout=600000)
    page.locator(f'#graph g[data-node="{node}"]').click()
    if shown:
        page.locator(shown).wait_for(state="attached", timeout=600000)
    page.locator("#pin").click()


def park(page):
    """The page away from the studio while the API is timed: an open page draws every status
    event, and in this software-rendered chromium a frame costs ~0.1 s of CPU beside the
    nodes (the browser rows include what their own page costs)."""
    if page is not None:
        page.goto("about:blank")


def mesh_rows(name, recipe, tmp, api, page, url, store, cache):
    """The 3D rows: a lambda change to the solid shown (display copy, exact solid)."""
    start, step = MESH_LAMBDA
    api.fresh()
    api.call("GET", "/api/mesh?node=solid&after=0&exact=1")  # the solid made once (warm)
    got = {k: [] for k in ("api_d", "api_e", "nodes", "web_d", "web_e", "base")}
    for api_v, web_v, run_v in rounds(*change_values(start, step)):
        park(page)
        for k, v in zip(("api_d", "api_e", "nodes"), api_mesh_latency(api, api_v)):
            got[k] += v
        if page is not None:
            open_pinned(page, url, "solid", '#canvas3d[data-exact="1"]')
            page.locator('#graph g[data-node="relief"]').click()
            page.locator('input[type=range][data-param="lambda"]').wait_for()
            for k, v in zip(("web_d", "web_e"), browser_mesh_latency(page, web_v)):
                got[k] += v
        store.flush()
        got["base"].append(relief_run(recipe, cache, tmp / f"cli-{name}", "relief", "lambda",
                                      run_v))
    med = {k: statistics.median(v) if v else None for k, v in got.items()}
    api_d, api_e, nodes_s, base = med["api_d"], med["api_e"], med["nodes"], med["base"]
    web_d, web_e = med["web_d"], med["web_e"]
    goal_d, goal_e, ratio = MESH_GOALS
    rows = []
    for label, a, w, goal in (("lambda -> 3D display copy", api_d, web_d, goal_d),
                              ("lambda -> 3D exact solid", api_e, web_e, goal_e)):
        worst = max(a, w or 0)
        rows.append([name, label, nodes_s or "n/a", a, w if w is not None else "n/a", base,
                     a / base,
                     (w / base) if w is not None else "n/a", goal,
                     "yes" if worst <= goal and worst <= ratio * base else "no"])
        print(rows[-1], flush=True)
    return rows


def one_case(name: str, only=()) -> dict:
    """One case in this process, as `relief studio` serves one recipe: its rows, the first
    preview's seconds and why the browser was not measured (if it was not)."""
    from graph.runtime import keep_freed_memory

    keep_freed_memory()  # what `relief studio` does first (cli.main): graph/runtime.py
    browser = pw = None
    why = ""
    try:
        from playwright.sync_api import sync_playwright

        if CHROMIUM.is_file():
            pw = sync_playwright().start()
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        else:
            why = f"{CHROMIUM} is absent"
    except ImportError:
        why = "playwright is absent"
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench-studio-"))
    try:
        recipe = (demo_recipe if name == "demo" else lion_recipe)(tmp)
        rows, first, warm = run_case(name, recipe, tmp, browser, only)
    finally:
        if browser is not None:
            browser.close()
            pw.stop()
        shutil.rmtree(tmp, ignore_errors=True)
    return {"rows": rows, "first": first, "warm": warm, "why": why}


def main(argv=None):
    """``bench_studio.py [CASE ...] [PARAM ...]`` runs only those (for development: the table
    is then printed, not saved); no arguments = everything, saved. Each case runs in a process
    of its own, as `relief studio` serves one recipe a process (``--case NAME`` is that
    process: it prints its result as JSON)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--case"]:
        result = one_case(argv[1], set(argv[2:]))
        print("RESULT " + json.dumps(result), flush=True)
        return
    only_cases = {a for a in argv if a in ("demo", "lion")}
    only = {a for a in argv if a in {p[0] for p in PARAMS} | {"mesh"}}
    unknown = set(argv) - only_cases - only
    if unknown:
        raise SystemExit(f"unknown case or param: {sorted(unknown)[0][:40]}")
    rows, firsts, warms, why = [], [], [], ""
    load = [os.getloadavg()[0]]
    names = ["demo"] + (["lion"] if LION.is_file() else [])
    for name in names:
        if only_cases and name not in only_cases:
            continue
        run = subprocess.run([sys.executable, str(pathlib.Path(__file__).resolve()), "--case",
                              name, *sorted(only)], capture_output=True, text=True, cwd=ROOT)
        sys.stderr.write(run.stderr[-4000:])
        got = [ln for ln in run.stdout.splitlines() if ln.startswith("RESULT ")]
        if run.returncode != 0 or not got:
            raise SystemExit(f"the {name} case failed (exit {run.returncode})")
        result = json.loads(got[-1][len("RESULT "):])
        for row in result["rows"]:
            print(row, flush=True)
        rows += result["rows"]
        firsts.append(f"{name} {result['first']:.1f} s")
        if result["warm"] is not None:
            warms.append(f"{name} {result['warm']:.2f} s")
        why = why or result["why"]
    load.append(os.getloadavg()[0])
    body = table(["case (1024 px)", "change", "nodes s", "studio API s", "studio browser s",
                  "relief run --set s", "API / run", "browser / run", "goal s", "goals met"],
                 rows)
    body += (f"\n\nMedians of {N} changes each (values never used before, so the changed "
             "nodes really compute; the API, the browser and the baseline take values from "
             f"the same range, interleaved); the baseline is the median of {BASELINE_N} runs of "
             "`relief run --set` on the same disk cache, each timed after a share of the "
             "API's and the browser's changes (in rounds, so that the machine's drift meets "
             "the three alike) (a new process: start-up, kernels "
             "loaded, the changed nodes, the mesh and the outputs written). \"nodes s\" is "
             "the time of the nodes the studio computed for an API change (median; no page "
             "open meanwhile: in this software-rendered chromium each status event a page "
             "draws costs ~0.1 s of CPU beside the nodes, which the browser rows include): the rest "
             "of the API figure is the studio's own cost (HTTP, planning, the PNG; for the 3D rows "
             "the nodes of the exact solid: the solve and the mesh). Goals: "
             "lambda, beta and alpha <= 0.5 s, sigma_c <= 1.5 s, and at most 0.25 x the "
             "baseline. The 3D rows: a lambda change until the solid is shown, over the API "
             "(/api/set, then /api/mesh until its last byte: the display copy, then exact=1) "
             "and in chromium (WebGL through SwiftShader, until the canvas has drawn it); "
             f"goals {MESH_GOALS[0]:g} s for the display copy, {MESH_GOALS[1]:g} s for the "
             f"exact solid, and at most {MESH_GOALS[2]:g} x the baseline (`relief run --set` "
             "writing the STL, values from the same range). Each case runs in a process of its "
             "own (one recipe a studio). First preview after start (everything computed, cold "
             f"cache): {', '.join(firsts)}. First picture after opening the page on a warm "
             f"cache (navigation start to the preview painted, median of 5; goal "
             f"{FIRST_GOAL:g} s): {', '.join(warms) or 'not measured'}. "
             f"Load average (1 min) at the start and the end: {load[0]:.1f}, {load[1]:.1f} "
             f"on {os.cpu_count()} cores."
             + (f" Browser: not measured ({why})." if why else ""))
    if argv:
        print(body)
        return
    write_section("studio", "Studio: a param change to the new preview and the 3D view", body)


if __name__ == "__main__":
    main()
