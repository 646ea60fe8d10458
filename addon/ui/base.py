"""The one hardened operator base: every sdfm operator runs its work through `run()`; any
exception is reported in the UI with `self.report({'ERROR'}, ...)`, recorded in
`state.reports.operator_error` for tests, what the failed work created is removed (core/cleanup.py),
and the operator returns {'CANCELLED'} instead of raising into Blender."""

import functools
import threading
import traceback

import bpy

from ..core import native, registry, state, view
from ..core.cleanup import removing_new_data_on_error

_reports = state.reports  # this module owns operator_error and warnings
MAX_WARNING_REPORTS = 12  # more would bury the status bar; the rest are summarised in one line


def record(idname, message):
    _reports.operator_error = (idname, message)


class SdfmOperator:
    bl_options = {'REGISTER', 'UNDO'}
    needs_face = False

    @classmethod
    def poll(cls, context):
        if not cls.needs_face:
            return True
        return view.is_face(getattr(context, "active_object", None))

    def run(self, context):  # overridden: returns a message (or None) or a set
        raise NotImplementedError

    def warn(self, warnings):
        """Reports each warning (the frame it names included) in the UI and keeps them."""
        # The native warnings start with "warning: ", which the report's level already says.
        warnings = [w[len("warning: "):] if w.startswith("warning: ") else w for w in warnings]
        _reports.warnings.extend(warnings)
        for w in warnings[:MAX_WARNING_REPORTS]:
            self.report({'WARNING'}, w)
        if len(warnings) > MAX_WARNING_REPORTS:
            self.report({'WARNING'}, f"… and {len(warnings) - MAX_WARNING_REPORTS} more warnings (see the console)")
            for w in warnings[MAX_WARNING_REPORTS:]:
                print(f"sdfm: {w}")

    def execute(self, context):
        _reports.warnings.clear()
        try:
            with removing_new_data_on_error():
                result = self.run(context)
        except native.MissingNative as exc:
            return self._fail(str(exc))
        except Exception as exc:
            traceback.print_exc()
            return self._fail(str(exc) or type(exc).__name__)
        # A model file the work loaded unverified (no checksum): said where the user looks.
        self.warn(registry.take_unreported())
        if isinstance(result, set):
            return result
        if result:
            self.report({'INFO'}, result)
        return {'FINISHED'}

    def _fail(self, message):
        record(self.bl_idname, message)
        self.report({'ERROR'}, message)
        obj = getattr(bpy.context, "active_object", None)
        if view.is_face(obj):
            view.set_status(obj, 'ERROR', message)
        return {'CANCELLED'}


def window_manager(context):
    """context.window_manager (a function, so tests can record the progress calls)."""
    return context.window_manager


class Progress:
    """Blender's progress display (the cursor's counter) around a long operation:
    `with Progress(context, total) as p: ... p.step()`; always ended, also on errors."""

    def __init__(self, context, total):
        self.wm, self.total, self.done = window_manager(context), max(int(total), 1), 0

    def __enter__(self):
        self.wm.progress_begin(0, self.total)
        return self

    def step(self, k=1):
        self.done = min(self.done + k, self.total)
        self.wm.progress_update(self.done)

    def __exit__(self, *exc):
        self.wm.progress_end()
        return False


def in_background():
    """bpy.app.background (a function, so tests can drive the modal UI paths headless)."""
    return bpy.app.background


def guarded_modal(fn):
    """For modal(): an exception ends the operator with a report (after `self.cleanup(context)`
    removes its timer and progress display) instead of escaping into Blender's event loop."""
    @functools.wraps(fn)
    def modal(self, context, event):
        try:
            return fn(self, context, event)
        except Exception as exc:
            traceback.print_exc()
            try:
                self.cleanup(context)
            except Exception:
                pass
            return self._fail(str(exc) or type(exc).__name__)
    return modal


