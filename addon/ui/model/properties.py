"""`Scene.sdfm`: the model new faces use and the demo-face settings."""

import bpy


class SDFM_PG_scene(bpy.types.PropertyGroup):
    model_path: bpy.props.StringProperty(name="Model", subtype='FILE_PATH',
                                         description="Model used by Add Face")
    demo_subjects: bpy.props.IntProperty(name="Subjects", default=8, min=2, max=64)
    demo_vertices: bpy.props.IntProperty(name="Vertices", default=2000, min=500, max=20000)
    demo_seed: bpy.props.IntProperty(name="Seed", default=0, min=0)
    demo_epochs: bpy.props.IntProperty(name="Epochs", default=60, min=1, max=10000)


CLASSES = (SDFM_PG_scene,)
