"""Running the engine: ``relief run`` and ``relief studio`` as child processes.

The engine runs outside Blender's Python (its numba kernels, OpenCV and the rest live in its own
environment), so the add-on starts the ``relief`` command and never imports it. A :class:`Run`
starts ``relief run`` in a process group of its own, so that Cancel ends it and everything it
started (``kill_group``). On POSIX its standard error is a pseudo-terminal: ``relief run``
then prints each node as it starts (docs/cli.md), which :meth:`Run.poll` turns into the
progress shown in Blender's status bar; elsewhere a pipe (no per-node progress). The result is
the run report (docs/report.md), also on failure; its one-line error is what Blender shows.

A :class:`Studio` starts ``relief studio`` and reads the URL it prints (with its token).

Pure Python (no ``bpy``).
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import threading
import time

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
NODE_LINE = re.compile(r"^\s+(\S+) \(([A-Za-z0-9_]+)\) \.\.\.\s*$")
KEEP = 1 << 16  # characters of the child's output kept for the error line


def child_env() -> dict:
    """The environment of a child: Blender's own, less what would make another Python use
    Blender's standard library."""
    env = dict(os.environ)
    for name in ("PYTHONHOME", "PYTHONEXECUTABLE"):
        env.pop(name, None)
    return env


def _spawn(args, cwd, stderr, stdout=subprocess.DEVNULL):
    kw = {}
    if os.name == "posix":
        kw["start_new_session"] = True
    else:
        kw["creationflags"] = getattr(subprocess, "CREATE_NEW_PROCESS_GROUP", 0)
    return subprocess.Popen(args, cwd=cwd, stdin=subprocess.DEVNULL, stdout=stdout,
                            stderr=stderr, env=child_env(), **kw)


def kill_group(proc: subprocess.Popen, grace: float = 3.0) -> None:
    """End ``proc`` and its process group: SIGTERM, then SIGKILL after ``grace`` seconds."""
    if proc.poll() is not None:
        return
    if os.name == "posix":
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(proc.pid, sig)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                proc.wait(timeout=grace)
                break
            except subprocess.TimeoutExpired:
                continue
    else:
        proc.kill()
    try:
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        pass


def last_error_line(text: str) -> str | None:
    """The last ``error: ...`` (or ``internal error: ...``) line of a child's output."""
    lines = [ln.strip() for ln in ANSI.sub("", text).replace("\r", "\n").splitlines()]
    errors = [ln for ln in lines if ln.startswith(("error:", "internal error:"))]
    return errors[-1] if errors else None