class FrameScanOperator(SdfmOperator):
    """An operator that reads the active face's animation over the scene's frames, then writes
    something from it (`finish`). From scripts and in background mode it runs at once; invoked
    from the UI it scans a few frames per timer tick with Blender's progress display and a
    status-bar line, and Esc stops it before anything is written."""
    needs_face = True
    FRAMES_PER_TICK = 4  # frame_set + evaluation per frame: a tick stays well under 0.1 s
    verb = "Scanning"

    def finish(self, context, scanned):  # overridden: writes the result, returns a message
        raise NotImplementedError

    def run(self, context):
        from ..core import bake

        obj = context.active_object
        return self.finish(context, bake.animation_weights(context.scene, obj, bake.scene_frames(context.scene)))

    def start(self, context):
        """Begins the modal scan (UI); returns the operator result."""
        from ..core import bake

        _reports.warnings.clear()
        try:
            self._scan = bake.FrameScan(context.scene, context.active_object, bake.scene_frames(context.scene))
        except Exception as exc:
            return self._fail(str(exc) or type(exc).__name__)
        wm = window_manager(context)
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.progress_begin(0, max(len(self._scan.frames), 1))
        self._status(context)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _status(self, context):
        scan = self._scan
        context.workspace.status_text_set(f"sdfm: {self.verb} frame {scan.done}/{len(scan.frames)} (Esc cancels)")

    @guarded_modal
    def modal(self, context, event):
        if event is not None and event.type == 'ESC':
            done = self._scan.done
            self.cleanup(context)
            self.report({'WARNING'}, f"{self.bl_label} cancelled after {done} frames: nothing written")
            return {'CANCELLED'}
        if event is None or event.type != 'TIMER':
            return {'PASS_THROUGH'}
        self._scan.step(self.FRAMES_PER_TICK)
        window_manager(context).progress_update(self._scan.done)
        self._status(context)
        if not self._scan.finished:
            return {'RUNNING_MODAL'}
        scanned = self._scan.result()
        self.cleanup(context)
        with removing_new_data_on_error():
            message = self.finish(context, scanned)
        if message:
            self.report({'INFO'}, message)
        return {'FINISHED'}

    def cleanup(self, context):
        scan = getattr(self, "_scan", None)
        if scan is not None:
            scan.restore()
        wm = window_manager(context)
        if getattr(self, "_timer", None) is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
            wm.progress_end()
        context.workspace.status_text_set(None)

    def wants_modal(self):
        """Invoked from the UI (not a script's EXEC call) and with a window to run in."""
        return not in_background() and self.options.is_invoke


class WorkerOperator(SdfmOperator):
    """An operator whose UI path runs its long work in a worker thread, so the interface stays
    responsive, while modal() polls the thread on a timer and finishes on the main thread (where
    Blender data may be touched). `invoke` makes `self._state` (a dict with "result" and "error",
    and whatever the work reports into), then calls `start_worker`."""

    def start_worker(self, context, name, job, seconds):
        """Runs `job()` in a daemon thread called `name` (`self._thread`): what it returns goes to
        `self._state["result"]`, the message of what it raises to `self._state["error"]`; adds the
        timer (`self._timer`, every `seconds`) whose events drive modal()."""
        state = self._state

        def work():
            try:
                state["result"] = job()
            except Exception as exc:
                state["error"] = str(exc) or type(exc).__name__

        self._thread = threading.Thread(target=work, name=name, daemon=True)
        self._thread.start()
        self._timer = context.window_manager.event_timer_add(seconds, window=context.window)


def draw_status(layout, obj):
    level, message = view.status(obj)
    if message:
        box = layout.box()
        icon = {'ERROR': 'ERROR', 'WARNING': 'INFO'}.get(level, 'NONE')
        for i, line in enumerate(_wrap(message, 48)):
            box.label(text=line, icon=icon if i == 0 else 'BLANK1')


def _wrap(text, width):
    words, lines, line = text.split(), [], ""
    for w in words:
        if len(line) + len(w) + 1 > width and line:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}".strip()
    return lines + [line] if line else lines


class SdfmPanel:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Face"


class FaceSubPanel(SdfmPanel):
    """A panel under the Face panel, shown only while a face is active."""
    bl_parent_id = "SDFM_PT_face"

    @classmethod
    def poll(cls, context):
        return view.is_face(context.active_object)
