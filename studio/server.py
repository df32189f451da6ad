"""The studio's web app: a small JSON API, an event stream and the static page (Starlette).

Every request must carry the session's token (``?token=`` or the ``X-Relief-Token`` header),
a Host header naming this server (against DNS rebinding), and no Origin other than this
server's own (against requests from other sites). A refused or bad request gets a 4xx answer
with a one-line JSON error ``{"error": "..."}``; a mistake in a value gets the message the
command line prints for it. Files are written only inside the recipe's folder (save, save as,
painted masks) and the output folder (export). The server is routes and HTTP only: what a
request does to the recipe is a public method of the live session (graph/live.py).

API (documented in docs/studio.md; module scripts at ``/m/TOKEN/NAME.js``):

- ``GET /api/graph``: nodes, ports, wires, params with values and declarations;
- ``POST /api/set`` ``{"node", "param", "value", "gesture"?}`` -> ``{"change": N}`` at once
  (changes of one gesture are one undo step);
- ``GET /api/preview?node=ID&after=N[&port=P&azimuth=A&elevation=E&size=S]``: a PNG of the
  node's output once its result reflects change N;
- ``GET /api/status``; ``GET /api/events`` (server-sent events: the status on every update);
- ``POST /api/save`` ``{"path"?}``; ``POST /api/export``; ``POST /api/undo``, ``/api/redo``;
- ``GET /api/mesh?node=ID&after=N[&port=P&exact=1]``: a GLB (metres, +y up) of the node's
  mesh, or of a height's relief as the ``mesh`` node makes it with its defaults; a display
  copy (header ``X-Relief-Display``) unless ``exact=1`` or the exact solid is at hand;
- ``GET /api/values?node=ID&after=N[&port=P]``: a height or normals output as float32 (and
  the heights in mm where a ``mesh`` node reads it), for measuring in the page;
- ``POST /api/history`` ``{"steps": K}``; ``GET /api/presets``; ``POST /api/preset``
  ``{"name"}``; ``GET /api/file?name=REL``: a file the last export wrote;
- ``POST /api/mask`` ``{"name", "png", "node"?, "port"?}`` (base64): a painted mask written
  beside the recipe and wired into ``node.port`` (an input of type mask) through its own
  ``load_mask`` node or a new one (with ``node`` alone, a ``load_mask`` node's path is set).
"""

from __future__ import annotations

import asyncio
import base64
import functools
import hmac
import json
import os
import pathlib
import re
import secrets
import threading
from collections import OrderedDict
from urllib.parse import quote

import networkx as nx
import numpy as np
from starlette.applications import Starlette
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import JSONResponse, Response, StreamingResponse
from starlette.routing import Route

from graph.context import Context
from graph.errors import OverrideError, SettingError, UserError, did_you_mean
from graph.files import atomic_path
from graph.live import Session, error_info
from graph.plan import Source

from . import previews
from .recipe_edit import edit_nodes, edit_values

STATIC = pathlib.Path(__file__).resolve().parent / "static"
MAX_BODY = 32 << 20  # a painted mask of a large picture, base64, fits
PREVIEW_TIMEOUT = 600.0
EVENTS_SECONDS = 300.0  # one event stream lasts this long; the page's EventSource reconnects
#: at most one status event in this many seconds: each one the page draws is a frame, which a
#: software-rendered browser paid ~0.1 s of CPU for (beside the computing nodes, on 2 cores)
EVENTS_GAP = 0.25
EVENTS_POLL = 0.05  # how often a stream looks at the session's status version
MAX_STREAMS = 16  # event streams open at once (each page keeps one)
# file names the studio writes beside the recipe, matched whole (fullmatch: no final newline)
MASK_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,95}\.png")
RECIPE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9 ._-]{0,95}\.ya?ml")
MODULE_NAME = re.compile(r"(three/)?[A-Za-z0-9][A-Za-z0-9._-]{0,60}\.js")
MODULES = "/m/"  # module scripts: /m/TOKEN/NAME.js, so that their relative imports carry it
MESH_TYPES = ("mesh", "height")  # the port types the 3D view shows
SIZE_ERROR = "inputs of different sizes meet here"  # graph/execute.py's message
GLB_KEPT, GLB_BYTES = 8, 256 << 20  # meshes kept for the 3D view: at most so many, so large
MASK_TYPE = "mask"  # the port type a painted picture feeds
LOADER = "load_mask"  # the node type that reads a painted picture


def new_token() -> str:
    return secrets.token_urlsafe(24)


