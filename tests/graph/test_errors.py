"""The engine's user errors (graph/errors.py): the one line an error prints, how much of a
value or a name it quotes, filling in where it happened, and the did-you-mean hint."""

from __future__ import annotations

import pytest

from graph import errors
from graph.errors import (MESSAGE_CHARS, NAME_CHARS, QUOTE_CHARS, ParamError, UserError, clip,
                          did_you_mean, quote)


def test_quote_gives_a_short_value_whole():
    assert quote("abc") == "'abc'" and quote([1, 2]) == "[1, 2]" and quote(None) == "None"


def test_quote_cuts_a_long_value_to_its_limit_marking_the_cut():
    value = "x" * 1000
    text = quote(value)  # the repr itself is never built whole: its middle is left out
    assert len(text) == QUOTE_CHARS and "..." in text and text[:2] == "'x" and text[-2:] == "x'"
    short = quote(value, 20)
    assert len(short) == 20 and short == "'" + "x" * 16 + "..."
    assert quote("x" * 18, 20) == "'" + "x" * 18 + "'"  # exactly the limit: whole


def test_quote_never_lists_more_than_8_items_or_3_levels():
    text = quote(list(range(1000)))
    assert text == "[0, 1, 2, 3, 4, 5, 6, 7, ...]"
    assert quote((1, 2, 3, 4, 5, 6, 7, 8)) == "(1, 2, 3, 4, 5, 6, 7, 8)"
    assert quote({i: i for i in range(9)}).endswith(", ...}")
    assert quote([[[["deep"]]]]) == "[[[[...]]]]"
    assert quote([[["three"]]]) == "[[['three']]]"


def test_quote_shortens_long_numbers_and_other_objects():
    big = 10 ** 500
    assert len(quote(big)) <= QUOTE_CHARS and "..." in quote(big)

    class Wordy:
        def __repr__(self):
            return "w" * 1000

    assert len(quote(Wordy())) <= QUOTE_CHARS


def test_clip_cuts_text_to_its_limit():
    assert clip("abc") == "abc" and clip(12) == "12"
    assert clip("y" * QUOTE_CHARS) == "y" * QUOTE_CHARS
    cut = clip("y" * (QUOTE_CHARS + 1))
    assert cut == "y" * (QUOTE_CHARS - 3) + "..." and len(cut) == QUOTE_CHARS
    assert clip("abcdef", 5) == "ab..." and clip("abcde", 5) == "abcde"


def test_an_error_line_names_file_and_line_node_field_and_message():
    e = UserError("bad  value\n here", file="r.yaml", line=7, node="solve", field="params.a")
    assert str(e) == "r.yaml:7: node 'solve': params.a: bad value here"
    assert e.message == "bad  value\n here" and e.args == ("bad  value\n here",)
    assert str(UserError("m", file="r.yaml")) == "r.yaml: m"
    assert str(UserError("m", node="n")) == "node 'n': m"
    assert str(UserError("m", field="--out")) == "--out: m"
    assert str(UserError("m")) == "m" and UserError.kind == "error"


def test_an_error_line_clips_each_part():
    e = UserError("m" * 5000, file="f" * 500, node="n" * 500, field="p" * 500, line=3)
    file, node, field, msg = str(e).split(": ")
    assert file == "f" * (QUOTE_CHARS - 3) + "...:3"
    assert node == "node '" + "n" * (NAME_CHARS - 3) + "...'"
    assert field == "p" * (NAME_CHARS - 3) + "..."
    assert msg == "m" * (MESSAGE_CHARS - 3) + "..."


def test_located_fills_in_only_what_is_still_unknown():
    e = ParamError("m", node="a")
    assert e.located(file="r.yaml", line=4, node="b", field="params.x") is e
    assert (e.file, e.line, e.node, e.field) == ("r.yaml", 4, "a", "params.x")
    e.located(file="other.yaml", line=9, field="params.y")
    assert (e.file, e.line, e.node, e.field) == ("r.yaml", 4, "a", "params.x")
    f = UserError("m", file="a.yaml", line=2, field="f")
    f.located(node="n")
    assert (f.file, f.line, f.node, f.field) == ("a.yaml", 2, "n", "f")


def test_every_kind_of_mistake_is_a_user_error():
    kinds = [getattr(errors, n) for n in dir(errors) if n.endswith("Error") and n != "UserError"]
    assert len(kinds) >= 14
    assert all(issubclass(k, UserError) for k in kinds)


def test_did_you_mean_suggests_the_closest_name():
    assert did_you_mean("slove", ["solve", "shade", "load"]) == " (did you mean 'solve'?)"
    assert did_you_mean("sigma", ["sigma_c", "shade"]) == " (did you mean 'sigma_c'?)"
    assert did_you_mean("zzz", ["solve", "shade"]) == ""
    assert did_you_mean("x", []) == ""
    assert did_you_mean(3, [3, "4"]) == " (did you mean '3'?)"  # a name that is no text


def test_did_you_mean_compares_names_up_to_100_characters():
    name = "a" * 99 + "b"
    assert did_you_mean(name, ["a" * 100]) == f" (did you mean '{'a' * 100}'?)"
    assert did_you_mean(name + "b", ["a" * 101]) == ""  # longer: not compared at all


@pytest.mark.parametrize("cand, close", [("abcdefghij", True), ("abcdefxxxx", True),
                                         ("abcdexxxxx", False)])
def test_did_you_mean_suggests_only_names_at_least_60_percent_alike(cand, close):
    # difflib's ratio: twice the matching characters over both lengths (6 of 10: 0.6)
    assert (did_you_mean("abcdefghij", [cand]) != "") is close
