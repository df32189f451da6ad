"""The node's context: progress bars that report, close and cancel."""

from __future__ import annotations

import io
import sys
import threading

import pytest

from graph.context import DEFAULT_MAX_PIXELS, Cancelled, Context, _Watched, null_context


class _Bar:
    def __init__(self):
        self.updates, self.closed = [], 0

    def update(self, n=1):
        self.updates.append(n)

    def close(self):
        self.closed += 1


def test_a_watched_bar_reports_each_update_and_is_closed_when_its_block_ends():
    seen = []
    ctx = Context(node="relief", quiet=True, on_progress=lambda *a: seen.append(a))
    bar = _Bar()
    with _Watched(bar, ctx, 3) as watched:
        watched.update()
        watched.update(2)
    assert bar.updates == [1, 2] and bar.closed == 1
    assert seen == [("relief", 1, 3), ("relief", 3, 3)]


def test_a_watched_bar_is_closed_when_the_run_is_cancelled_inside_it():
    cancel = threading.Event()
    ctx = Context(node="relief", quiet=True, cancel=cancel)
    bar = _Bar()
    with pytest.raises(Cancelled):
        with _Watched(bar, ctx, 5) as watched:
            watched.update()
            cancel.set()
            watched.update()
    assert bar.closed == 1 and bar.updates == [1, 1]


def test_a_quiet_context_without_watchers_hands_out_a_silent_bar():
    bar = Context(quiet=True).progress(10, "solve")
    assert not isinstance(bar, _Watched)
    with bar as b:
        b.update(3)  # draws nothing, raises nothing


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("node, desc, label", [("relief", "solve", "relief: solve"),
                                               ("relief", "", "relief"), (None, "solve", "solve")])
def test_on_a_terminal_a_bar_is_drawn_labelled_by_node_and_task_and_wiped_when_done(
        monkeypatch, node, desc, label):
    from tqdm import tqdm

    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    bar = Context(node=node).progress(7, desc)
    assert isinstance(bar, tqdm) and bar.total == 7 and bar.desc == label
    assert bar.fp is term or getattr(bar.fp, "_wrapped", None) is term  # drawn on stderr
    assert bar.leave is False and bar.dynamic_ncols  # wiped at the end, as wide as the terminal
    with bar as b:
        b.update(7)
    assert label in term.getvalue()


def test_a_quiet_run_or_a_stderr_that_is_no_terminal_draws_no_bar(monkeypatch):
    from tqdm import tqdm

    monkeypatch.setattr(sys, "stderr", _Terminal())
    assert not isinstance(Context(quiet=True).progress(3), tqdm)
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert not isinstance(Context().progress(3), tqdm)


def test_a_bar_is_watched_when_the_run_can_be_cancelled_even_with_no_one_watching_progress():
    cancel = threading.Event()
    bar = Context(quiet=True, cancel=cancel).progress(4)
    assert isinstance(bar, _Watched)
    bar.update()
    cancel.set()
    with pytest.raises(Cancelled):
        bar.update()
    assert bar.done == 2


def test_a_watched_bar_counts_from_zero_and_draws_each_update():
    seen = []
    ctx = Context(quiet=True, on_progress=lambda *a: seen.append(a))
    inner = _Bar()
    watched = _Watched(inner, ctx, 10)
    assert watched.done == 0
    watched.update(4)
    assert inner.updates == [4] and seen == [(None, 4, 10)]


def test_cancelling_names_the_node_or_the_run():
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(Cancelled, match="^relief$"):
        Context(node="relief", cancel=cancel).check_cancelled()
    with pytest.raises(Cancelled, match="^run$"):
        Context(cancel=cancel).check_cancelled()
    Context(cancel=threading.Event()).check_cancelled()  # not set: goes on
    Context().check_cancelled()


def test_a_warning_names_its_node_is_kept_and_seen_by_the_watcher():
    heard = []
    ctx = Context(on_warning=heard.append)
    ctx.warn("plain")
    node = ctx.for_node("relief")
    node.warn("too dark")
    assert heard == ["plain", "node 'relief': too dark"]
    assert ctx.warnings == heard and node.warnings is ctx.warnings  # one list for the run
    Context().warn("nobody listens")  # no watcher: only kept


def test_a_node_context_keeps_the_runs_settings_but_not_its_files_read(tmp_path):
    cancel, watch = threading.Event(), (lambda *a: None)
    ctx = Context(quiet=True, max_pixels=99, cancel=cancel, on_progress=watch)
    ctx.read_file(tmp_path / "a.bin")
    node = ctx.for_node("n")
    assert (node.node, node.quiet, node.max_pixels) == ("n", True, 99)
    assert node.cancel is cancel and node.on_progress is watch
    assert node.files_read == []


def test_a_side_file_read_is_recorded_once_by_absolute_path_and_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ctx = Context()
    ctx.read_file("tex/a.png")
    ctx.read_file(tmp_path / "tex" / "a.png")  # the same file again
    ctx.read_file("b.bin", name="buffers/b.bin")
    assert ctx.files_read == [
        {"path": str(tmp_path / "tex" / "a.png"), "name": "a.png"},
        {"path": str(tmp_path / "b.bin"), "name": "buffers/b.bin"}]


def test_the_null_context_is_quiet_and_unwatched():
    ctx = null_context()
    assert isinstance(ctx, Context) and ctx.quiet and ctx.node is None
    assert ctx.max_pixels == DEFAULT_MAX_PIXELS


def test_the_default_pixel_limit_is_the_documented_100_million_and_the_limit_itself_passes(
        tmp_path):
    import struct
    import zlib

    from nodes.imageio import check_pixels

    assert Context().max_pixels == DEFAULT_MAX_PIXELS == 100 * 10**6  # docs/conventions.md
    png = tmp_path / "wide.png"  # a header alone: 10,000 x 10,000, then one pixel more
    assert 5_882_353 * 17 == 100 * 10**6 + 1
    for w, h, ok in ((10_000, 10_000, True), (5_882_353, 17, False)):
        def chunk(kind, data):
            return (struct.pack(">I", len(data)) + kind + data
                    + struct.pack(">I", zlib.crc32(kind + data)))

        png.write_bytes(b"\x89PNG\r\n\x1a\n"
                        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
                        + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b""))
        if ok:
            assert check_pixels(png, Context().max_pixels) == (h, w)
        else:
            with pytest.raises(Exception, match="exceeds the limit of 100000000"):
                check_pixels(png, Context().max_pixels)