def _one_line(text: str, limit: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def error(status: int, message: str, **extra) -> JSONResponse:
    return JSONResponse({"error": _one_line(message), **extra}, status_code=status)


def user_error(exc: BaseException, status: int = 400) -> JSONResponse:
    info = error_info(exc)
    info["error"] = _one_line(info["error"])
    return JSONResponse(info, status_code=status)


class _BodyTooLarge(Exception):
    pass


class Guard:
    """ASGI middleware: token, Host and Origin checks on every request; bounded bodies.

    A body is counted as it arrives, whatever its headers say (a chunked upload declares no
    length): past ``MAX_BODY`` bytes the request is answered 413 and nothing more is read."""

    def __init__(self, app, studio: "Studio"):
        self.app = app
        self.studio = studio

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        problem = self.studio.refuse(scope, headers)
        if problem is not None:
            status, message = problem
            return await error(status, message)(scope, receive, send)
        seen = 0
        started = False

        async def counted():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > MAX_BODY:
                    raise _BodyTooLarge
            return message

        async def sending(message):
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            return await self.app(scope, counted, sending)
        except _BodyTooLarge:
            if started:
                raise
            return await error(413, f"refused: the request body is larger than {MAX_BODY} "
                                    "bytes")(scope, receive, send)


class Studio:
    """The app's state: the session, the token, the hosts it answers to, where it writes."""

    def __init__(self, session: Session, *, token: str | None = None, out_dir=None,
                 hosts=("127.0.0.1", "localhost"), port: int | None = None,
                 any_ip: bool = False):
        self.session = session
        self.token = token or new_token()
        self.out_dir = pathlib.Path(out_dir) if out_dir else pathlib.Path("out") / \
            session.recipe.name
        self.hosts = set(hosts)
        self.port = port
        self.any_ip = any_ip  # listening on 0.0.0.0 or ::
        self.closing = False  # set when the server stops: event streams end
        self.streams = 0  # event streams open now (counted on the event loop)
        self._png: OrderedDict = OrderedDict()  # (result key, port, options) -> PNG bytes
        self._png_lock = threading.Lock()
        self._glb: OrderedDict = OrderedDict()  # (what, result key, ...) -> (GLB, headers)
        self._exact: dict = {}  # (node, port) -> (lineage, key of its exact GLB)
        self.painted: set[pathlib.Path] = set()  # masks painted in this studio (resolved)
        self.exported: dict[str, pathlib.Path] = {}  # files the last export wrote
        self.app = self._build()

    # -- checks --------------------------------------------------------------------------------
    def allowed_hosts(self) -> set[str]:
        out = set()
        for h in self.hosts:
            name = f"[{h}]" if ":" in h and not h.startswith("[") else h
            out.add(name)
            if self.port:
                out.add(f"{name}:{self.port}")
        return out

    def host_ok(self, host: str) -> bool:
        if host in self.allowed_hosts():
            return True
        if not self.any_ip:
            return False
        # listening on every address: an address typed as an IP literal is safe (DNS rebinding
        # needs a name), as is this machine's own name
        import ipaddress
        import socket

        name, _, port = host.rpartition(":") if not host.endswith("]") else (host, "", "")
        if self.port and port and port != str(self.port):
            return False
        name = name.strip("[]")
        try:
            ipaddress.ip_address(name)
            return True
        except ValueError:
            return name == socket.gethostname().lower()

    def refuse(self, scope, headers) -> tuple[int, str] | None:
        host = headers.get("host", "").lower()
        if not self.host_ok(host):
            return 403, f"refused: Host '{host[:60]}' is not this server's address"
        origin = headers.get("origin")
        if origin is not None:
            o = origin.lower()
            if o not in (f"http://{host}", f"https://{host}"):
                return 403, f"refused: requests from origin '{origin[:60]}' are not accepted"
        token = headers.get("x-relief-token")
        path = scope.get("path", "")
        if token is None and path.startswith(MODULES):
            token = path[len(MODULES):].split("/", 1)[0]
        if token is None:
            from urllib.parse import parse_qs

            qs = parse_qs(scope.get("query_string", b"").decode("latin-1"))
            token = (qs.get("token") or [None])[0]
        if token is None:
            return 401, "refused: the session token is missing (open the URL that relief " \
                        "studio printed)"
        if not hmac.compare_digest(token.encode("utf-8", "replace"), self.token.encode()):
            return 403, "refused: the session token is wrong"
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > MAX_BODY):
            return 413, f"refused: the request body is larger than {MAX_BODY} bytes"
        return None

    def inside(self, path: pathlib.Path, folder: pathlib.Path, flag: str) -> pathlib.Path:
        p = path.resolve()
        if not p.is_relative_to(folder.resolve()):
            raise SettingError(f"{path} is outside {folder}: the studio writes only inside "
                               "the recipe's folder and the output folder", field=flag)
        return p

    # -- app -----------------------------------------------------------------------------------
    def _build(self) -> Starlette:
        routes = [
            Route("/", self.page),
            Route("/static/{name}", self.static),
            Route("/api/graph", self.graph),
            Route("/api/set", self.set, methods=["POST"]),
            Route("/api/preview", self.preview),
            Route("/api/status", self.status),
            Route("/api/events", self.events),
            Route("/api/save", self.save, methods=["POST"]),
            Route("/api/export", self.export, methods=["POST"]),
            Route("/api/undo", self.undo, methods=["POST"]),
            Route("/api/redo", self.redo, methods=["POST"]),
            Route("/api/mask", self.mask, methods=["POST"]),
            Route("/api/mesh", self.mesh),
            Route("/api/values", self.values),
            Route("/api/history", self.goto, methods=["POST"]),
            Route("/api/presets", self.presets),
            Route("/api/preset", self.preset, methods=["POST"]),
            Route("/api/file", self.file),
            Route(MODULES + "{token}/{name:path}", self.module),
        ]

        async def not_found(request, exc):
            return error(404, f"no such page: {request.url.path[:80]}")

        async def not_allowed(request, exc):
            return error(405, f"{request.method} is not accepted on {request.url.path[:80]}")

        async def crashed(request, exc):
            if isinstance(exc, _BodyTooLarge):
                raise exc  # answered 413 by the guard
            return error(500, f"internal error: {type(exc).__name__}: {_one_line(exc, 120)}")

        app = Starlette(routes=routes, exception_handlers={404: not_found, 405: not_allowed,
                                                            Exception: crashed})
        app.add_middleware(Guard, studio=self)
        return app

    async def _json(self, request: Request) -> dict:
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError):
            raise _Bad("the request body is not valid JSON") from None
        except RecursionError:
            raise _Bad("the request body is nested too deeply") from None
        if not isinstance(body, dict):
            raise _Bad("the request body must be a JSON object")
        return body

    # -- page ----------------------------------------------------------------------------------
    async def page(self, request: Request):
        html = (STATIC / "index.html").read_text(encoding="utf-8")
        html = html.replace("{{TOKEN}}", self.token)
        return Response(html, media_type="text/html; charset=utf-8",
                        headers={"Cache-Control": "no-store",
                                 "Content-Security-Policy": "default-src 'self'; img-src 'self' "
                                 "blob: data:; style-src 'self'; script-src 'self'",
                                 "Referrer-Policy": "no-referrer"})

    async def static(self, request: Request):
        name = request.path_params["name"]
        kinds = {".js": "text/javascript", ".css": "text/css", ".svg": "image/svg+xml"}
        path = STATIC / name
        if "/" in name or name.startswith(".") or path.suffix not in kinds or not path.is_file():
            return error(404, f"no such file: {name[:60]}")
        return Response(path.read_bytes(), media_type=kinds[path.suffix],
                        headers={"Cache-Control": "no-store"})

    async def module(self, request: Request):
        """A module script (the page's 3D view and the vendored three.js) at
        ``/m/TOKEN/NAME.js`` or ``/m/TOKEN/three/NAME.js``: the token is in the path, so that
        the scripts' relative imports carry it (the guard has checked it)."""
        name = request.path_params["name"]
        path = STATIC / name
        if not MODULE_NAME.fullmatch(name) or ".." in name or not path.is_file():
            return error(404, f"no such file: {name[:60]}")
        return Response(path.read_bytes(), media_type="text/javascript",
                        headers={"Cache-Control": "no-store"})

    # -- API -----------------------------------------------------------------------------------
    async def graph(self, request: Request):
        return JSONResponse(describe(self.session))

    async def set(self, request: Request):
        try:
            body = await self._json(request)
            for key in ("node", "param", "value"):
                if key not in body:
                    raise _Bad(f"the body needs '{key}' (it has "
                               f"{', '.join(map(str, body)) or 'nothing'})")
            gesture = body.get("gesture")
            if gesture is not None and not (isinstance(gesture, str) and len(gesture) <= 64):
                raise _Bad("'gesture' is a string of at most 64 characters")
            change = await run_in_threadpool(
                functools.partial(self.session.set, body["node"], body["param"], body["value"],
                                  gesture=gesture))
        except _Bad as exc:
            return error(400, str(exc))
        except UserError as exc:
            return user_error(exc, 400)
        return JSONResponse({"change": change})

    async def undo(self, request: Request):
        return await self._history(self.session.undo, "nothing to undo")

    async def redo(self, request: Request):
        return await self._history(self.session.redo, "nothing to redo")

    async def _history(self, fn, empty):
        try:
            change = await run_in_threadpool(fn)
        except UserError as exc:
            return user_error(exc, 409)
        if change is None:
            return error(409, empty)
        return JSONResponse({"change": change})

    async def preview(self, request: Request):
        q = request.query_params
        try:
            nid, after = _node_after(q, "preview")
            azimuth = _number(q, "azimuth", 315.0, float, -360.0, 720.0)
            elevation = _number(q, "elevation", 45.0, float, 0.0, 90.0)
            size = _number(q, "size", 1024, int, 16, 4096)
        except _Bad as exc:
            return error(400, str(exc))
        result = await self._result(nid, after)
        if isinstance(result, Response):
            return result
        port = q.get("port") or next(iter(result.types))
        if port not in result.types:
            return error(400, f"node '{nid}' has no output '{port[:40]}'; outputs: "
                              f"{', '.join(result.types)}")
        ckey = (result.key, port, azimuth, elevation, size)
        with self._png_lock:
            png = self._png.get(ckey)
        if png is None:
            rgb = await run_in_threadpool(previews.picture, result.types[port],
                                          result.values[port], azimuth=azimuth,
                                          elevation=elevation, longest=size)
            png = await run_in_threadpool(previews.preview_png, rgb)
            with self._png_lock:
                self._png[ckey] = png
                while len(self._png) > 64:
                    self._png.popitem(last=False)
        headers = {"X-Relief-Change": str(result.change), "Cache-Control": "no-store",
                   "X-Relief-Type": result.types[port]}
        shape = getattr(result.values[port], "shape", None)
        if shape is not None and len(shape) >= 2:
            headers["X-Relief-Size"] = f"{shape[1]} {shape[0]}"  # full size, width height
        return Response(png, media_type="image/png", headers=headers)

    async def _result(self, nid, after, retried: bool = False):
        """The node's :class:`NodeValues` once they reflect change ``after``, or the 4xx/5xx
        answer: 404 for an unknown node, 409 for a change not made, 422 when a node fails. A
        mask painted here that no longer has its input's size (the size changed) is rescaled
        to it, with a warning, and the request tried again once."""
        try:
            fut = self.session.request(nid, after)
        except UserError as exc:
            return user_error(exc, 404 if exc.field == "node" else 409)
        try:
            return await asyncio.wait_for(asyncio.wrap_future(fut), PREVIEW_TIMEOUT)
        except asyncio.TimeoutError:
            return error(504, f"the preview of '{nid}' took longer than {PREVIEW_TIMEOUT:g} s")
        except UserError as exc:
            if not retried and SIZE_ERROR in str(exc) and \
                    await run_in_threadpool(self._follow_size, exc.node, after):
                return await self._result(nid, after, retried=True)
            return user_error(exc, 422)
        except Exception as exc:  # noqa: BLE001 - an internal fault of a node, shown by its node
            return user_error(exc, 500)

    def _follow_size(self, nid, after) -> bool:
        """Rescale the masks painted in this studio that node ``nid`` reads to the size of
        its other map inputs (nearest neighbour); True if one was rescaled."""
        from PIL import Image

        s = self.session
        now = s.snapshot()
        step = now.plan.step(nid)
        if step is None:
            return False
        painted, sizes = [], set()
        for port, src in step.inputs.items():
            up = now.recipe.nodes.get(src.node)
            spec = s.registry.get(up.type) if up else None
            if spec is not None and spec.type == LOADER:
                p = pathlib.Path(now.plan.step(src.node).params["path"] or "").resolve()
                if p in self.painted:
                    painted.append(p)
                    continue
            try:
                v = s.result(src.node, after, timeout=PREVIEW_TIMEOUT).values[src.port]
            except Exception:  # noqa: BLE001 - then there is nothing to follow
                return False
            shape = getattr(v, "shape", None)
            if shape is not None and len(shape) >= 2:
                sizes.add((int(shape[1]), int(shape[0])))
        if len(sizes) != 1 or not painted:
            return False
        (w, h), = sizes
        done = False
        for p in painted:
            with Image.open(p) as img:
                old = img.size
                if old == (w, h):
                    continue
                new = img.convert("L").resize((w, h), Image.NEAREST)
            with atomic_path(p) as tmp:
                new.save(tmp, format="PNG")
            s.warn(f"the painted mask {p.name} was {old[0]}x{old[1]}: rescaled to {w}x{h} to "
                   f"follow its input's new size (node '{nid}')")
            done = True
        return done

    def _mesh_source(self, nid: str, port: str | None):
        """(port, its type) of the node's output the 3D view shows: ``port`` or the first
        output of type mesh, else of type height; a 400 answer if there is none."""
        s = self.session
        entry = s.entry(nid)
        if entry is None:
            return None
        outs = s.registry.get(entry.type).outputs
        if port is not None:
            out = next((o for o in outs if o.name == port), None)
            if out is None or out.type not in MESH_TYPES:
                return error(400, f"node '{nid}' has no mesh or height output "
                                  f"'{str(port)[:40]}'; its outputs: "
                                  + ", ".join(f"{o.name}: {o.type}" for o in outs))
            return out.name, out.type
        for kind in MESH_TYPES:
            out = next((o for o in outs if o.type == kind), None)
            if out is not None:
                return out.name, out.type
        return error(400, f"node '{nid}' has no mesh or height output to show in 3D; its "
                          "outputs: " + ", ".join(f"{o.name}: {o.type}" for o in outs))

    def _glb_cached(self, key, make):
        with self._png_lock:
            got = self._glb.get(key)
            if got is not None:
                self._glb.move_to_end(key)
                return got
        got = make()
        with self._png_lock:
            self._glb[key] = got
            while len(self._glb) > 1 and (len(self._glb) > GLB_KEPT or sum(
                    len(v[0]) for v in self._glb.values()) > GLB_BYTES):
                self._glb.popitem(last=False)
        return got

    async def mesh(self, request: Request):
        """The 3D view's mesh as a GLB (see the module's docstring and docs/studio.md)."""
        q = request.query_params
        s = self.session
        try:
            nid, after = _node_after(q, "mesh")
            exact = q.get("exact", "") in ("1", "true", "yes")
        except _Bad as exc:
            return error(400, str(exc))
        src = self._mesh_source(nid, q.get("port"))
        if src is None:  # an unknown node: answered as the preview answers it
            got = await self._result(nid, after)
            return got if isinstance(got, Response) else error(404, f"no node '{nid[:40]}'")
        if isinstance(src, Response):
            return src
        if after > s.change:
            return error(409, f"change {after} has not been made (the last is {s.change})")
        port, ptype = src
        change, lineage = s.change, s.lineage(nid)
        known = self._exact.get((nid, port))
        if known is not None and known[0] == lineage:
            with self._png_lock:
                got = self._glb.get(known[1])
            if got is not None:
                return self._glb_response(got, change, None)
        if not exact:
            shown = await self._display(nid, port, ptype, after)
            if isinstance(shown, Response) or shown is not None:
                return shown
        result = await self._result(nid, after)
        if isinstance(result, Response):
            return result
        value = result.values[port]
        try:
            if ptype == "mesh":
                key = ("exact", result.key, port)
                entry = s.entry(nid)  # a mesh node's solid is checked by the node
                checked = entry is not None and entry.type == previews.MESH_NODE
                got = await run_in_threadpool(self._glb_cached, key,
                                              lambda: previews.glb_answer(value, checked))
            else:
                key = ("relief", result.key, port)
                params = self._mesh_defaults()
                got = await run_in_threadpool(self._glb_cached, key, lambda: previews.glb_answer(
                    previews.relief_solid(value, None, params)))
        except UserError as exc:
            return user_error(exc, 422)
        if s.change == result.change:
            self._exact[(nid, port)] = (s.lineage(nid), key)
        return self._glb_response(got, result.change, None)

    def _mesh_defaults(self) -> dict:
        spec = self.session.registry.get(previews.MESH_NODE)
        return {d.name: d.default for d in spec.params}

    async def _display(self, nid, port, ptype, after):
        """The display copy of a relief's solid (a ``mesh`` node's, or a height's with the
        mesh node's defaults), or None when the exact solid is as quick (a small picture, or
        a mesh made by another kind of node). The exact solid is asked for once the copy is
        sent, so that it follows."""
        s = self.session
        step = s.snapshot().plan.step(nid)
        if ptype == "mesh":
            if step.spec.type != previews.MESH_NODE or "height" not in step.inputs:
                return None
            hsrc, msrc = step.inputs["height"], step.inputs.get("mask")
            params = dict(step.params)
        else:
            hsrc, msrc, params = Source(nid, port), None, self._mesh_defaults()
        height = await self._result(hsrc.node, after)
        if isinstance(height, Response):
            return height
        h = height.values[hsrc.port]
        k = previews.display_step(np.shape(h))
        if k == 1:
            return None
        mask, mkey = None, None
        if msrc is not None:
            got = await self._result(msrc.node, after)
            if isinstance(got, Response):
                return got
            mask, mkey = got.values[msrc.port], got.key
        key = ("display", height.key, hsrc.port, mkey, repr(sorted(params.items())), k)
        try:
            got = await run_in_threadpool(self._glb_cached, key, lambda: previews.glb_answer(
                previews.relief_solid(h, mask, params, k)))
        except UserError as exc:
            return user_error(exc, 422)
        spacing = params["width_mm"] * k / np.shape(h)[1]
        answer = self._glb_response(got, height.change, f"simplified to {spacing:.2g} mm")
        if ptype == "mesh":  # the exact solid, on the worker once the copy is sent (not before:
            # its kernels would hold the interpreter while the copy is made and sent)
            answer.background = BackgroundTask(s.request, nid, after)
        return answer

    @staticmethod
    def _glb_response(got, change, display):
        data, facts = got
        headers = {"X-Relief-Change": str(change), "Cache-Control": "no-store", **facts}
        if display:
            headers["X-Relief-Display"] = display
        return Response(data, media_type="model/gltf-binary", headers=headers)

    async def values(self, request: Request):
        """A height or normals output as float32, row by row (H x W, or H x W x 3), then,
        where a ``mesh`` node reads the height, the heights in mm (H x W, NaN off the solid)
        and the header ``X-Relief-Mm`` ``{node, px_mm}``."""
        q = request.query_params
        try:
            nid, after = _node_after(q, "values")
        except _Bad as exc:
            return error(400, str(exc))
        result = await self._result(nid, after)
        if isinstance(result, Response):
            return result
        port = q.get("port") or next(iter(result.types))
        if result.types.get(port) not in ("height", "normals"):
            return error(400, f"values are given for height and normals outputs; "
                              f"'{nid}.{port[:40]}' is "
                              f"{result.types.get(port, 'not an output')}")
        arr = np.ascontiguousarray(result.values[port], dtype="<f4")
        headers = {"X-Relief-Change": str(result.change), "Cache-Control": "no-store",
                   "X-Relief-Type": result.types[port],
                   "X-Relief-Size": f"{arr.shape[1]} {arr.shape[0]}"}
        body = arr.tobytes()
        if result.types[port] == "height":
            mm = await self._mm(nid, port, arr, after)
            if mm is not None:
                zmm, px, reader = mm
                body += np.ascontiguousarray(zmm, dtype="<f4").tobytes()
                headers["X-Relief-Mm"] = json.dumps({"node": reader, "px_mm": px})
        return Response(body, media_type="application/octet-stream", headers=headers)

    async def _mm(self, nid, port, height, after):
        """Heights in mm as the first ``mesh`` node reading ``nid.port`` maps them."""
        now = self.session.snapshot()
        for step in now.plan.steps:
            src = step.inputs.get("height")
            if step.spec.type != previews.MESH_NODE or src is None or \
                    (src.node, src.port) != (nid, port):
                continue
            mask = None
            if "mask" in step.inputs:
                got = await self._result(step.inputs["mask"].node, after)
                if isinstance(got, Response):
                    return None
                mask = got.values[step.inputs["mask"].port]
            try:
                out = await run_in_threadpool(previews.height_mm, height, mask, dict(step.params))
            except UserError:
                return None
            return None if out is None else (*out, step.id)
        return None

    async def goto(self, request: Request):
        try:
            body = await self._json(request)
            steps = body.get("steps")
            if not isinstance(steps, int) or isinstance(steps, bool):
                raise _Bad("the body needs 'steps': how many undo steps stay done")
            change = await run_in_threadpool(self.session.goto, steps)
        except _Bad as exc:
            return error(400, str(exc))
        except UserError as exc:
            return user_error(exc, 409)
        return JSONResponse({"change": change if change is not None else self.session.change})

    def _preset_search(self):
        from graph.params import PRESET_DIR

        s = self.session
        return [s.recipe.folder / "presets", *(s.preset_search or [PRESET_DIR])]

    async def presets(self, request: Request):
        """The presets the recipe can use: name, description, and whether a node of the
        recipe has a type the preset sets."""
        from graph.params import available_presets, load_preset

        s = self.session
        types = {e.type for e in s.recipe.nodes.values()}
        out = []
        for name in sorted(available_presets(self._preset_search())):
            try:
                pre = load_preset(name, self._preset_search(), s.recipe.folder, s.registry)
            except UserError:
                continue
            out.append({"name": name, "description": pre.description,
                        "applies": sorted(t for t in pre.params if t in types),
                        "recipes": list(pre.recipes or [])})
        return JSONResponse({"presets": out})

    async def preset(self, request: Request):
        """Apply a preset live: each of its values to every node of its type, as one undo
        step."""
        from graph.params import load_preset

        s = self.session
        try:
            body = await self._json(request)
            name = body.get("name")
            if not isinstance(name, str) or not RECIPE_NAME.fullmatch(name + ".yaml"):
                raise _Bad("a preset is named by a name of at most 90 letters, digits, '.', "
                           "'_' or '-'")
            pre = load_preset(name, self._preset_search(), s.recipe.folder, s.registry,
                              field="name")
            values = [(nid, k, v) for nid, e in s.recipe.nodes.items()
                      for k, v in pre.params.get(e.type, {}).items()]
            if not values:
                raise _Bad(f"preset '{name}' sets none of this recipe's node types")
            change = await run_in_threadpool(
                functools.partial(s.set_many, values, label=f"preset {name}"))
        except _Bad as exc:
            return error(400, str(exc))
        except UserError as exc:
            return user_error(exc, 400)
        return JSONResponse({"change": change, "set": [f"{n}.{k}" for n, k, _ in values]})

    async def file(self, request: Request):
        """A file the last export wrote (and only those), inside the output folder."""
        name = request.query_params.get("name", "")
        path = self.exported.get(name)
        if path is None:
            return error(404, f"no exported file '{name[:60]}' (Export lists what it wrote)")
        p = path.resolve()
        if not p.is_relative_to(self.out_dir.resolve()) or not p.is_file():
            return error(404, f"no exported file '{name[:60]}'")
        return Response(p.read_bytes(), media_type="application/octet-stream",
                        headers={"Cache-Control": "no-store", "Content-Disposition":
                                 f"attachment; filename=\"{_header_name(p.name)}\""})

    async def status(self, request: Request):
        return JSONResponse(self.session.status())

    async def events(self, request: Request):
        """Server-sent status events. A stream holds no thread: it looks at the session's
        status version on the event loop every ``EVENTS_POLL`` s, and at most
        ``MAX_STREAMS`` are open at once (more are answered 429)."""
        session = self.session
        loop = asyncio.get_running_loop()
        if self.streams >= MAX_STREAMS:
            return error(429, f"refused: {MAX_STREAMS} event streams are open already "
                              "(close a studio tab)")

        async def stream():
            self.streams += 1  # counted only once the stream runs, so every count is undone
            try:
                seen = -1
                end = loop.time() + EVENTS_SECONDS
                yield "retry: 1000\n\n"
                while loop.time() < end and not self.closing:
                    if await request.is_disconnected():
                        return
                    if session.version == seen:
                        await asyncio.sleep(EVENTS_POLL)
                        continue
                    seen = session.version
                    yield f"data: {json.dumps(session.status())}\n\n"
                    await asyncio.sleep(EVENTS_GAP)  # progress is chatty
            finally:
                self.streams -= 1

        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store"})

    async def save(self, request: Request):
        """Save (as). Start-up ``--set`` values are session values: while there are any, the
        body must say ``"startup": true`` (write them too) or ``false`` (keep them out of the
        file); without it the answer is 409 listing them, and nothing is written."""
        try:
            body = await self._json(request) if await request.body() else {}
            target = body.get("path")
            startup = body.get("startup")
            sets = self.session.startup_sets()
            if sets and not isinstance(startup, bool):
                return error(409, "the start-up values " + ", ".join(sets) + " are session "
                             "values: save with \"startup\": true to write them into the "
                             "recipe too, or false to keep them out", startup=sets)
            path = await run_in_threadpool(self._save, target, startup is not False)
        except _Bad as exc:
            return error(400, str(exc))
        except UserError as exc:
            return user_error(exc, 400)
        return JSONResponse({"saved": str(path), "change": self.session.change,
                             "startup": sets if startup else [],
                             "kept_out": sets if startup is False else []})

    def _save(self, target, startup: bool = True):
        s = self.session
        src = s.recipe.path
        folder = s.recipe.folder
        if target is None:
            dest = src.resolve()
        else:
            if not isinstance(target, str) or not RECIPE_NAME.fullmatch(target):
                raise _Bad("save as takes a file name of at most 100 letters, digits, spaces, "
                           "'.', '_' or '-' ending in .yaml (saved in the recipe's folder)")
            dest = self.inside(folder / target, folder, "path")
        return s.save(dest, lambda text, nodes, values: edit_values(edit_nodes(text, nodes),
                                                                     values), startup=startup)

    async def export(self, request: Request):
        s = self.session

        def work():
            from graph.runner import run_plan
            from graph.targets import check_targets

            plan = s.export_plan()
            check_targets(plan, self.out_dir)  # as relief run checks them, before any work
            ctx = Context(quiet=True, max_pixels=s.max_pixels or Context().max_pixels)
            outcome = run_plan(plan, s.store, ctx, self.out_dir)
            s.store.flush()  # after an export, relief run finds every result on disk
            if outcome.error is not None:
                raise outcome.error
            return outcome.report

        try:
            report = await asyncio.wrap_future(s.submit(work))
        except UserError as exc:
            return user_error(exc, 422)
        except Exception as exc:  # noqa: BLE001
            return user_error(exc, 500)
        outputs = report.get("outputs", {})
        self.exported = {}
        for name in outputs:
            path = self.out_dir / name
            if path.is_file() and path.resolve().is_relative_to(self.out_dir.resolve()):
                self.exported[name] = path
        files = [{"name": name, "bytes": path.stat().st_size,
                  "url": f"/api/file?name={quote(name)}&token={self.token}"}
                 for name, path in self.exported.items()]
        return JSONResponse({"out": str(self.out_dir), "outputs": outputs,
                             "nodes": report.get("nodes", {}), "files": files})

    async def mask(self, request: Request):
        """A painted picture (mask or strokes) written as a PNG beside the recipe, and wired
        into the input ``port`` of ``node`` when the body names them."""
        try:
            body = await self._json(request)
            name = body.get("name")
            if not isinstance(name, str) or not MASK_NAME.fullmatch(name):
                raise _Bad("a mask's name is a file name of at most 100 letters, digits, '.', "
                           "'_' or '-' ending in .png (saved in the recipe's folder)")
            target = self._mask_target(body.get("node"), body.get("port"))
            data = body.get("png")
            if not isinstance(data, str):
                raise _Bad("the body needs 'png': the picture as base64")
            if data.startswith("data:"):
                data = data.split(",", 1)[-1]
            try:
                raw = base64.b64decode(data, validate=True)
            except ValueError:
                raise _Bad("'png' is not valid base64") from None
            if not raw.startswith(b"\x89PNG\r\n\x1a\n"):
                raise _Bad("'png' is not a PNG picture")
            folder = self.session.recipe.folder
            dest = self.inside(folder / name, folder, "name")
            await run_in_threadpool(_write_mask, dest, raw,
                                    self.session.max_pixels or Context().max_pixels)
            self.painted.add(dest)
            wired = {}
            if target is not None:
                wired = await run_in_threadpool(self._wire_mask, *target, name)
        except _Bad as exc:
            return error(400, str(exc))
        except UserError as exc:
            return user_error(exc, 400)
        return JSONResponse({"saved": name, "path": str(dest), **wired})

    def _mask_target(self, nid, port):
        """(node, port or None) that a painted picture is for, checked against the
        declarations; None when the body names no node."""
        if nid is None and port is None:
            return None
        s = self.session
        file = s.recipe.file
        if not isinstance(nid, str) or nid not in s.recipe.nodes:
            raise OverrideError(f"no node '{str(nid)[:40]}' in the recipe"
                                + did_you_mean(str(nid), s.recipe.nodes), file=file,
                                field="node")
        spec = s.registry.get(s.recipe.nodes[nid].type)
        if port is None:
            if spec.type != LOADER:
                raise OverrideError(f"a painted mask is wired into an input of type mask: name "
                                    f"'port' (node '{nid}' is {spec.type}, not {LOADER})",
                                    file=file, node=nid, field="port")
            return nid, None
        ports = [p.name for p in spec.inputs if p.type == MASK_TYPE]
        if not isinstance(port, str) or port not in ports:
            raise OverrideError(f"node type '{spec.type}' has no input '{str(port)[:40]}' of "
                                f"type {MASK_TYPE}" + did_you_mean(str(port), ports)
                                + (f"; its mask inputs: {', '.join(ports)}" if ports
                                   else "; it has no mask input"),
                                file=file, node=nid, field="port")
        return nid, port

    def _wire_mask(self, nid: str, port: str | None, name: str) -> dict:
        """Make ``nid.port`` read the painted file ``name``: the ``load_mask`` node feeding
        the port reads it if that node is used there only (and does not invert); otherwise a
        new ``load_mask`` node is added and the port connected to it. One change, undone in
        one step."""
        s = self.session
        if port is None:
            change = s.set(nid, "path", name)
            return {"node": nid, "added": False, "change": change}
        done = s.wire_reader(nid, port, LOADER, "path", name,
                             reuse=lambda params: not params["invert"]
                             and params["threshold"] < 1)
        if not done.added:
            return {"node": done.node, "wired": f"{nid}.{port}", "added": False,
                    "change": done.change}
        return {"node": done.node, "wired": f"{nid}.{port}", "added": True,
                "replaced": done.replaced, "change": done.change}


