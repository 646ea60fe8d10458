"""Add-on preferences: model files, device, threads; whether the native module and its PyTorch
runtime are found, what is missing and how to install it: buttons that install the CPU runtime
(the default), GPU support, or PyTorch from wheel files on disk with pip in a background process
(progress in the status bar), into one folder per PyTorch version and Python ABI that every
Blender version shares."""

import os
import queue
import re
import subprocess
import sys
import threading

import bpy

from .core import blender_compat, native, registry, state
from .ui import base
from .ui.base import SdfmOperator, _wrap, guarded_modal

ADDON = __package__  # "sdfm" package id: bl_ext.<repo>.sdfm as an extension, "addon" in tests


class SDFM_PG_model_file(bpy.types.PropertyGroup):
    path: bpy.props.StringProperty(name="Model File", subtype='FILE_PATH')


def _device_changed(self, context):
    registry.set_device(self.device)  # models are reloaded on the new device when next used


def _threads_changed(self, context):
    apply_threads(self.threads)


def apply_threads(n):
    if n <= 0:
        return
    os.environ["OMP_NUM_THREADS"] = str(n)  # for a libtorch not loaded yet
    if native.available():  # libtorch's thread pool is process-wide; sdfm sets it without torch
        try:
            native.sdfm().set_threads(n)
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
        description="Where Install PyTorch puts it (added to sys.path); empty: a folder per PyTorch version "
                    "and Python ABI in Blender's user folder, shared by every Blender version")

    def draw(self, context):
        layout = self.layout
        found, message = native.runtime_state()
        box = layout.box()
        for i, line in enumerate(_wrap(message, 90)):
            box.label(text=line, icon=('CHECKMARK' if found == native.OK else 'ERROR') if i == 0 else 'BLANK1')
        online = blender_compat.online_access()
        if found != native.OK:
            box.label(text=f"Blender's Python: {sys.executable} ({native.python_abi()})")
            box.label(text=f"PyTorch folder: {torch_target_dir(self, create=False)}")
            if not online:
                for line in _wrap(offline_message(), 90):
                    box.label(text=line, icon='URL')
            row = box.row()
            row.enabled = online
            row.operator("sdfm.install_torch", icon='IMPORT',
                         text=f"Install PyTorch (CPU, {native.CPU_DOWNLOAD_MB} MB download)")
            row.prop(self, "torch_target", text="")
            box.operator("sdfm.install_torch_file", icon='FILE_FOLDER')
        elif not native.cuda_loaded()[0]:
            row = box.row()
            row.enabled = online
            row.operator("sdfm.install_torch", icon='IMPORT',
                         text=f"Add GPU Support ({native.GPU_DOWNLOAD_MB} MB download)").gpu = True
        if _install.running:
            box.label(text=f"installing: {_install.line[:80]}", icon='TIME')
        layout.prop(self, "device")
        layout.prop(self, "threads")
        layout.label(text="Model files")
        for i, item in enumerate(self.model_files):
            row = layout.row(align=True)
            row.prop(item, "path", text="")
            row.operator("sdfm.remove_model_file", text="", icon='X').index = i
        layout.operator("sdfm.add_model_file", icon='ADD')


def offline_message():
    return ("Blender is set to work offline, so Install PyTorch cannot download it "
            f"({native.CPU_DOWNLOAD_MB} MB from PyPI): allow it in Preferences > System > Network > "
            "Allow Online Access, or download the wheels elsewhere (README: offline install) and press "
            "'Install PyTorch from File'")


def preferences(context=None):
    addon = (context or bpy.context).preferences.addons.get(ADDON)
    return addon.preferences if addon is not None else None


def runtime_folder_name():
    """torch-2.15.0-cp311: one runtime per PyTorch version and Python ABI."""
    return f"torch-{native.TORCH_VERSION}-{native.python_abi()}"


def torch_target_dir(prefs=None, create=True):
    """Where Install PyTorch puts it: the preference, else <Blender's user folder>/sdfm/
    torch-<version>-<abi>, beside the per-version folders (~/.config/blender/5.0), so a Blender
    upgrade with the same Python reuses it."""
    if prefs is not None and prefs.torch_target:
        return bpy.path.abspath(prefs.torch_target)
    folder = os.path.join(blender_compat.user_root(), "sdfm", runtime_folder_name())
    if create:
        os.makedirs(folder, exist_ok=True)
    return folder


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


_install = state.install  # this module owns it
_PROGRESS = re.compile(r"Progress (\d+) of (\d+)")


def parse_progress(line):
    """(done, total) from pip's `--progress-bar raw` output, or None."""
    m = _PROGRESS.search(line)
    return (int(m.group(1)), int(m.group(2))) if m else None


