"""Small shared helpers for the tests: running the command line in-process, making inputs."""

from __future__ import annotations

import pathlib
import textwrap

import numpy as np

import cli
from nodes.imageio import write_png


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """Run ``relief ARGV`` in this process; returns (exit code, stdout, stderr)."""
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def write_recipe(folder: pathlib.Path, text: str, name: str = "recipe.yaml") -> pathlib.Path:
    path = folder / name
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def sphere_normals(h: int = 48, w: int = 64, radius: float | None = None):
    """Unit normals of a hemisphere in the project's axes (docs/conventions.md: x right, y up,
    z to the viewer) and its mask."""
    radius = radius or 0.45 * min(h, w)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    x = xx - (w - 1) / 2
    y = (h - 1) / 2 - yy
    r2 = x * x + y * y
    mask = r2 < radius * radius
    z = np.sqrt(np.clip(radius * radius - r2, 0, None))
    n = np.stack([x, y, z], axis=-1) / radius
    n[~mask] = 0
    return n.astype(np.float32), mask


def write_normal_png(path, normals, bits=8):
    """Encode normals as a PNG with the project's decoding (docs/conventions.md:
    c = (n + 1) / 2 * c_max)."""
    top = 255 if bits == 8 else 65535
    fg = np.any(normals != 0, axis=2)
    codes = np.rint((normals + 1) / 2 * top)
    codes[~fg] = 0
    write_png(path, codes.astype(np.uint8 if bits == 8 else np.uint16))
    return path


def files_in(folder: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.exists() else []


# -- a real child process, its exit code and its peak memory (the fault tests) -------------

class Child:
    """What one ``relief`` process did: exit code, stdout, stderr, peak resident MiB."""

    def __init__(self, code, stdout, stderr, peak_mib, seconds=0.0):
        self.code, self.stdout, self.stderr, self.peak_mib = code, stdout, stderr, peak_mib
        self.seconds = seconds

    @property
    def lines(self) -> list[str]:
        return [ln for ln in self.stderr.splitlines() if ln.strip()]

    def the_error(self, limit: int = 1500) -> str:
        """The one ``error:`` line (and nothing else on stderr), of bounded length."""
        assert len(self.lines) == 1, self.stderr[:3000]
        line = self.lines[0]
        assert line.startswith("error: "), line[:3000]
        assert "Traceback" not in self.stderr
        assert len(line) <= limit, (len(line), line[:300])
        return line


#: runs ``cli.py`` and, on the way out, writes the process's own peak resident memory (VmHWM:
#: a fresh address space after exec, unlike ``getrusage`` of a forked child, which starts
#: from the parent's size) to the file named first
PEAK_WRAPPER = (
    "import atexit, runpy, sys\n"
    "out = sys.argv.pop(1)\n"
    "def peak():\n"
    "    with open('/proc/self/status') as fh:\n"
    "        kb = [ln.split()[1] for ln in fh if ln.startswith('VmHWM')]\n"
    "    with open(out, 'w') as fh:\n"
    "        fh.write(kb[0] if kb else '0')\n"
    "atexit.register(peak)\n"
    "sys.argv[0] = sys.argv.pop(1)\n"
    "runpy.run_path(sys.argv[0], run_name='__main__')\n")


def run_environment(cwd) -> tuple[tuple[str, ...], dict[str, str]]:
    """What a test's run of relief changes in the environment: the variables it drops, and
    the ones it sets (a cache home of its own, under ``cwd``)."""
    return ("RELIEF_CACHE_DIR",), {"XDG_CACHE_HOME": str(pathlib.Path(cwd) / ".xdg-cache")}


def relief_child(*args, cwd, limit_mib: int = 2048, timeout: float = 120,
                 stdin=None) -> Child:
    """Run ``relief ARGS`` as a child process under an address-space limit of ``limit_mib``
    (a regression fails fast instead of eating the machine) and measure its peak resident
    memory: the child's own high-water mark (see ``PEAK_WRAPPER``), and the larger
    ``os.wait4`` figure where the child could not say."""
    import os
    import resource
    import subprocess
    import sys
    import tempfile
    import threading

    root = pathlib.Path(__file__).resolve().parents[1]

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (limit_mib << 20, limit_mib << 20))

    drop, put = run_environment(cwd)
    env = {k: v for k, v in os.environ.items() if k not in drop} | put
    peak_file = tempfile.NamedTemporaryFile(delete=False)
    peak_file.close()
    import time

    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([sys.executable, "-c", PEAK_WRAPPER, peak_file.name,
                                 str(root / "cli.py"), *map(str, args)],
                                cwd=cwd, stdout=out, stderr=err, env=env, preexec_fn=limit,
                                stdin=subprocess.DEVNULL if stdin is None else stdin)
        timer = threading.Timer(timeout, proc.kill)
        timer.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            timer.cancel()
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        try:
            peak_kib = int(pathlib.Path(peak_file.name).read_text() or 0)
        except ValueError:
            peak_kib = 0
        os.unlink(peak_file.name)
        return Child(proc.returncode, out.read().decode(errors="replace"),
                     err.read().decode(errors="replace"), (peak_kib or usage.ru_maxrss) / 1024,
                     time.perf_counter() - t0)


