"""The Blender extension's tests: run by `make test-blender`, never by `make test`.

They need ``RELIEF_BLENDER_TESTS=1`` (the make target sets it). Run with the project's
``.venv``, ``test_parts.py`` checks the extension's pure modules against the engine (the view
math against render_mesh's rotation, the controls against the node declarations) and the
manifest and zip; run with ``.venv-blender`` (Blender as the ``bpy`` module), ``test_addon.py``
installs the built zip in a headless Blender and drives ``.venv/bin/relief`` with it.

Blender's user folders (extensions, preferences) and the engine's cache are temporary folders
here, so the tests write nothing in the user's home.
"""

from __future__ import annotations

import atexit
import importlib.util
import os
import shutil
import tempfile

HAVE_BPY = importlib.util.find_spec("bpy") is not None

if not os.environ.get("RELIEF_BLENDER_TESTS"):
    collect_ignore_glob = ["test_*.py"]
elif HAVE_BPY:
    collect_ignore_glob = ["test_parts.py"]
    _home = tempfile.mkdtemp(prefix="relief-blender-tests-")
    atexit.register(shutil.rmtree, _home, True)
    # before bpy is imported: Blender reads its user folders once
    os.environ["BLENDER_USER_RESOURCES"] = os.path.join(_home, "blender")
    os.environ["RELIEF_CACHE_DIR"] = os.path.join(_home, "cache")
else:
    collect_ignore_glob = ["test_addon.py"]