MASK_ROWS = 256  # rows of a painted picture converted at a time


def png_size(raw: bytes) -> tuple[int, int]:
    """Width and height from a PNG's header (its IHDR chunk), read before anything is
    decoded; :class:`SettingError` when there is no such header."""
    if len(raw) < 24 or raw[:8] != b"\x89PNG\r\n\x1a\n" or raw[12:16] != b"IHDR":
        raise SettingError("'png' is not a readable PNG picture (no PNG header)", field="png")
    return int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")


def _write_mask(dest: pathlib.Path, raw: bytes, max_pixels: int):
    """Store the painted picture as a 1-bit-looking grey PNG: white where painted. Its size
    is checked from the header, before it is decoded (the limit loaders have); it is then
    converted a band of rows at a time, so a large picture costs its decoded size and little
    more. Pillow's own messages (which quote objects) are not passed on."""
    import io

    import numpy as np
    from PIL import Image

    width, height = png_size(raw)
    if width * height > max_pixels:
        raise SettingError(f"the painted picture has {width}x{height} pixels, over the limit "
                           f"of {max_pixels} (--max-pixels)", field="png")
    if width < 1 or height < 1:
        raise SettingError("the painted picture has no pixels", field="png")
    try:
        Image.MAX_IMAGE_PIXELS = None  # held to max_pixels above, as the loaders hold theirs
        img = Image.open(io.BytesIO(raw))
        img.load()
    except Exception:  # noqa: BLE001 - Pillow raises many kinds on damaged data
        raise SettingError("'png' is not a readable PNG picture (damaged or truncated data)",
                           field="png") from None
    if img.size != (width, height):
        raise SettingError("'png' is not a readable PNG picture (its size is inconsistent)",
                           field="png")
    painted = np.empty((height, width), np.uint8)
    for r0 in range(0, height, MASK_ROWS):
        r1 = min(height, r0 + MASK_ROWS)
        band = np.asarray(img.crop((0, r0, width, r1)).convert("RGBA"))
        painted[r0:r1] = ((band[:, :, 3] > 127) & (band[:, :, :3].max(axis=2) > 127)) * 255
    del img
    out = Image.fromarray(painted, mode="L")
    with atomic_path(dest) as tmp:
        out.save(tmp, format="PNG")


