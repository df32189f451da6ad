"""The controls of the Relief panel: which param of which node each one sets, with its range.

Each control is one param of one node of the add-on's recipe (:mod:`.recipe`), passed to
``relief run`` as ``--set ID.PARAM=VALUE``. Kinds, bounds, choices and docs are copied from the
node declarations (``relief nodes --json``; ``tests/blender/test_parts.py`` checks
that they still match), because the engine runs outside Blender's Python and its declarations
cannot be imported here. The default is the recipe's own value.

A bound the declaration gives as exclusive (``> 0``) becomes the smallest value Blender's
property allows, :data:`EXCLUSIVE_STEP` above it. ``soft`` is the slider's working range.

The presets are the style presets of ``graphs/presets/`` whose every param is one of these
controls; choosing one sets those controls (the run then passes the controls alone).

Pure Python: no ``bpy``, so that the tests can import it anywhere.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

EXCLUSIVE_STEP = 1e-3


@dataclass(frozen=True)
class Control:
    name: str  # the property on scene.relief
    node: str  # the node id in the recipe
    node_type: str
    param: str
    kind: str  # float, int or choice (as relief nodes --json says)
    default: object
    doc: str
    label: str
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    soft: tuple | None = None
    choices: tuple = ()

    @property
    def low(self):
        """The smallest value the property takes."""
        if self.ge is not None:
            return self.ge
        if self.gt is not None:
            return self.gt + EXCLUSIVE_STEP
        return None

    @property
    def ref(self) -> str:
        return f"{self.node}.{self.param}"


CONTROLS = (
    Control("sigma_c", "split", "bilateral_split", "sigma_c", "float", 4.0,
            "spatial sigma in pixels (window ceil(3 sigma_c))", "Sigma c",
            gt=0, le=500, soft=(0.5, 32)),
    Control("beta", "boost", "tune_detail", "beta", "float", 1.0,
            "gain of the detail angle", "Beta", ge=0, le=100, soft=(0, 3)),
    Control("gamma", "boost", "tune_detail", "gamma", "float", 0.7,
            "exponent of the detail angle (< 1 boosts small details)", "Gamma",
            ge=0.01, le=100, soft=(0.1, 3)),
    Control("alpha", "grad", "gradient", "alpha", "float", 1.0,
            "exponent of nz; -1 = exact integration, larger = flatter", "Alpha",
            ge=-1, le=100, soft=(-1, 4)),
    Control("lambda_", "relief", "solve", "lambda", "float", 0.05,
            "weight of the (z - h)^2 term", "Lambda", ge=0, le=1e6, soft=(0, 2)),
    Control("size", "model", "render_mesh", "size", "int", 512,
            "output width in pixels (height from the model's aspect)", "Size px",
            ge=1, le=16384, soft=(64, 2048)),
    Control("width_mm", "solid", "mesh", "width_mm", "float", 100.0,
            "X extent of the plate in mm (Y follows the aspect; crop: mask: the picture's "
            "width)", "Width mm", ge=0.1, le=100000, soft=(10, 500)),
    Control("depth_mm", "solid", "mesh", "depth_mm", "float", 5.0,
            "relief depth in mm (above the plate; sunken: below its top)", "Depth mm",
            ge=0, le=100000, soft=(0.5, 30)),
    Control("style", "solid", "mesh", "style", "choice", "raised",
            "raised: the object stands on the plate; sunken: carved into it, the plate's top "
            "the highest level", "Style", choices=("raised", "sunken")),
    Control("plate", "solid", "mesh", "plate", "choice", "rectangle",
            "the plate's outline, inscribed in its rectangle (crop: plate or fit)", "Plate",
            choices=("rectangle", "rounded", "ellipse")),
    Control("simplify_mm", "solid", "mesh", "simplify_mm", "float", 0.02,
            "largest vertical deviation of a simplified top (0 = keep every sample)",
            "Simplify mm", ge=0, le=100000, soft=(0, 0.2)),
)

BY_NAME = {c.name: c for c in CONTROLS}

# the view: set from the 3D view on every run (see .view), never a control
VIEW_NODE = "model"
VIEW_PARAMS = ("up", "yaw", "pitch", "roll")
MESH_PARAM = "path"

# style presets (graphs/presets/NAME.yaml) as the controls they set
PRESETS = {
    "boost-details": ("boost details - R(theta) with beta 1, gamma 1/2 (Fig. dragon b)",
                      {"beta": 1.0, "gamma": 0.5}),
    "flattened": ("flattened - steep parts compressed (alpha 2) and a pull toward the base "
                  "plane (lambda 0.3); details stay", {"alpha": 2.0, "lambda_": 0.3}),
    "layered": ("layered - a strong pull toward the auxiliary h function (steps give distinct "
                "depth levels)", {"alpha": 1.5, "lambda_": 0.6}),
    "round": ("round, full volume - the normals integrated as they are (alpha 0), no pull "
              "toward the plane", {"alpha": 0.0, "lambda_": 0.0}),
    "soften-details": ("soften details - R(theta) with beta 1/2, gamma 2 (Fig. dragon c)",
                       {"beta": 0.5, "gamma": 2.0}),
}


def defaults() -> dict:
    """Every control's default, by control name."""
    return {c.name: c.default for c in CONTROLS}


def sets(values: dict) -> list[str]:
    """``ID.PARAM=VALUE`` for every control in ``values`` (by control name), in the order of
    :data:`CONTROLS`; VALUE is YAML (a float always with a point, so it stays a float)."""
    out = []
    for c in CONTROLS:
        if c.name in values:
            out.append(f"{c.ref}={yaml_scalar(values[c.name])}")
    return out


def yaml_scalar(value) -> str:
    """A bool, number or plain word as YAML that reads back as the same value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(shortest_float32(value))
        mantissa, e, exponent = text.partition("e")
        if "." not in mantissa and mantissa not in ("inf", "-inf", "nan"):
            mantissa += ".0"
        return mantissa + e + exponent
    return str(value)


def shortest_float32(value: float) -> float:
    """The shortest decimal that reads as the same 32-bit float as ``value``: Blender keeps
    float properties in 32 bits, so a slider's 0.05 is 0.0500000007...; this gives back 0.05,
    the value a recipe or ``relief run --set`` would write."""
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        return value
    try:
        target = struct.pack("<f", value)
    except OverflowError:  # beyond 32 bits: Blender could not have stored it
        return value
    for digits in range(1, 10):
        candidate = float(f"{value:.{digits}g}")
        if struct.pack("<f", candidate) == target:
            return candidate
    return struct.unpack("<f", target)[0]
