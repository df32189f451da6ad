"""The generated parts of the documentation site, made from the code when the site is built.

MkDocs loads this file as a hook (``hooks:`` in ``mkdocs.yml``). A page asks for a generated
part with a marker on a line of its own:

- ``<!-- generated: nodes -->``: the node reference, from the node declarations (ports,
  params with kind, default, range and documentation), so that it cannot drift from the code;
- ``<!-- generated: writers -->``: the file formats that ``outputs`` can write, by value type;
- ``<!-- generated: presets -->``: the style presets of ``graphs/presets/``;
- ``<!-- generated: graph graphs/NAME.yaml -->``: a shipped recipe's wiring as a mermaid chart;
- ``<!-- generated: gallery -->``: the README's gallery table (its one home), pictures and all.

``bench/RESULTS.md`` is added to the site as it is, and a page's link ``../bench/RESULTS.md``
(right when the Markdown is read in the repository) is pointed at that copy.
The same functions serve ``tests/test_docs.py``.
"""

from __future__ import annotations

import json
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

MARKER = re.compile(r"^<!-- generated: (\w+)(?: (\S+))? -->$", re.M)
# repository files outside docs/ that the site carries (path in the repository = path in site)
CARRIED = ("bench/RESULTS.md",)

_CODE = re.compile(r"(``.+?``|`[^`]+`)")
_SPECIAL = re.compile(r"([\\*_\[\]{}>|#])")


def text(s: str) -> str:
    """Plain documentation text as Markdown that shows it literally (code spans kept), safe
    inside a table cell."""
    out = []
    for k, part in enumerate(_CODE.split(s or "")):
        if k % 2:  # a code span, as it is (a table does not split a row inside one)
            out.append(part)
        else:
            out.append(_SPECIAL.sub(r"\\\1", part).replace("<", "&lt;"))
    return "".join(out)


def _value(v) -> str:
    return f"`{json.dumps(v)}`"


def _kind(p) -> str:
    if p.kind == "list":
        length = p.length
        if length is None:
            n = f"up to {p.max_items}"
        elif isinstance(length, int):
            n = str(length)
        elif list(length) == list(range(min(length), max(length) + 1)):
            n = f"{min(length)} to {max(length)}"
        else:
            n = " or ".join(map(str, length))
        kind = f"list of {n} {p.item}"
        if p.frac:
            kind += ", or `{frac: [...]}`"
    else:
        kind = p.kind
    if p.nullable and p.kind != "path":
        kind += ", or `null`"
    return kind


def node_reference(registry=None) -> str:
    """The node reference as Markdown: a summary table, then one section per node type."""
    if registry is None:
        from graph.registry import default_registry

        registry = default_registry()
    specs = [registry.specs[name] for name in sorted(registry.specs)]
    lines = [f"{len(specs)} node types.", "", "| type | inputs -> outputs | what it does |",
             "|---|---|---|"]
    for s in specs:
        ins = ", ".join(p.name + ("?" if p.optional else "") for p in s.inputs) or "-"
        outs = ", ".join(p.name for p in s.outputs)
        lines.append(f"| [`{s.type}`](#{s.type}) | {text(ins)} -> {text(outs)} | {text(s.doc)} |")
    for s in specs:
        lines += ["", f"## `{s.type}` {{#{s.type}}}", "", text(s.doc), "",
                  f"Version {text(s.version)}."
                  + ("" if s.same_size else " Its map inputs may differ in size."), ""]
        if s.inputs:
            lines += ["| input | type | optional | documentation |", "|---|---|---|---|"]
            lines += [f"| `{p.name}` | [{p.type}](conventions.md#value-types) | "
                      f"{'yes' if p.optional else 'no'} | {text(p.doc)} |" for p in s.inputs]
        else:
            lines.append("No inputs: it reads a file or makes its value.")
        lines += ["", "| output | type | documentation |", "|---|---|---|"]
        lines += [f"| `{p.name}` | [{p.type}](conventions.md#value-types) | {text(p.doc)} |"
                  for p in s.outputs]
        lines.append("")
        if s.params:
            lines += ["| param | kind | default | range | documentation |", "|---|---|---|---|---|"]
            for p in s.params:
                default = "required" if p.required else _value(p.default)
                lines.append(f"| `{p.name}` | {_kind(p)} | {default} | {text(p.range_text())} | "
                             f"{text(p.doc)} |")
        else:
            lines.append("No params.")
    return "\n".join(lines) + "\n"


def writers_table(registry=None) -> str:
    """The file formats that outputs are written in, by value type and extension."""
    if registry is None:
        from graph.registry import default_registry

        registry = default_registry()
    lines = ["| value type | extension | written as |", "|---|---|---|"]
    for w in sorted(registry.writers.values(), key=lambda w: (w.type, w.ext)):
        lines.append(f"| [{w.type}](conventions.md#value-types) | `.{w.ext}` | {text(w.doc)} |")
    return "\n".join(lines) + "\n"


def presets_table() -> str:
    """The style presets: name, description and the params they set, by node type."""
    from graph.params import PRESET_DIR, available_presets, load_preset
    from graph.registry import default_registry

    registry = default_registry()
    lines = ["| preset | what it does | sets |", "|---|---|---|"]
    for name, path in available_presets([PRESET_DIR]).items():
        pr = load_preset(str(path), [], ROOT, registry)
        sets = "; ".join(f"`{t}`: " + ", ".join(f"{k} = {json.dumps(v)}" for k, v in ps.items())
                         for t, ps in pr.params.items())
        lines.append(f"| `{name}` | {text(pr.description)} | {text(sets)} |")
    return "\n".join(lines) + "\n"


def recipe_graph(path: str) -> str:
    """A shipped recipe's wiring as ``relief graph --format mermaid`` draws it."""
    from graph.plan import prepare, to_mermaid

    plan = prepare(ROOT / path, check_files=False)
    return "```mermaid\n" + to_mermaid(plan) + "```\n"


def gallery_table() -> str:
    """The gallery table of README.md, its picture paths made relative to docs/."""
    readme = (ROOT / "README.md").read_text()
    rows = []
    for line in readme.split("\n## Gallery", 1)[1].splitlines()[1:]:
        if line.startswith("## "):
            break
        if line.startswith("|"):
            rows.append(line.replace("](docs/gallery/", "](gallery/"))
    if not rows:
        raise ValueError("README.md has no gallery table")
    return "\n".join(rows) + "\n"


def expand(markdown: str) -> str:
    """The page's Markdown with every marker replaced by what it asks for."""
    def part(m):
        what, arg = m.groups()
        if what == "nodes":
            return node_reference()
        if what == "writers":
            return writers_table()
        if what == "presets":
            return presets_table()
        if what == "graph" and arg:
            return recipe_graph(arg)
        if what == "gallery":
            return gallery_table()
        raise ValueError(f"unknown generated part {m.group(0)}")

    return MARKER.sub(part, markdown)


# -- MkDocs hooks -------------------------------------------------------------------------------

def on_files(files, config):
    from mkdocs.structure.files import File

    for path in CARRIED:
        files.append(File.generated(config, path, abs_src_path=str(ROOT / path)))
    return files


def on_page_markdown(markdown, page, config, files):
    markdown = expand(markdown)
    depth = page.file.src_uri.count("/")
    for path in CARRIED:  # the repository-relative link, as seen from the site's copy
        markdown = markdown.replace(f"]({'../' * (depth + 1)}{path}",
                                    f"]({'../' * depth}{path}")
    return markdown