class _PipInstall:
    """Runs a pip command line (build_command) in a background process with its progress in the
    status bar; synchronously in background mode. Then puts the PyTorch folder on sys.path."""

    def build_command(self, context):
        raise NotImplementedError

    def run(self, context):  # background mode: synchronous
        cmd = self.build_command(context)
        rc = subprocess.call(cmd)
        if rc != 0:
            raise RuntimeError(f"pip failed with exit status {rc}: {' '.join(cmd)}")
        return self._installed(context)

    def _installed(self, context):
        ensure_on_path(torch_target_dir(preferences(context)))
        native.reset()
        return f"PyTorch installed ({native.TORCH_SPEC}); restart Blender if sdfm had already loaded it"

    def invoke(self, context, event):
        if base.in_background():
            return self.execute(context)
        if _install.running:
            return self._fail("an install is already running")
        try:
            cmd = self.build_command(context)
        except Exception as exc:  # offline, a wrong wheel: said before anything starts
            return self._fail(str(exc))
        self._lines = queue.Queue()
        self._proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
        threading.Thread(target=self._read, daemon=True).start()
        _install.clear()
        _install.running, _install.line = True, " ".join(cmd)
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
                _install.done, _install.total = got
            elif line:
                _install.line = line
        wm = context.window_manager
        if _install.total:
            wm.progress_update(100.0 * _install.done / _install.total)
        context.workspace.status_text_set(f"Installing {native.TORCH_SPEC}: {_install.line[:100]}")
        if not finished:
            return {'RUNNING_MODAL'}
        rc = self._proc.wait()
        self.cleanup(context)
        _install.rc = rc
        if rc != 0:
            return self._fail(f"pip failed with exit status {rc}; last output: {_install.line}")
        self.report({'INFO'}, self._installed(context))
        return {'FINISHED'}


    def cleanup(self, context):
        _install.running = False
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)


class SDFM_OT_install_torch(_PipInstall, SdfmOperator, bpy.types.Operator):
    """Download and install PyTorch's CPU runtime (553 MB) into the add-on's PyTorch folder with
    pip, in a background process; with GPU Support, PyTorch's NVIDIA libraries (2,143 MB more)"""
    bl_idname = "sdfm.install_torch"
    bl_label = "Install PyTorch"
    bl_options = {'REGISTER'}
    gpu: bpy.props.BoolProperty(name="GPU Support", default=False,
                                description="Add PyTorch's NVIDIA libraries so sdfm runs on a CUDA GPU")

    command = None  # replaced in tests by a harmless command

    def build_command(self, context):
        if not blender_compat.online_access():
            raise RuntimeError(offline_message())
        if SDFM_OT_install_torch.command is not None:
            return list(SDFM_OT_install_torch.command)
        target = torch_target_dir(preferences(context))
        if self.gpu:
            return native.install_command(sys.executable, target, native.GPU_PACKAGES)
        return native.install_command(sys.executable, target, native.CPU_PACKAGES)


class SDFM_OT_install_torch_file(_PipInstall, SdfmOperator, bpy.types.Operator):
    """Install PyTorch from a torch wheel on disk (no network): the wheel files of
    nvidia-cuda-runtime and nvidia-cuda-cupti must sit in the same folder (README: offline install)"""
    bl_idname = "sdfm.install_torch_file"
    bl_label = "Install PyTorch from File"
    bl_options = {'REGISTER'}
    filepath: bpy.props.StringProperty(name="Wheel", subtype='FILE_PATH')
    filter_glob: bpy.props.StringProperty(default="*.whl", options={'HIDDEN'})

    def build_command(self, context):
        wheel = bpy.path.abspath(self.filepath)
        if not os.path.isfile(wheel):
            raise ValueError(f"wheel file {wheel or '(none)'} does not exist")
        native.check_torch_wheel(wheel)
        packages = (wheel,) + native.CPU_PACKAGES[1:]
        return native.install_command(sys.executable, torch_target_dir(preferences(context)), packages,
                                      wheel_dir=os.path.dirname(wheel))

    def invoke(self, context, event):
        if not self.filepath:
            context.window_manager.fileselect_add(self)
            return {'RUNNING_MODAL'}
        return _PipInstall.invoke(self, context, event)

    def execute(self, context):
        # The file browser calls execute: in the UI, run pip in the background as invoke does.
        if base.in_background():
            return SdfmOperator.execute(self, context)
        return _PipInstall.invoke(self, context, None)


CLASSES = (SDFM_PG_model_file, SDFM_AddonPreferences, SDFM_OT_add_model_file, SDFM_OT_remove_model_file,
           SDFM_OT_install_torch, SDFM_OT_install_torch_file)
