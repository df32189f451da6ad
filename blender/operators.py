"""The operators: ``relief.make`` (Make relief), ``relief.cancel``, ``relief.studio`` (Open in
studio) and ``relief.stop_studio``.

``relief.make`` exports the active object (:mod:`.meshes`), turns the view into the recipe's
view params (:mod:`.view`) and starts ``relief run`` (:mod:`.engine`) on the recipe in a
temporary folder. From the panel's button it is modal: a timer polls the run, the status bar
shows the node running, Esc cancels. From a script it returns at once and a timer polls the run
(``relief.cancel`` ends it), or with ``wait=True`` it returns when the relief is in the scene.
Only a successful run touches the scene: the solid becomes (or updates) ``<object>_relief``,
the height field an image, the report the object's custom properties. A failure is reported as
its one line; the temporary folder is removed in every case.

``relief.studio`` writes the recipe with the controls' values and the view into a temporary
folder beside the exported model and starts ``relief studio`` on it; the page opens in the
browser. When the studio saves that recipe, the next ``relief.make`` reads the saved values
back into ``scene.relief`` first.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
import time
import webbrowser

import bpy
from bpy.props import BoolProperty, FloatVectorProperty

from . import controls, engine, meshes, props, recipe, view

TIMER_STEP = 0.1


class Job:
    """A run of ``relief run`` for one object, from the export to the object in the scene."""

    def __init__(self, context, source, view_params: dict, values: dict, recipe_path: str,
                 relief: str):
        self.t0 = time.perf_counter()
        self.scene_name = context.scene.name
        self.source_name = source.name
        self.view = view_params
        self.values = values
        self.builtin = not recipe_path
        self.folder = tempfile.mkdtemp(prefix="relief-blender-")
        self.result = None  # the relief object's name, once imported
        self.error = None
        self.timings = {}  # wall seconds of the add-on's steps: export, engine, import
        self.result_note = ""
        try:
            mesh = os.path.join(self.folder, recipe.MESH_FILE)
            vertices, faces = meshes.evaluated_triangles(source, context.evaluated_depsgraph_get())
            if len(faces) == 0:
                raise UserFacing(f"{source.name} has no faces to make a relief of")
            meshes.write_ply(mesh, vertices, faces)
            if self.builtin:
                recipe_path = os.path.join(self.folder, "recipe.yaml")
                with open(recipe_path, "w", encoding="utf-8") as fh:
                    fh.write(recipe.recipe_text())
            self.recipe_path = recipe_path
            self.out = os.path.join(self.folder, "out")
            args = recipe.run_args(relief, recipe_path, self.out, values, view_params, mesh)
            # what the run set (the model's path, a temporary file, left out)
            self.params = {c.ref: values[c.name] for c in controls.CONTROLS}
            self.params.update({f"{controls.VIEW_NODE}.{k}": view_params[k]
                                for k in controls.VIEW_PARAMS})
            self.timings["export"] = time.perf_counter() - self.t0
            self.run = engine.Run(args, cwd=self.folder,
                                  report_path=os.path.join(self.out, recipe.REPORT_FILE),
                                  nodes=7 if self.builtin else None)
        except BaseException:
            self.cleanup()
            raise

    @property
    def pid(self) -> int:
        return self.run.pid

    def poll(self) -> bool:
        """True once the run has ended. The relief is imported as soon as the report says the
        run succeeded (its outputs are complete then), while the process is still exiting."""
        ended = self.run.poll()
        if self.result is None and self.error is None:
            report = self.run.result_ready() if not ended else None
            if report is not None:
                try:
                    self._import(report)
                except Exception:  # noqa: BLE001 - tried again, and reported, at the end
                    pass
        return ended

    def wait(self) -> None:
        while not self.poll():
            self.run.sleep()

    def cancel(self) -> None:
        self.run.cancel()
        if self.result is None:  # imported already: the run was complete
            self.error = "cancelled"
        self.cleanup()

    def finish(self) -> str:
        """Import the result (after a successful run) and remove the folder; the message to
        report. Sets :attr:`error` on failure, leaving the scene as it was."""
        try:
            if self.result is None:
                if self.run.error:
                    self.error = self.run.error
                    return self.error
                self._import(self.run.report)
            elif self.run.error and not self.run.cancelled:
                self.result_note = f" ({self.run.error} after writing its outputs)"
            report = self.run.report or self.run.early_report
            counts = {}
            for r in report["nodes"].values():
                counts[r["status"]] = counts.get(r["status"], 0) + 1
            summary = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
            return (f"{self.result}: made in {time.perf_counter() - self.t0:.1f} s ({summary})"
                    + self.result_note)
        except UserFacing as exc:
            self.error = str(exc)
            return self.error
        except Exception as exc:  # noqa: BLE001 - one line for the user, never a traceback
            self.error = f"cannot bring the relief in: {type(exc).__name__}: {exc}".splitlines()[0]
            return self.error
        finally:
            self.cleanup()

    def _outputs(self, report: dict):
        outputs = report.get("outputs", {})
        solid = height = None
        for name, o in outputs.items():
            path = o.get("path") or os.path.join(self.out, name)
            if not os.path.isabs(path):
                path = os.path.join(self.folder, path)
            ext = os.path.splitext(name)[1].lower()
            if solid is None and ext == ".stl":
                solid = path
            if ext in (".exr", ".tif", ".tiff", ".png") and str(o.get("ref", "")).endswith(
                    ".height") and (height is None or name == recipe.HEIGHT_OUTPUT):
                height = path
        if solid is None:
            raise UserFacing(f"{self.recipe_path} writes no .stl output")
        return solid, height

    def _import(self, report: dict) -> None:
        """The relief into the scene (sets :attr:`result`, the object's name)."""
        t0 = time.perf_counter()
        self.timings["engine"] = t0 - self.t0 - self.timings["export"]
        scene = bpy.data.scenes.get(self.scene_name)
        source = bpy.data.objects.get(self.source_name)
        if scene is None or source is None:
            raise UserFacing(f"{self.source_name} is gone: the relief was not imported")
        solid, height = self._outputs(report)
        name = f"{self.source_name}_relief"
        mesh, extent = meshes.solid_mesh(name, solid, scene)
        try:
            image = meshes.height_image(f"{name}_height", height) if height else None
            obj, _ = meshes.place(scene, source, name, mesh, extent)
        except BaseException:
            if mesh.users == 0:
                bpy.data.meshes.remove(mesh)
            raise
        self.timings["import"] = time.perf_counter() - t0
        meshes.record(obj, report, self.params,
                      "(built-in)" if self.builtin else self.recipe_path,
                      image.name if image else None)
        obj["relief_seconds"].update({f"blender_{k}": v for k, v in self.timings.items()})
        obj["relief_source"] = self.source_name
        obj["relief_view"] = dict(self.view)
        self.result = obj.name

    def cleanup(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


class UserFacing(Exception):
    """A one-line message for the user (no traceback)."""


class State:
    """What runs now: the one job, the studio session, the last message."""

    job: Job | None = None
    studio = None  # StudioSession
    last: tuple = ("", "")  # (level, message) of the last finished job


def last_result() -> tuple:
    """``(level, message)`` of the last job that finished (for scripts)."""
    return State.last


def _view3d(context):
    area = context.area if context.area and context.area.type == "VIEW_3D" else None
    if area is None and context.screen is not None:
        area = next((a for a in context.screen.areas if a.type == "VIEW_3D"), None)
    if area is None:
        return None
    return area.spaces.active.region_3d


def view_rotation_of(context, explicit=None) -> tuple:
    """The view quaternion: ``explicit`` when given, else the 3D view's (its camera's in camera
    view), else the front view."""
    if explicit is not None:
        return tuple(explicit)
    rv3d = _view3d(context)
    if rv3d is None:
        return view.FRONT
    if rv3d.view_perspective == "CAMERA" and context.scene.camera is not None:
        return tuple(context.scene.camera.matrix_world.to_quaternion())
    return tuple(rv3d.view_rotation)


def _recipe_path(context) -> str:
    path = context.scene.relief.recipe
    if not path:
        return ""
    path = os.path.abspath(bpy.path.abspath(path))
    if not os.path.isfile(path):
        raise UserFacing(f"recipe not found: {path}")
    return path


def _relief(context, recipe_path: str) -> str:
    prefs = props.preferences(context)
    pref = prefs.relief_path if prefs is not None else ""
    starts = [recipe_path, bpy.data.filepath]
    found = recipe.find_relief(bpy.path.abspath(pref) if pref else "", starts)
    if found is None:
        raise UserFacing("the relief command was not found: set its path in the add-on's "
                         "preferences (relief executable)" if not pref else
                         f"the relief executable was not found: {pref}")
    return found


def _source(context):
    obj = context.active_object
    if obj is None or obj.type not in meshes.GEOMETRY_TYPES:
        raise UserFacing("select a mesh object (the active object) to make a relief of")
    return obj


def _take_studio_values(context) -> str | None:
    """If the studio saved its recipe since it was read last, its values into scene.relief;
    returns a message then."""
    session = State.studio
    if session is None:
        return None
    try:
        with open(session.recipe_path, "rb") as fh:
            data = fh.read()
    except OSError:
        return None
    digest = hashlib.sha256(data).hexdigest()
    if digest == session.digest:
        return None
    session.digest = digest
    found = recipe.control_values(recipe.read_params(data.decode("utf-8", "replace")))
    settings = context.scene.relief
    for name, value in found.items():
        setattr(settings, name, value)
    return f"took the studio's saved values ({len(found)} controls)"


def _end_job(level: str, message: str) -> None:
    State.job = None
    State.last = (level, message)
    _status(None)


def _status(text) -> None:
    for window in getattr(bpy.context.window_manager, "windows", []):
        try:
            window.workspace.status_text_set(text)
        except (AttributeError, RuntimeError):
            pass


def _redraw(context) -> None:
    for area in context.screen.areas if context.screen else ():
        if area.type == "VIEW_3D":
            area.tag_redraw()


def _poll_timer():
    """The timer of a job started from a script (no modal handler): None ends it."""
    job = State.job
    if job is None:
        return None
    if not job.poll():
        _status(job.run.status().replace(" (Esc cancels)", ""))
        return TIMER_STEP
    message = job.finish()
    _end_job("ERROR" if job.error else "INFO", message)
    print(f"reliefgraph: {message}")
    return None


class RELIEF_OT_make(bpy.types.Operator):
    """Make a bas-relief of the active object as the 3D view shows it"""

    bl_idname = "relief.make"
    bl_label = "Make relief"
    bl_options = {"REGISTER"}

    wait: BoolProperty(name="Wait", default=False, options={"SKIP_SAVE"},
                       description="run to the end before returning (for scripts)")
    view_quaternion: FloatVectorProperty(
        name="View rotation", size=4, default=(1.0, 0.0, 0.0, 0.0), options={"SKIP_SAVE"},
        description="the view as region_3d.view_rotation (w, x, y, z); when set, used instead "
                    "of the 3D view's")

    @classmethod
    def poll(cls, context):
        return State.job is None

    def _start(self, context) -> Job | None:
        try:
            note = _take_studio_values(context)
            if note:
                self.report({"INFO"}, note)
            source = _source(context)
            recipe_path = _recipe_path(context)
            relief = _relief(context, recipe_path)
            explicit = (tuple(self.view_quaternion)
                        if self.properties.is_property_set("view_quaternion") else None)
            params = view.view_params(view_rotation_of(context, explicit))
            job = Job(context, source, params, props.values(context.scene.relief),
                      recipe_path, relief)
        except (UserFacing, ValueError, OSError) as exc:
            self.report({"ERROR"}, str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
            return None
        State.job = job
        return job

    def _done(self, job: Job):
        message = job.finish()
        level = "ERROR" if job.error else "INFO"
        _end_job(level, message)
        self.report({level}, message)
        return {"CANCELLED"} if job.error else {"FINISHED"}

    def execute(self, context):
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        if self.wait:
            job.wait()
            return self._done(job)
        bpy.app.timers.register(_poll_timer, first_interval=TIMER_STEP)
        return {"FINISHED"}

    def invoke(self, context, event):
        if self.wait or context.window is None:
            return self.execute(context)
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(TIMER_STEP, window=context.window)
        wm.modal_handler_add(self)
        _status(job.run.status())
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = State.job
        if job is None or job.run.cancelled:  # cancelled from the panel
            self._stop_timer(context)
            self.report({"WARNING"}, "relief: cancelled")
            return {"CANCELLED"}
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
            _end_job("WARNING", "cancelled")
            self._stop_timer(context)
            self.report({"WARNING"}, "relief: cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not job.poll():
            _status(job.run.status())
            _redraw(context)
            return {"RUNNING_MODAL"}
        self._stop_timer(context)
        result = self._done(job)
        _redraw(context)
        return result

    def _stop_timer(self, context):
        timer = getattr(self, "_timer", None)
        if timer is not None:
            context.window_manager.event_timer_remove(timer)
            self._timer = None
        _status(None)


class RELIEF_OT_cancel(bpy.types.Operator):
    """Stop the relief being made (its process and everything it started)"""

    bl_idname = "relief.cancel"
    bl_label = "Cancel"

    @classmethod
    def poll(cls, context):
        return State.job is not None

    def execute(self, context):
        job = State.job
        job.cancel()
        _end_job("WARNING", "cancelled")
        self.report({"WARNING"}, "relief: cancelled")
        return {"FINISHED"}


class StudioSession:
    def __init__(self, folder: str, recipe_path: str, studio: engine.Studio):
        self.folder = folder
        self.recipe_path = recipe_path
        self.studio = studio
        with open(recipe_path, "rb") as fh:
            self.digest = hashlib.sha256(fh.read()).hexdigest()

    def stop(self) -> None:
        self.studio.stop()
        shutil.rmtree(self.folder, ignore_errors=True)


def stop_studio() -> None:
    if State.studio is not None:
        State.studio.stop()
        State.studio = None


def _open_browser(url: str) -> None:
    webbrowser.open(url)


class RELIEF_OT_studio(bpy.types.Operator):
    """Tune the relief of the active object live in the browser (relief studio)"""

    bl_idname = "relief.studio"
    bl_label = "Open in studio"

    wait: BoolProperty(name="Wait", default=False, options={"SKIP_SAVE"},
                       description="return once the studio has printed its address")
    view_quaternion: FloatVectorProperty(
        name="View rotation", size=4, default=(1.0, 0.0, 0.0, 0.0), options={"SKIP_SAVE"},
        description="the view as region_3d.view_rotation (w, x, y, z); when set, used instead "
                    "of the 3D view's")

    def execute(self, context):
        folder = None
        try:
            source = _source(context)
            if context.scene.relief.recipe:
                raise UserFacing("Open in studio works on the add-on's own recipe (clear the "
                                 "Recipe field); run relief studio on a recipe of your own")
            relief = _relief(context, "")
            explicit = (tuple(self.view_quaternion)
                        if self.properties.is_property_set("view_quaternion") else None)
            params = view.view_params(view_rotation_of(context, explicit))
            folder = tempfile.mkdtemp(prefix="relief-studio-")
            vertices, faces = meshes.evaluated_triangles(source, context.evaluated_depsgraph_get())
            if len(faces) == 0:
                raise UserFacing(f"{source.name} has no faces to make a relief of")
            meshes.write_ply(os.path.join(folder, recipe.MESH_FILE), vertices, faces)
            path = os.path.join(folder, "recipe.yaml")
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(recipe.recipe_text(props.values(context.scene.relief), params))
            stop_studio()
            studio = engine.Studio(recipe.studio_args(relief, path, os.path.join(folder, "out")),
                                   cwd=folder, on_url=_open_browser)
            State.studio = StudioSession(folder, path, studio)
            folder = None
        except (UserFacing, ValueError, OSError) as exc:
            self.report({"ERROR"}, str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
            return {"CANCELLED"}
        finally:
            if folder is not None:
                shutil.rmtree(folder, ignore_errors=True)
        if self.wait:
            studio.ready.wait(120)
            if studio.url is None:
                message = studio.error or "relief studio did not start in 120 s"
                stop_studio()
                self.report({"ERROR"}, message)
                return {"CANCELLED"}
            self.report({"INFO"}, f"relief studio: {studio.url}")
        else:
            self.report({"INFO"}, "relief studio starting: it opens in the browser")
        return {"FINISHED"}


class RELIEF_OT_stop_studio(bpy.types.Operator):
    """Stop the studio (unsaved changes in it are lost)"""

    bl_idname = "relief.stop_studio"
    bl_label = "Stop studio"

    @classmethod
    def poll(cls, context):
        return State.studio is not None

    def execute(self, context):
        stop_studio()
        return {"FINISHED"}


CLASSES = (RELIEF_OT_make, RELIEF_OT_cancel, RELIEF_OT_studio, RELIEF_OT_stop_studio)


def shutdown() -> None:
    """End what runs (the job, the studio) and remove their folders: on unregister and when
    Blender quits (the children run in process groups of their own, which Blender's exit
    would not end)."""
    job = State.job
    if job is not None:
        job.cancel()
        State.job = None
    stop_studio()


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    atexit.register(shutdown)


def unregister():
    atexit.unregister(shutdown)
    shutdown()
    if bpy.app.timers.is_registered(_poll_timer):
        bpy.app.timers.unregister(_poll_timer)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