class _Bad(Exception):
    pass


def _header_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in name)[:100]


def _node_after(q, what: str) -> tuple[str, int]:
    """``?node=ID`` (required) and ``?after=N`` (the change the answer must reflect, default 0)
    of a request for a node's result."""
    nid = q.get("node")
    if not nid:
        raise _Bad(f"{what} needs ?node=ID")
    return nid, _number(q, "after", 0, int, 0, 1 << 62)


def _number(q, name, default, kind, lo, hi):
    raw = q.get(name)
    if raw is None or raw == "":
        return default
    try:
        v = kind(raw)
    except ValueError:
        raise _Bad(f"?{name}= must be a number, got {raw[:20]!r}") from None
    if not (lo <= v <= hi):
        raise _Bad(f"?{name}= must be between {lo:g} and {hi:g}")
    return v


def _layout(recipe, plan) -> dict:
    """Column (longest path from a source) and row of every node, for drawing the graph."""
    g = plan.graph
    depth: dict[str, int] = {}
    for nid in nx.topological_sort(g):
        depth[nid] = max((depth[p] + 1 for p in g.predecessors(nid)), default=0)
    rows: dict[int, int] = {}
    out = {}
    for nid in recipe.nodes:
        col = depth[nid]
        out[nid] = [col, rows.get(col, 0)]
        rows[col] = rows.get(col, 0) + 1
    return out


