"""The corpus of user mistakes: each one exits 2 with exactly one ``error:`` line that names
what is wrong, prints no traceback, and writes no output file."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tests.helpers import files_in, run_cli, sphere_normals, write_normal_png, write_recipe

GOOD_NODES = """
  src: {type: load_normals, params: {path: n.png}}
  split: {type: bilateral_split, in: {normals: src}, params: {sigma_c: 2}}
"""


def _recipe(nodes=GOOD_NODES, outputs="  detail.png: split.detail\n", extra=""):
    return f"version: 1\n{extra}nodes:{nodes}\noutputs:\n{outputs}"


# name -> (recipe text, extra command-line args, substrings the error line must contain)
CASES = {
    "yaml_syntax": ("version: 1\nnodes: {src: [\n", [], ["recipe.yaml:", "invalid YAML"]),
    "empty_file": ("", [], ["recipe.yaml", "empty"]),
    "not_a_mapping": ("- a\n- b\n", [], ["mapping"]),
    "missing_nodes": ("version: 1\noutputs: {}\n", [], ["nodes"]),
    "missing_version": ("nodes: {src: {type: load_normals, params: {path: n.png}}}\n", [],
                        ["version"]),
    "wrong_version": ("version: 2\nnodes: {src: {type: load_normals, params: {path: n.png}}}\n",
                      [], ["version", "2"]),
    "unknown_top_key": ("version: 1\nnode: {}\nnodes: {src: {type: load_image, params: "
                        "{path: i.png}}}\n", [], ["node", "did you mean 'nodes'"]),
    "unknown_type": (_recipe("\n  src: {type: load_normal, params: {path: n.png}}\n", "  a.png: src\n"),
                     [], ["node 'src'", "type", "did you mean 'load_normals'"]),
    "unknown_param": (_recipe(GOOD_NODES.replace("sigma_c: 2", "sigma_cc: 2")), [],
                      ["node 'split'", "sigma_cc", "did you mean 'sigma_c'"]),
    "ill_typed_param": (_recipe(GOOD_NODES.replace("sigma_c: 2", "sigma_c: wide")), [],
                        ["node 'split'", "params.sigma_c", "number"]),
    "out_of_range_param": (_recipe(GOOD_NODES.replace("sigma_c: 2", "sigma_c: -3")), [],
                           ["node 'split'", "params.sigma_c", "out of range"]),
    "bad_choice_param": (_recipe("\n  src: {type: load_normals, params: {path: n.png, "
                                 "convention: opengles}}\n", "  a.png: src\n"), [],
                         ["node 'src'", "convention", "did you mean 'opengl'"]),
    "missing_required_param": (_recipe("\n  src: {type: load_normals}\n", "  a.png: src\n"), [],
                               ["node 'src'", "params.path", "required"]),
    "dangling_node_ref": (_recipe(GOOD_NODES.replace("normals: src}", "normals: scr}")), [],
                          ["node 'split'", "in.normals", "did you mean 'src'"]),
    "dangling_port_ref": (_recipe(GOOD_NODES.replace("normals: src}", "normals: src.normal}")),
                          [], ["node 'split'", "src", "normal", "did you mean 'normals'"]),
    "dangling_output_ref": (_recipe(outputs="  d.png: split.details\n"), [],
                            ["outputs.d.png", "did you mean 'detail'"]),
    "bad_ref_syntax": (_recipe(GOOD_NODES.replace("normals: src}", "normals: 'src..x'}")), [],
                       ["node 'split'", "bad reference"]),
    "unknown_input_port": (_recipe(GOOD_NODES.replace("{normals: src}", "{normal: src}")), [],
                           ["node 'split'", "in.normal", "did you mean 'normals'"]),
    "missing_required_input": (_recipe("\n  src: {type: load_normals, params: {path: n.png}}\n"
                                       "  split: {type: bilateral_split}\n"), [],
                               ["node 'split'", "in.normals", "not connected"]),
    "port_type_mismatch": (_recipe("\n  src: {type: load_normals, params: {path: n.png}}\n"
                                   "  split: {type: bilateral_split, in: {normals: src.mask}}\n"),
                           [], ["node 'split'", "in.normals", "mask", "normals"]),
    "cycle": (_recipe("\n  a: {type: compose, in: {detail: b, base: b}}\n"
                      "  b: {type: compose, in: {detail: a, base: a}}\n", "  x.png: a\n"), [],
              ["cycle"]),
    "duplicate_id": (_recipe("\n  src: {type: load_normals, params: {path: n.png}}\n"
                             "  src: {type: load_normals, params: {path: n.png}}\n",
                             "  x.png: src\n"), [], ["duplicate key 'src'", "recipe.yaml:4:"]),
    "bad_id": (_recipe("\n  Src: {type: load_normals, params: {path: n.png}}\n", "  x.png: Src\n"),
               [], ["bad node id", "Src"]),
    "unknown_node_key": (_recipe("\n  src: {type: load_normals, parms: {path: n.png}}\n",
                                 "  x.png: src\n"), [], ["node 'src'", "did you mean 'params'"]),
    "missing_input_file": (_recipe(GOOD_NODES.replace("n.png", "absent.png")), [],
                           ["node 'src'", "params.path", "absent.png"]),
    "corrupt_input_file": (_recipe(GOOD_NODES.replace("n.png", "corrupt.png")), [],
                           ["node 'src'", "params.path", "corrupt.png"]),
    "truncated_input_file": (_recipe(GOOD_NODES.replace("n.png", "truncated.png")), [],
                             ["node 'src'", "truncated.png", "truncated"]),
    "wrong_channel_file": (_recipe(GOOD_NODES.replace("n.png", "grey.png")), [],
                           ["node 'src'", "grey.png", "3 channels"]),
    "wrong_shape_npy": (_recipe("\n  h: {type: load_height, params: {path: vec.npy}}\n",
                                "  h.npy: h\n"), [], ["node 'h'", "vec.npy", "2-D"]),
    "mask_size_mismatch": (_recipe("\n  src: {type: load_normals, params: {path: n.png, mask: "
                                   "small.png}}\n", "  a.png: src\n"), [],
                           ["node 'src'", "mask", "small.png"]),
    "python_tag": ("version: 1\nnodes: !!python/object/apply:os.system ['touch pwned']\n", [],
                   ["python", "not allowed"]),
    "output_dotdot": (_recipe(outputs="  ../escape.png: split.detail\n"), [],
                      ["outputs.../escape.png", "inside the output folder"]),
    "output_absolute": (_recipe(outputs="  /tmp/abs.png: split.detail\n"), [],
                        ["/tmp/abs.png", "inside the output folder"]),
    "output_bad_extension": (_recipe(outputs="  detail.stl: split.detail\n"), [],
                             ["outputs.detail.stl", "normals", ".stl", ".png"]),
    "sizes_differ": (_recipe("\n  a: {type: load_normals, params: {path: n.png}}\n"
                             "  b: {type: load_normals, params: {path: other.png}}\n"
                             "  c: {type: compose, in: {detail: a, base: b}}\n", "  c.png: c\n"),
                     [], ["node 'c'", "different sizes"]),
    "unknown_preset_in_recipe": (_recipe(extra="presets: [no_such_style]\n"), [],
                                 ["presets", "unknown preset 'no_such_style'"]),
    "unknown_cli_preset": (_recipe(), ["--preset", "no_such_style"],
                           ["--preset no_such_style", "unknown preset"]),
    "bad_set_syntax": (_recipe(), ["--set", "split.sigma_c"], ["--set", "ID.PARAM=VALUE"]),
    "bad_set_node": (_recipe(), ["--set", "splt.sigma_c=2"], ["--set", "did you mean 'split'"]),
    "bad_set_param": (_recipe(), ["--set", "split.sigma=2"], ["node 'split'", "sigma",
                                                              "did you mean"]),
    "bad_set_value": (_recipe(), ["--set", "split.sigma_c=[1, 2"], ["--set", "YAML"]),
    "bad_set_type": (_recipe(), ["--set", "split.sigma_c=true"], ["node 'split'",
                                                                  "--set split.sigma_c"]),
    "empty_mask_mesh": (_recipe("\n  h: {type: load_height, params: {path: nan.npy}}\n"
                                "  m: {type: mesh, in: {height: h.height, mask: h.mask}, "
                                "params: {crop: mask}}\n", "  m.stl: m\n"), [],
                        ["node 'm'"]),
    "too_many_pixels": (_recipe(GOOD_NODES), ["--max-pixels", "100"],
                        ["node 'src'", "n.png", "exceeds the limit"]),
    "out_is_a_file": (_recipe(), ["--out", "n.png"], ["--out", "is a file"]),
    "report_under_a_file": (_recipe(), ["--report", "n.png/r.json"], ["--report"]),
    "cache_dir_is_a_file": (_recipe(), ["--cache-dir", "n.png"], ["--cache-dir", "is a file"]),
    "output_file_and_folder": (_recipe(outputs="  d.npy: split.detail\n  d.npy/b.npy: split.base\n"),
                               [], ["outputs.d.npy/b.npy", "file and as a folder"]),
    "empty_array_file": (_recipe("\n  h: {type: load_height, params: {path: empty.npy}}\n",
                                 "  h.npy: h\n"), [], ["node 'h'", "empty.npy", "empty"]),
    "fractional_labels": (_recipe("\n  l: {type: load_labels, params: {path: frac.npy}}\n",
                                  "  l.npy: l\n"), [], ["node 'l'", "frac.npy", "whole numbers"]),
    "absurd_size": (_recipe("\n  h: {type: h_function, params: {width: 1000000, height_px: "
                            "1000000}}\n", "  h.npy: h\n"), [], ["node 'h'"]),
}


@pytest.fixture()
def folder(tmp_path):
    n, _ = sphere_normals(24, 32)
    write_normal_png(tmp_path / "n.png", n)
    write_normal_png(tmp_path / "other.png", sphere_normals(20, 32)[0])
    write_normal_png(tmp_path / "small.png", sphere_normals(8, 8)[0])
    good = (tmp_path / "n.png").read_bytes()
    (tmp_path / "corrupt.png").write_bytes(good[:16] + bytes(200) + good[-12:])
    (tmp_path / "truncated.png").write_bytes(good[: len(good) // 2])
    import cv2

    cv2.imwrite(str(tmp_path / "grey.png"), np.zeros((24, 32), np.uint8))
    np.save(tmp_path / "vec.npy", np.zeros(10, np.float32))
    np.save(tmp_path / "nan.npy", np.full((8, 8), np.nan, np.float32))
    np.save(tmp_path / "empty.npy", np.zeros((0, 0), np.float32))
    np.save(tmp_path / "frac.npy", np.random.default_rng(0).random((8, 8)))
    return tmp_path


@pytest.mark.parametrize("name", sorted(CASES))
def test_user_mistake(name, folder, capsys, monkeypatch):
    text, extra, expect = CASES[name]
    recipe = write_recipe(folder, text)
    out = folder / "out"
    monkeypatch.chdir(folder)
    code, stdout, stderr = run_cli(["run", recipe, "--out", out, "--cache-dir", folder / "cache",
                                    "-q", *extra], capsys)
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert code == 2, stderr
    assert len(errors) == 1, stderr
    assert "Traceback" not in stderr
    for piece in expect:
        assert piece in errors[0], (piece, errors[0])
    assert files_in(out) == []
    assert not (folder / "pwned").exists()


def test_corpus_is_large_enough():
    assert len(CASES) >= 30


def test_validate_reports_the_same_mistakes(folder, capsys):
    recipe = write_recipe(folder, CASES["port_type_mismatch"][0])
    code, _, err = run_cli(["validate", recipe], capsys)
    assert code == 2 and err.startswith("error:") and "in.normals" in err


def test_validate_accepts_a_good_recipe(folder, capsys):
    recipe = write_recipe(folder, _recipe())
    code, out, err = run_cli(["validate", recipe], capsys)
    assert code == 0, err
    assert out.startswith("ok:")


def test_failed_run_writes_a_report(folder, capsys):
    import json

    recipe = write_recipe(folder, CASES["sizes_differ"][0])
    report = folder / "report.json"
    code, _, _ = run_cli(["run", recipe, "--out", folder / "out", "--no-cache", "-q",
                          "--report", report], capsys)
    assert code == 2
    data = json.loads(report.read_text())
    assert data["ok"] is False
    assert data["error"]["node"] == "c"
    assert "different sizes" in data["error"]["message"]
    assert data["nodes"]["a"]["status"] == "computed"


def test_usage_mistake_is_one_error_line(capsys):
    code, _, err = run_cli(["run"], capsys)
    assert code == 2
    assert err.strip().startswith("error:") and len(err.strip().splitlines()) == 1
    code, _, err = run_cli(["cache", "prune", "--max-bytes", "-5"], capsys)
    assert code == 2 and err.startswith("error:") and ">= 0" in err


def test_validate_finds_param_combinations(folder, capsys):
    """Mistakes between params of one node are found without computing."""
    text = ("version: 1\nnodes:\n  i: {type: load_image, params: {path: n.png}}\n"
            "  s: {type: sketch, in: {image: i}, params: {low: 200, high: 100}}\n")
    recipe = write_recipe(folder, text)
    code, _, err = run_cli(["validate", recipe], capsys)
    assert code == 2 and "node 's'" in err and "params.low" in err


def test_real_process_exit_code_and_no_traceback(folder, repo_root):
    recipe = write_recipe(folder, CASES["unknown_type"][0])
    proc = subprocess.run([sys.executable, str(repo_root / "cli.py"), "validate", str(recipe)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.startswith("error:") and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_samples_into_a_file_is_one_error_line(tmp_path, capsys):
    target = tmp_path / "mine.yaml"
    target.write_text("keep me")
    code, _, err = run_cli(["samples", target], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "is a file" in err, err
    assert target.read_text() == "keep me"
    fifo_home = tmp_path / "models"
    fifo_home.mkdir()
    import os

    os.mkfifo(fifo_home / "torus.obj")
    code, _, err = run_cli(["samples", fifo_home], capsys)
    assert code == 2 and "never replaced" in err and not (fifo_home / "golf.obj").exists()


def test_a_long_output_name_is_quoted_short(tmp_path, capsys):
    """An output name of 300 bytes (past the 200 a name may have) is refused in a line that
    quotes it clipped, not in full twice."""
    name = "x" * 296 + ".png"
    recipe = write_recipe(tmp_path, f"""
        version: 1
        nodes:
          src: {{type: sample, params: {{name: torus, size: 16}}}}
          look: {{type: shade, in: {{height: src.height}}}}
        outputs:
          {name}: look
        """)
    code, _, err = run_cli(["run", recipe, "--out", tmp_path / "o"], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert err.count("x" * 60) <= 2 and len(err) < 500, err