def relief_in_process(*args, cwd, capsys, monkeypatch) -> Child:
    """Run ``relief ARGS`` in this process (``cli.main``) with the environment ``relief_child``
    gives its child: for the cases that bound no memory and cannot block. Its ``peak_mib``
    is NaN, so that a memory bound asserted on it fails instead of passing unmeasured."""
    import math
    import time

    monkeypatch.chdir(cwd)
    drop, put = run_environment(cwd)
    for name in drop:
        monkeypatch.delenv(name, raising=False)
    for name, value in put.items():
        monkeypatch.setenv(name, value)
    capsys.readouterr()
    t0 = time.perf_counter()
    try:
        code = cli.main([str(a) for a in args])
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    out, err = capsys.readouterr()
    return Child(code, out, err, math.nan, time.perf_counter() - t0)


def digests(folder: pathlib.Path) -> dict[str, str]:
    """sha256 of every file in ``folder`` (recursively) by relative path, hidden files (the
    output index) left out."""
    import hashlib

    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in files_in(folder) if not p.name.startswith(".")}


# -- inputs of the fault cases (tests/graph/test_faults.py and bench/bench_faults.py) ---------

LIGHT_RECIPE = """
version: 1
nodes:
  h: {type: h_function, params: {kind: dome, width: 40, height_px: 30}}
  look: {type: shade, in: {height: h}}
outputs:
  h.npy: h
  look.png: look
"""


def alias_bomb(levels: int, fan: int = 9) -> tuple[str, str]:
    """A "billion laughs" mapping body (one ``  aK: &aK [...]`` line per level, each listing
    ``fan`` aliases of the last) and the alias of its top level."""
    lines = ["  a0: &a0 [" + ",".join(["1"] * fan) + "]"]
    for i in range(1, levels + 1):
        lines.append(f"  a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * fan) + "]")
    return "\n".join(lines), f"*a{levels}"


def huge_image_headers(folder: pathlib.Path):
    """``big.png`` and ``big.tif``: tiny files whose headers claim 100000 x 100000 pixels."""
    import struct
    import zlib

    def chunk(kind, data):
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    (folder / "big.png").write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 100000, 100000, 8, 2,
                                                             0, 0, 0))
        + chunk(b"IDAT", zlib.compress(bytes(100))) + chunk(b"IEND", b""))
    tags = [(256, 4, 1, 100000), (257, 4, 1, 100000), (258, 3, 1, 8), (259, 3, 1, 1),
            (262, 3, 1, 1), (273, 4, 1, 8), (277, 3, 1, 1), (279, 4, 1, 100)]
    ifd = (struct.pack("<H", len(tags)) + b"".join(struct.pack("<HHII", *t) for t in tags)
           + struct.pack("<I", 0))
    (folder / "big.tif").write_bytes(b"II*\x00" + struct.pack("<I", 8) + ifd + bytes(100))
