"""Retarget (performance file, mesh sequence, another face), Edit Expression, Capture (landmark
file, Movie Clip tracks) and Adopt Expressions: thin operators over core.apps, with progress."""

import bpy
from bpy_extras.io_utils import ImportHelper

from ...core import apps, face, view
from ..base import Progress, SdfmOperator

OFFSET_HELP = ("Added to the source's frame numbers (performance and landmark files as written, "
               "mesh sequences from 0, clips in scene frames)")


def _offset():
    return bpy.props.IntProperty(name="Frame Offset", default=0, description=OFFSET_HELP)


def _landmark_model():
    return bpy.props.StringProperty(
        name="Landmark Network", subtype='FILE_PATH',
        description="Landmark → z_exp network (sdfm train-landmarks); empty: the model's companion file "
                    "(face.sdfm → face.landmarks.safetensors)")


def _keyed(obj, frames, what):
    return f"{what} keyed on {obj.name}: frames {int(min(frames))}–{int(max(frames))} ({len(frames)} frames)"


class SDFM_OT_retarget_performance(SdfmOperator, ImportHelper, bpy.types.Operator):
    """Key a performance file (CSV/JSON, one named column per expression) onto the face's
    sliders; the face keeps its identity"""
    bl_idname = "sdfm.retarget_performance"
    bl_label = "Retarget Performance File"
    needs_face = True
    filter_glob: bpy.props.StringProperty(default="*.csv;*.json", options={'HIDDEN'})
    frame_offset: _offset()

    def run(self, context):
        obj = context.active_object
        names, frames, weights, fps = apps.read_performance(bpy.path.abspath(self.filepath))
        with Progress(context, len(names)) as p:
            keyed, warnings = apps.key_performance(obj, names, frames, weights, self.frame_offset, p.step)
        scene_fps = context.scene.render.fps / context.scene.render.fps_base
        if fps and abs(fps - scene_fps) > 1e-3:
            warnings.append(f"the performance is at {fps:g} fps, the scene at {scene_fps:g} fps: keyed frame by frame")
        self.warn(warnings)
        apps.refresh(context, obj)
        return _keyed(obj, keyed, bpy.path.basename(self.filepath))


class SDFM_OT_import_arkit(SdfmOperator, ImportHelper, bpy.types.Operator):
    """Key an ARKit capture (a Live Link Face CSV, or any CSV with ARKit's 52 blendshape names)
    onto the face's sliders, resampled to the scene's frame rate from the scene's start frame"""
    bl_idname = "sdfm.import_arkit"
    bl_label = "Import ARKit Capture"
    needs_face = True
    filter_glob: bpy.props.StringProperty(default="*.csv", options={'HIDDEN'})
    map_path: bpy.props.StringProperty(
        name="Name Map", subtype='FILE_PATH',
        description="CSV of arkit_name,expression lines for a model whose expressions are not named "
                    "after ARKit's shapes (empty: by name)")
    timecode_fps: bpy.props.FloatProperty(name="Capture Rate", default=60.0, min=1.0,
                                          description="Frames per second of the capture's timecode (Live Link Face: 60)")
    frame_offset: _offset()

    def run(self, context):
        obj = context.active_object
        scene = context.scene
        fps = scene.render.fps / scene.render.fps_base
        names, frames, weights, warnings = apps.read_arkit(
            bpy.path.abspath(self.filepath), obj, fps, bpy.path.abspath(self.map_path) if self.map_path else None,
            self.timecode_fps)
        with Progress(context, len(names)) as p:
            keyed, more = apps.key_performance(obj, names, frames, weights, scene.frame_start + self.frame_offset, p.step)
        self.warn(warnings + more)
        apps.refresh(context, obj)
        return _keyed(obj, keyed, bpy.path.basename(self.filepath))


