"""The 3D view's direction as the recipe's ``up``, ``yaw``, ``pitch`` and ``roll``.

Blender's ``region_3d.view_rotation`` is the quaternion of the view in world space: its
rotation matrix has the view's right, up and backward axes (x, y, z; the view looks along its
-z) as columns. The model is exported in world coordinates, so the rotation taking it to view
coordinates is that matrix's transpose. ``render_mesh`` uses the same view axes (x right, y up,
z toward the viewer, docs/conventions.md) and builds its rotation as
``Rz(roll) @ Rx(pitch) @ Ry(yaw) @ R_up`` (``nodes.render_mesh.view_rotation``). Blender being
Z-up, ``up`` is always ``z`` (Blender's front view, numpad 1, is then yaw, pitch and roll 0), and
the rest is one decomposition of ``A = world_to_view @ R_up^T`` into those three turns:

- ``pitch = asin(A[2][1])`` in [-90, 90] (the view's elevation: 90 = from above);
- ``yaw = atan2(-A[2][0], A[2][2])`` (the turn about the world's Z axis);
- ``roll = atan2(-A[0][1], A[1][1])`` (the turn of the picture about the line of sight).

Looking straight down or up (``|A[2][1]| = 1``) yaw and roll turn about one axis: roll is then
0 and yaw ``atan2(A[0][2], A[0][0])``. Angles are rounded to 1e-4 degrees, so that the float
noise of a view does not change the cache key of an unchanged view.

Pure Python (no ``bpy``, no numpy): the tests check it against ``render_mesh``'s rotation.
"""

from __future__ import annotations

import math

UP = "z"
# render_mesh's up mapping for "z": p_view = R_UP @ p_model
R_UP = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0))
DIGITS = 4


def quaternion_matrix(q) -> tuple:
    """The 3 x 3 rotation (rows) of a quaternion ``(w, x, y, z)``, normalised first."""
    w, x, y, z = (float(t) for t in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0:
        raise ValueError("the view quaternion is zero")
    w, x, y, z = w / n, x / n, y / n, z / n
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def _matmul(a, b) -> tuple:
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3))
                 for i in range(3))


def _transpose(a) -> tuple:
    return tuple(tuple(a[j][i] for j in range(3)) for i in range(3))


def _angle(radians: float) -> float:
    value = round(math.degrees(radians), DIGITS)
    if value == -180.0:
        value = 180.0
    return value + 0.0  # -0.0 -> 0.0


def view_params(view_rotation) -> dict:
    """``{"up", "yaw", "pitch", "roll"}`` for ``render_mesh`` so that it shows the world as a
    3D view whose ``view_rotation`` is the quaternion ``(w, x, y, z)`` shows it."""
    world_to_view = _transpose(quaternion_matrix(view_rotation))
    a = _matmul(world_to_view, _transpose(R_UP))
    s = max(-1.0, min(1.0, a[2][1]))
    pitch = math.asin(s)
    if math.sqrt(a[2][0] ** 2 + a[2][2] ** 2) > 1e-9:
        yaw = math.atan2(-a[2][0], a[2][2])
        roll = math.atan2(-a[0][1], a[1][1])
    else:  # straight down or up: one turn left, given to yaw
        yaw = math.atan2(a[0][2], a[0][0])
        roll = 0.0
    return {"up": UP, "yaw": _angle(yaw), "pitch": _angle(pitch), "roll": _angle(roll)}


# Blender's numpad views as view_rotation quaternions (w, x, y, z)
FRONT = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)
TOP = (1.0, 0.0, 0.0, 0.0)
RIGHT = (0.5, 0.5, 0.5, 0.5)


def orbit(yaw_degrees: float = 0.0, pitch_degrees: float = 0.0) -> tuple:
    """The view quaternion whose :func:`view_params` are ``yaw_degrees`` and
    ``pitch_degrees`` (roll 0): the front view orbited about the world's Z axis (positive: the
    view moves toward -X and shows the object's left side, as ``render_mesh``'s yaw does), then
    raised (positive: seen from above). For scripts and tests that have no 3D view."""
    a = math.radians(yaw_degrees) / 2
    b = math.radians(pitch_degrees) / 2
    qz = (math.cos(a), 0.0, 0.0, -math.sin(a))  # about world Z, taking the front to yaw
    qx = (math.cos(b), -math.sin(b), 0.0, 0.0)  # then tilting the view down onto the object
    return _qmul(_qmul(qz, FRONT), qx)


def _qmul(p, q) -> tuple:
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)