class Run:
    """One ``relief run`` in the background: :meth:`poll` until it returns True, then
    :attr:`report` (the run report, or None) and :attr:`error` (one line, or None)."""

    def __init__(self, args: list, cwd: str, report_path: str, nodes: int | None = None):
        self.args = list(args)
        self.report_path = report_path
        self.nodes_total = nodes
        self.started = time.perf_counter()
        self.node = None  # (id, type) of the node running now
        self.nodes_seen = 0
        self.report = None
        self.error = None
        self.cancelled = False
        self.returncode = None
        self.ended = None
        self.early_report = None
        self._text = ""
        self._fd = None
        if os.name == "posix":
            import pty

            master, slave = pty.openpty()
            try:
                self.proc = _spawn(args, cwd, stderr=slave)
            except BaseException:
                os.close(master)
                raise
            finally:
                os.close(slave)
            os.set_blocking(master, False)
            self._fd = master
        else:
            self.proc = _spawn(args, cwd, stderr=subprocess.PIPE)
            threading.Thread(target=self._pump, daemon=True).start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def seconds(self) -> float:
        """Wall seconds from the start to the end (or to now, while it runs)."""
        return (self.ended or time.perf_counter()) - self.started

    def _pump(self):  # non-POSIX: a thread reads the pipe
        for chunk in iter(lambda: self.proc.stderr.read(4096), b""):
            self._add(chunk)

    def _add(self, chunk: bytes):
        self._text = (self._text + chunk.decode("utf-8", "replace"))[-KEEP:]

    def _drain(self):
        if self._fd is None:
            return
        while True:
            try:
                chunk = os.read(self._fd, 65536)
            except BlockingIOError:
                return
            except OSError:  # EIO: the child closed the terminal
                chunk = b""
            if not chunk:
                os.close(self._fd)
                self._fd = None
                return
            self._add(chunk)

    def _progress(self):
        parts = ANSI.sub("", self._text).replace("\n", "\r").split("\r")
        seen = [m.groups() for m in map(NODE_LINE.match, parts) if m]
        if seen:
            self.node = seen[-1]
            self.nodes_seen = len(dict.fromkeys(seen))

    def status(self) -> str:
        """A line for the status bar."""
        where = f"{self.node[0]} ({self.node[1]})" if self.node else "starting"
        count = f" {self.nodes_seen}/{self.nodes_total}" if self.nodes_total and self.node else ""
        return f"Relief: {where}{count}, {self.seconds:.1f} s (Esc cancels)"

    def poll(self) -> bool:
        """Read what the child printed; True once it has ended (and the result is read)."""
        self._drain()
        self._progress()
        if self.proc.poll() is None:
            return False
        self._finish()
        return True

    def sleep(self, interval: float = 0.05) -> None:
        """Wait at most ``interval`` seconds, less if the child prints or ends."""
        if self._fd is not None:
            select.select([self._fd], [], [], interval)
        else:
            try:
                self.proc.wait(timeout=interval)
            except subprocess.TimeoutExpired:
                pass

    def wait(self) -> None:
        """Block until the run ends."""
        while not self.poll():
            self.sleep()

    def result_ready(self) -> dict | None:
        """The run report once it says the run succeeded, whether or not the process has
        ended: the outputs are renamed into place before the report (docs/caching.md, outputs
        all or nothing), and the process then still takes a while to exit."""
        if self.early_report is None and self.returncode is None:
            try:
                with open(self.report_path, encoding="utf-8") as fh:
                    report = json.load(fh)
            except (OSError, ValueError):
                return None
            if report.get("ok"):
                self.early_report = report
        return self.early_report

    def cancel(self) -> None:
        self.cancelled = True
        kill_group(self.proc)
        self._finish()

    def _finish(self):
        if self.returncode is not None:
            return
        self.proc.wait()
        self.ended = time.perf_counter()
        self._drain()
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        self.returncode = self.proc.returncode
        try:
            with open(self.report_path, encoding="utf-8") as fh:
                self.report = json.load(fh)
        except (OSError, ValueError):
            self.report = None
        if self.cancelled:
            self.error = "cancelled"
        elif self.returncode != 0 or not (self.report or {}).get("ok"):
            line = last_error_line(self._text)
            err = (self.report or {}).get("error") or {}
            if line is None and isinstance(err, dict) and err.get("message"):
                line = f"error: {err['message']}"
            self.error = (line or f"relief run exited with code {self.returncode}").strip()
            self.error = self.error.splitlines()[0]


class Studio:
    """``relief studio`` on a recipe; :attr:`url` once it has printed it (a thread reads its
    output), :attr:`error` if it ended before."""

    def __init__(self, args: list, cwd: str, on_url=None):
        self.args = list(args)
        self.url = None
        self.error = None
        self.lines: list = []
        self._on_url = on_url
        self.ready = threading.Event()
        self.proc = _spawn(args, cwd, stderr=subprocess.STDOUT, stdout=subprocess.PIPE)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        from .recipe import studio_url

        for raw in iter(self.proc.stdout.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip()
            self.lines = (self.lines + [line])[-50:]
            if self.url is None:
                url = studio_url(line)
                if url:
                    self.url = url
                    self.ready.set()
                    if self._on_url is not None:
                        try:
                            self._on_url(url)
                        except Exception as exc:  # noqa: BLE001 - no browser: the URL is shown
                            print(f"reliefgraph: cannot open a browser ({exc}); open {url}",
                                  file=sys.stderr)
        self.proc.wait()
        if self.url is None:
            self.error = last_error_line("\n".join(self.lines)) or \
                f"relief studio exited with code {self.proc.returncode}"
        self.ready.set()

    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        kill_group(self.proc)