def describe(session: Session) -> dict:
    """What the page draws: nodes, ports, wires, params with values and declarations."""
    now = session.snapshot()
    recipe, plan = now.recipe, now.plan
    steps = {s.id: s for s in plan.steps}
    folder = recipe.folder
    nodes = []
    for nid, entry in recipe.nodes.items():
        spec = session.registry.get(entry.type)
        step = steps[nid]
        params = []
        for decl in spec.params:
            value = step.params[decl.name]
            if decl.kind == "path" and value is not None:
                p = pathlib.Path(value)
                value = p.relative_to(folder).as_posix() if p.is_relative_to(folder) \
                    else str(p)
            d = {"name": decl.name, "kind": decl.kind, "value": value,
                 "default": decl.default, "doc": decl.doc,
                 "source": plan.resolved.sources[nid][decl.name],
                 "nullable": decl.nullable, "required": decl.required,
                 "range": decl.range_text()}
            for bound in ("ge", "gt", "le", "lt"):
                if getattr(decl, bound) is not None:
                    d[bound] = getattr(decl, bound)
            if decl.choices:
                d["choices"] = list(decl.choices)
            if decl.kind == "list":
                d["item"] = decl.item
                d["length"] = decl.length
                d["frac"] = bool(getattr(decl, "frac", False))  # {frac: [...]} accepted
            params.append(d)
        nodes.append({
            "id": nid, "type": entry.type, "doc": spec.doc, "line": entry.line,
            "inputs": [{"name": p.name, "type": p.type, "optional": p.optional,
                        "doc": p.doc,
                        "source": ({"node": plan.wiring[nid][p.name].node,
                                    "port": plan.wiring[nid][p.name].port}
                                   if p.name in plan.wiring[nid] else None)}
                       for p in spec.inputs],
            "outputs": [{"name": p.name, "type": p.type, "doc": p.doc} for p in spec.outputs],
            "params": params,
        })
    edges = [{"from": src.node, "port": src.port, "to": nid, "input": port}
             for nid in recipe.nodes for port, src in plan.wiring[nid].items()]
    outputs = [{"name": name, "ref": o.ref} for name, o in recipe.outputs.items()]
    return {"recipe": {"name": recipe.name, "file": recipe.file,
                       "description": recipe.description,
                       "folder": str(folder)},
            "change": now.change, "nodes": nodes, "edges": edges,
            "outputs": outputs, "layout": _layout(recipe, plan)}