class SDFM_OT_retarget_mesh_sequence(SdfmOperator, ImportHelper, bpy.types.Operator):
    """Fit blendweights to a folder of OBJ/PLY meshes in correspondence with the model (a source
    actor's performance) and key them onto the face, which keeps its own identity"""
    bl_idname = "sdfm.retarget_mesh_sequence"
    bl_label = "Retarget Mesh Sequence"
    needs_face = True
    directory: bpy.props.StringProperty(subtype='DIR_PATH')
    filter_folder: bpy.props.BoolProperty(default=True, options={'HIDDEN'})
    filter_glob: bpy.props.StringProperty(default="*.obj;*.ply", options={'HIDDEN'})
    neutral_path: bpy.props.StringProperty(
        name="Source Neutral", subtype='FILE_PATH',
        description="The source actor's neutral mesh; empty: the sequence's first frame")
    actor_expressions_path: bpy.props.StringProperty(
        name="Actor's Expressions", subtype='DIR_PATH',
        description="A folder of the source actor's scanned expressions (<expression>.obj or .ply, "
                    "neutral.obj optional): the fit is onto them instead of the model's own shapes; empty: none")
    frame_offset: _offset()

    def run(self, context):
        obj = context.active_object
        model = apps.require_matching(obj)
        folder = bpy.path.abspath(self.directory or self.filepath)
        files = apps.mesh_sequence_files(folder)
        with Progress(context, len(files) + 1 + len(obj.sdfm.weights)) as p:
            meshes, warnings = [], []
            for k, path in enumerate(files):
                verts, problem = apps.read_sequence_frame(path, model.vertex_count, f"frame {k + self.frame_offset}")
                meshes.append(verts)
                warnings += [problem] if problem else []
                p.step()
            neutral = apps.read_mesh_vertices(bpy.path.abspath(self.neutral_path)) if self.neutral_path else None
            actor = bpy.path.abspath(self.actor_expressions_path) if self.actor_expressions_path else None
            weights, fit_warnings, residuals = apps.fit_sequence(obj, meshes, neutral, actor)
            p.step()
            names = [w.name for w in obj.sdfm.weights]
            frames, more = apps.key_performance(obj, names, range(len(files)), weights, self.frame_offset, p.step)
        self.warn(warnings + apps.renumber_fit_warnings(fit_warnings, self.frame_offset) + more)
        apps.refresh(context, obj)
        unit = view.face_unit(model, obj.sdfm)
        finite = residuals[residuals == residuals]
        rms = f"; fit RMS {float(finite.mean()):.3g} {unit}" if finite.size else ""
        return _keyed(obj, frames, f"{len(files)} meshes fitted") + rms


class SDFM_OT_retarget_from_face(SdfmOperator, bpy.types.Operator):
    """Copy another sdfm face's slider animation onto this face (matched by expression name);
    this face keeps its identity"""
    bl_idname = "sdfm.retarget_from_face"
    bl_label = "Retarget from Face"
    needs_face = True
    source: bpy.props.StringProperty(name="Source Face",
                                     description="The face whose animation is copied; empty: the other selected face")
    frame_offset: _offset()

    def invoke(self, context, event):
        others = [o for o in context.selected_objects if view.is_face(o) and o is not context.active_object]
        if not self.source and len(others) == 1:
            self.source = others[0].name
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        self.layout.prop_search(self, "source", context.scene, "objects")
        self.layout.prop(self, "frame_offset")

    def run(self, context):
        dst = context.active_object
        name = self.source
        if not name:
            others = [o for o in context.selected_objects if view.is_face(o) and o is not dst]
            if len(others) != 1:
                raise ValueError("name the source face, or select it and then this face (active)")
            name = others[0].name
        src = bpy.data.objects.get(name)
        if not view.is_face(src) or src is dst:
            raise ValueError(f"'{name}' is not another sdfm face")
        with Progress(context, 1) as p:
            copied, _, warnings = apps.copy_animation(src, dst, self.frame_offset)
            p.step()
        self.warn(warnings)
        apps.refresh(context, dst)
        return f"{len(copied)} sliders' animation copied from {src.name} to {dst.name}"


class SDFM_OT_edit_expression(SdfmOperator, bpy.types.Operator):
    """Add to or scale one expression's animation over a frame range with ease in/out, clamped
    to the sliders' hard range (-1..2); frames outside the range keep their values"""
    bl_idname = "sdfm.edit_expression"
    bl_label = "Edit Expression"
    needs_face = True
    expression: bpy.props.StringProperty(name="Expression", description="Slider to edit; empty: the active one")
    mode: bpy.props.EnumProperty(name="Mode", items=(
        ('ADD', "Add", "Add the amount"), ('SCALE', "Scale", "Multiply by the amount")), default='ADD')
    amount: bpy.props.FloatProperty(name="Amount", default=0.5, soft_min=-2.0, soft_max=2.0)
    frame_start: bpy.props.IntProperty(name="Start", default=1)
    frame_end: bpy.props.IntProperty(name="End", default=48)
    ease: bpy.props.FloatProperty(name="Ease", default=8.0, min=1.0, soft_max=48.0,
                                  description="Frames of the smooth ramp in and out")

    def invoke(self, context, event):
        props = context.active_object.sdfm
        if not self.expression and 0 <= props.active_weight < len(props.weights):
            self.expression = props.weights[props.active_weight].name
        if not self.properties.is_property_set("frame_start"):  # from the current frame on
            scene = context.scene
            self.frame_start = scene.frame_current
            self.frame_end = max(scene.frame_current + 1, min(scene.frame_end, scene.frame_current + 48))
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        layout = self.layout
        layout.prop_search(self, "expression", context.active_object.sdfm, "weights")
        layout.prop(self, "mode", expand=True)
        layout.prop(self, "amount")
        row = layout.row(align=True)
        row.prop(self, "frame_start")
        row.prop(self, "frame_end")
        layout.prop(self, "ease")

    def run(self, context):
        obj = context.active_object
        props = obj.sdfm
        name = self.expression or props.weights[props.active_weight].name
        kw = {"add": self.amount} if self.mode == 'ADD' else {"scale": self.amount}
        self.warn(apps.edit_range(obj, name, self.frame_start, self.frame_end, ease=self.ease, **kw))
        apps.refresh(context, obj)
        verb = f"+{self.amount:g}" if self.mode == 'ADD' else f"×{self.amount:g}"
        return f"'{name}' {verb} over frames {self.frame_start}–{self.frame_end}"


