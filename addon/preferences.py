"""Add-on preferences: model files, device, threads; whether the native module and PyTorch are
found, what is missing and how to install it, and a button that installs the pinned PyTorch
into Blender's Python with pip in a background process (progress in the status bar)."""

import os
import queue
import re
import subprocess
import sys
import threading

import bpy

from .core import native, registry
from .ui import base
from .ui.base import SdfmOperator, _wrap, guarded_modal

ADDON = __package__  # "sdfm" package id: bl_ext.<repo>.sdfm as an extension, "addon" in tests


class SDFM_PG_model_file(bpy.types.PropertyGroup):
    path: bpy.props.StringProperty(name="Model File", subtype='FILE_PATH')


def _device_changed(self, context):
    registry.settings["device"] = self.device
    registry.clear()  # models are reloaded on the new device when next used


def _threads_changed(self, context):
    apply_threads(self.threads)


def apply_threads(n):
    if n <= 0:
        return
    os.environ["OMP_NUM_THREADS"] = str(n)  # for a libtorch not loaded yet
    try:
        if native.torch_found():
            import torch  # the libtorch sdfm runs on: its thread pool is process-wide
            torch.set_num_threads(n)
    except Exception as exc:
        print(f"sdfm: could not set {n} threads: {exc}")


class SDFM_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    model_files: bpy.props.CollectionProperty(type=SDFM_PG_model_file)
    device: bpy.props.EnumProperty(
        name="Device", default='auto', update=_device_changed,
        items=(('auto', "Auto", "CUDA when available, else CPU"), ('cpu', "CPU", ""), ('cuda', "CUDA", "")))
    threads: bpy.props.IntProperty(name="Threads", default=0, min=0, max=256, update=_threads_changed,
                                   description="CPU threads for libtorch (0: libtorch's default)")
    torch_target: bpy.props.StringProperty(
        name="PyTorch Folder", subtype='DIR_PATH',
        description="Where Install PyTorch puts it (added to sys.path); empty: the add-on's user folder")

    def draw(self, context):
        layout = self.layout
        ok, message = native.status()
        box = layout.box()
        for i, line in enumerate(_wrap(message, 90)):
            box.label(text=line, icon=('CHECKMARK' if ok else 'ERROR') if i == 0 else 'BLANK1')
        if not native.torch_found():
            box.label(text=f"Blender's Python: {sys.executable}")
            row = box.row()
            row.operator("sdfm.install_torch", icon='IMPORT')
            row.prop(self, "torch_target", text="")
        if _install_state["running"]:
            box.label(text=f"installing: {_install_state['line'][:80]}", icon='TIME')
        layout.prop(self, "device")
        layout.prop(self, "threads")
        layout.label(text="Model files")
        for i, item in enumerate(self.model_files):
            row = layout.row(align=True)
            row.prop(item, "path", text="")
            row.operator("sdfm.remove_model_file", text="", icon='X').index = i
        layout.operator("sdfm.add_model_file", icon='ADD')


def preferences(context=None):
    addon = (context or bpy.context).preferences.addons.get(ADDON)
    return addon.preferences if addon is not None else None


def torch_target_dir(prefs=None, create=True):
    """Where Install PyTorch puts it: the preference, else the extension's user folder."""
    if prefs is not None and prefs.torch_target:
        return bpy.path.abspath(prefs.torch_target)
    try:
        return bpy.utils.extension_path_user(ADDON, path="site-packages", create=create)
    except Exception:  # not installed as an extension
        return bpy.utils.user_resource('SCRIPTS', path="sdfm-site-packages", create=create)


def ensure_on_path(folder):
    if folder and os.path.isdir(folder) and folder not in sys.path:
        sys.path.append(folder)


class SDFM_OT_add_model_file(SdfmOperator, bpy.types.Operator):
    """Add a model file slot"""
    bl_idname = "sdfm.add_model_file"
    bl_label = "Add Model File"
    bl_options = {'REGISTER'}

    def run(self, context):
        prefs = preferences(context)
        if prefs is None:
            raise RuntimeError("the add-on's preferences are not available (add-on not enabled)")
        prefs.model_files.add()


class SDFM_OT_remove_model_file(SdfmOperator, bpy.types.Operator):
    """Remove this model file slot"""
    bl_idname = "sdfm.remove_model_file"
    bl_label = "Remove Model File"
    bl_options = {'REGISTER'}
    index: bpy.props.IntProperty()

    def run(self, context):
        prefs = preferences(context)
        if prefs is not None and 0 <= self.index < len(prefs.model_files):
            prefs.model_files.remove(self.index)


_install_state = {"running": False, "line": "", "done": 0, "total": 0, "rc": None}
_PROGRESS = re.compile(r"Progress (\d+) of (\d+)")


def parse_progress(line):
    """(done, total) from pip's `--progress-bar raw` output, or None."""
    m = _PROGRESS.search(line)
    return (int(m.group(1)), int(m.group(2))) if m else None


class SDFM_OT_install_torch(SdfmOperator, bpy.types.Operator):
    """Install the pinned PyTorch into Blender's Python with pip (a background process; several
    GB to download)"""
    bl_idname = "sdfm.install_torch"
    bl_label = "Install PyTorch"
    bl_options = {'REGISTER'}

    command = None  # replaced in tests by a harmless command

    def build_command(self, context):
        if SDFM_OT_install_torch.command is not None:
            return list(SDFM_OT_install_torch.command)
        return native.install_command(sys.executable, torch_target_dir(preferences(context)))

    def run(self, context):  # background mode: synchronous
        cmd = self.build_command(context)
        rc = subprocess.call(cmd)
        if rc != 0:
            raise RuntimeError(f"pip failed with exit status {rc}: {' '.join(cmd)}")
        return self._installed(context)

    def _installed(self, context):
        ensure_on_path(torch_target_dir(preferences(context)))
        native.reset()
        return f"PyTorch installed ({native.TORCH_SPEC})"

    def invoke(self, context, event):
        if base.in_background():
            return self.execute(context)
        if _install_state["running"]:
            return self._fail("an install is already running")
        cmd = self.build_command(context)
        self._lines = queue.Queue()
        self._proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
        threading.Thread(target=self._read, daemon=True).start()
        _install_state.update(running=True, line=" ".join(cmd), done=0, total=0, rc=None)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _read(self):
        for line in self._proc.stdout:
            self._lines.put(line.rstrip())
        self._lines.put(None)

    @guarded_modal
    def modal(self, context, event):
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        finished = False
        while not self._lines.empty():
            line = self._lines.get()
            if line is None:
                finished = True
                break
            got = parse_progress(line)
            if got:
                _install_state.update(done=got[0], total=got[1])
            elif line:
                _install_state["line"] = line
        wm = context.window_manager
        if _install_state["total"]:
            wm.progress_update(100.0 * _install_state["done"] / _install_state["total"])
        context.workspace.status_text_set(f"Installing {native.TORCH_SPEC}: {_install_state['line'][:100]}")
        if not finished:
            return {'RUNNING_MODAL'}
        rc = self._proc.wait()
        self.cleanup(context)
        _install_state["rc"] = rc
        if rc != 0:
            return self._fail(f"pip failed with exit status {rc}; last output: {_install_state['line']}")
        self.report({'INFO'}, self._installed(context))
        return {'FINISHED'}


    def cleanup(self, context):
        _install_state["running"] = False
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)


CLASSES = (SDFM_PG_model_file, SDFM_AddonPreferences, SDFM_OT_add_model_file, SDFM_OT_remove_model_file,
           SDFM_OT_install_torch)
