"""Helpers shared by the add-on tests (tests/test_addon_*.py)."""

import contextlib

import numpy as np


def mesh_co(obj):
    """The face's vertices as Blender evaluates them (the live offset, shape keys and modifiers)."""
    from addon.core import live
    return live.evaluated_vertices(obj)


def add_face(bpy, path):
    bpy.context.scene.sdfm.model_path = path
    assert bpy.ops.sdfm.add_face() == {'FINISHED'}
    return bpy.context.active_object


@contextlib.contextmanager
def one_torch_thread():
    """libtorch on one thread while training in a test (a busy 2-core machine). Through
    PyTorch's API where it is installed; the Python 3.13 venv (bpy 5.3) has no PyTorch package,
    only sdfm's libtorch, which test.sh starts with OMP_NUM_THREADS=1."""
    try:
        import torch
    except ImportError:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


# The live mesh decodes one frame from the heads' half-precision copies (addon/core/registry.py);
# bakes and exports decode float32 batches. What the two may differ by, in the test models' mm
# (at most 0.013 measured on the benchmark models, docs/benchmarks.md); a wrong frame is off by
# millimetres.
LIVE_VS_BATCH_MM = 0.02


def native_vertices(api, path, z, b, live=True):
    """What the native model decodes for (z, b), independently of the add-on. `live`: a single
    frame in half precision, as the add-on's live mesh decodes it (addon/core/registry.py); else
    float32, as its bakes and exports decode batches."""
    m = api.load(path, device="cpu")
    m.half_precision_one_frame = live
    return np.asarray(m.face(np.asarray(z, np.float32)).vertices(np.atleast_2d(np.asarray(b, np.float32))))


def weights(obj):
    return np.array([w.value for w in obj.sdfm.weights], dtype=np.float32)


def z_of(obj):
    return np.asarray(obj.sdfm["z_id"].to_list(), dtype=np.float32)


def call(op, **kwargs):
    """Runs operator `op`; headless Blender raises a RuntimeError for an ERROR report, which the
    UI shows as a message: return {'CANCELLED'} then, and the message via addon.ui.base."""
    try:
        return op(**kwargs)
    except RuntimeError as exc:
        from addon.ui import base
        from addon.core import state
        assert state.reports.operator_error is not None and state.reports.operator_error[1] in str(exc)
        return {'CANCELLED'}


class WindowManager:
    def __init__(self):
        self.progress = []

    def event_timer_add(self, step, window=None):
        return object()

    def event_timer_remove(self, timer):
        pass

    def progress_begin(self, lo, hi):
        self.progress.append(("begin", lo, hi))

    def progress_update(self, value):
        self.progress.append(("update", value))

    def progress_end(self):
        self.progress.append(("end",))

    def modal_handler_add(self, op):
        pass


class Workspace:
    def __init__(self):
        self.texts = []

    def status_text_set(self, text):
        self.texts.append(text)


def drive_modal(op_cls, monkeypatch, properties=None, steps=400, waiting=({'RUNNING_MODAL'},)):
    """Runs operator class `op_cls` through its UI path (invoke, then modal() on timer events)
    on a stand-in instance, since headless Blender has no window to run modal operators in,
    while modal() answers one of `waiting`. Returns (result, context stand-in, reports)."""
    import time
    import types

    import bpy

    from addon.ui import base
    from addon.core import state

    monkeypatch.setattr(base, "in_background", lambda: False)
    reports = []
    attrs = {}
    for klass in reversed(op_cls.__mro__):
        attrs.update({k: v for k, v in vars(klass).items() if callable(v) and not k.startswith("__")})
    op = type("Op", (), attrs)()
    op.report = lambda level, msg: reports.append((level, msg))
    op.bl_idname = op_cls.bl_idname
    for k, v in (properties or {}).items():
        setattr(op, k, v)
    ctx = types.SimpleNamespace(window_manager=WindowManager(), workspace=Workspace(), window=None,
                                preferences=bpy.context.preferences, scene=bpy.context.scene,
                                view_layer=bpy.context.view_layer, collection=bpy.context.collection,
                                active_object=bpy.context.active_object)
    result = op_cls.invoke(op, ctx, None)
    assert result == {'RUNNING_MODAL'}, reports
    timer = types.SimpleNamespace(type='TIMER')
    for _ in range(steps):
        result = op_cls.modal(op, ctx, timer)
        if result not in waiting:
            break
        time.sleep(0.02)
    return result, ctx, reports