def _capture(op, context, frames, landmarks, warnings, source, reported=()):
    obj = context.active_object
    with Progress(context, 1 + len(obj.sdfm.weights)) as p:
        net = bpy.path.abspath(op.landmark_model) if op.landmark_model else ""
        weights, more = apps.capture(obj, frames, landmarks, net, reported)
        p.step()
        names = [w.name for w in obj.sdfm.weights]
        keyed, rest = apps.key_performance(obj, names, frames, weights, op.frame_offset, p.step)
    op.warn(warnings + more + rest)
    apps.refresh(context, obj)
    return _keyed(obj, keyed, f"capture of {source}")


class SDFM_OT_capture_landmark_file(SdfmOperator, ImportHelper, bpy.types.Operator):
    """Capture a performance from a 2D landmark file (CSV/JSON, 68 iBUG points per frame) onto
    the face's own identity, as keyframes on its sliders"""
    bl_idname = "sdfm.capture_landmark_file"
    bl_label = "Capture Landmark File"
    needs_face = True
    filter_glob: bpy.props.StringProperty(default="*.csv;*.json", options={'HIDDEN'})
    landmark_model: _landmark_model()
    frame_offset: _offset()

    def run(self, context):
        frames, landmarks = apps.read_landmarks(bpy.path.abspath(self.filepath))
        return _capture(self, context, frames, landmarks, [], bpy.path.basename(self.filepath))


def _default_clip(context):
    space = getattr(context, "space_data", None)
    clip = getattr(space, "clip", None) or context.scene.active_clip
    if clip is None and len(bpy.data.movieclips) == 1:
        clip = bpy.data.movieclips[0]
    return clip


class SDFM_OT_capture_clip(SdfmOperator, bpy.types.Operator):
    """Capture a performance from a Movie Clip's tracking markers (68 tracks, the iBUG points,
    named 0..67 or in that order) onto the face's own identity; lost or disabled markers are
    interpolated with a warning naming the frame"""
    bl_idname = "sdfm.capture_clip"
    bl_label = "Capture Movie Clip Tracks"
    needs_face = True
    clip: bpy.props.StringProperty(name="Clip", description="Movie clip; empty: the Clip Editor's, the scene's active clip, or the only one")
    landmark_model: _landmark_model()
    frame_offset: _offset()

    def invoke(self, context, event):
        clip = _default_clip(context)
        if not self.clip and clip is not None:
            self.clip = clip.name
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        self.layout.prop_search(self, "clip", bpy.data, "movieclips")
        self.layout.prop(self, "landmark_model")
        self.layout.prop(self, "frame_offset")

    def run(self, context):
        clip = bpy.data.movieclips.get(self.clip) if self.clip else _default_clip(context)
        if clip is None:
            raise ValueError(f"no movie clip '{self.clip}'" if self.clip else "no movie clip: open one in the Clip Editor or name it")
        frames, landmarks, warnings, reported = apps.clip_landmarks(clip)
        return _capture(self, context, frames, landmarks, warnings, f"clip '{clip.name}'", reported)


class SDFM_OT_adopt_expressions(SdfmOperator, bpy.types.Operator):
    """Map the face's sliders by name onto its model's expression list: matching names keep their
    animation, the others are dropped, new expressions get sliders"""
    bl_idname = "sdfm.adopt_expressions"
    bl_label = "Adopt Model Expressions"
    needs_face = True

    def run(self, context):
        obj = context.active_object
        dropped, added = face.adopt_expressions(obj, view.model_of(obj))
        self.warn([f"dropped sliders (and their animation): {', '.join(dropped)}"] if dropped else [])
        return f"sliders follow the model: {len(dropped)} dropped, {len(added)} added" + (
            f" ({', '.join(added)})" if added else "")


CLASSES = (SDFM_OT_retarget_performance, SDFM_OT_import_arkit, SDFM_OT_retarget_mesh_sequence, SDFM_OT_retarget_from_face,
           SDFM_OT_edit_expression, SDFM_OT_capture_landmark_file, SDFM_OT_capture_clip,
           SDFM_OT_adopt_expressions)