def bind_socket(host: str, port: int):
    """A listening TCP socket (TCP_NODELAY on accepted connections: asyncio sets it only for
    sockets that name IPPROTO_TCP, and without it every response waits ~40 ms for the
    client's delayed ACK)."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    if os.name != "nt":
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


def _server(studio: Studio):
    """A uvicorn server whose shutdown first ends the event streams (which would otherwise
    hold the graceful shutdown until its timeout)."""
    import uvicorn

    class Server(uvicorn.Server):
        def handle_exit(self, sig, frame):
            studio.closing = True
            super().handle_exit(sig, frame)

    config = uvicorn.Config(studio.app, log_level="warning", lifespan="off",
                            timeout_graceful_shutdown=3)
    return Server(config)


def start_in_thread(studio: Studio, sock, *, stop_after: float = 300.0):
    """Serve in a background thread (tests, benchmarks); stops itself after ``stop_after``
    seconds at the latest. Returns ``stop()``, which stops it and waits."""
    server = _server(studio)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)

    def stop():
        studio.closing = True
        server.should_exit = True
        timer.cancel()
        thread.join(10)

    timer = threading.Timer(stop_after, stop)
    timer.daemon = True
    timer.start()
    thread.start()
    return stop


def serve(studio: Studio, sock, *, stop_after: float | None = None):
    """Serve on ``sock`` until interrupted (or ``stop_after`` seconds, for tests)."""
    server = _server(studio)
    if stop_after:
        def stop():
            studio.closing = True
            server.should_exit = True

        timer = threading.Timer(stop_after, stop)
        timer.daemon = True
        timer.start()
    server.run(sockets=[sock])
    return server
