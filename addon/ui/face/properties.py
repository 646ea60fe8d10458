"""`Object.sdfm`: everything a face keeps in the .blend (model path, sliders, identity, stored
identities, mixing, texture settings)."""

import bpy

from ..callbacks import face_changed
from ..expression.properties import SDFM_PG_weight
from ..identity.properties import SDFM_PG_identity


class SDFM_PG_face(bpy.types.PropertyGroup):
    is_face: bpy.props.BoolProperty(name="Is sdfm Face", default=False)
    model_path: bpy.props.StringProperty(name="Model", subtype='FILE_PATH',
                                         description="The face model file this face decodes with")
    unit: bpy.props.StringProperty(name="Unit", description="Unit of the model's vertex data")
    # Overridable: a face linked from a library and overridden keeps its sliders animatable.
    weights: bpy.props.CollectionProperty(type=SDFM_PG_weight, override={'LIBRARY_OVERRIDABLE', 'NO_PROPERTY_NAME'})
    active_weight: bpy.props.IntProperty(name="Active Expression", default=0)
    expression_seed: bpy.props.IntProperty(name="Expression Seed", default=0, min=0)

    seed: bpy.props.IntProperty(name="Identity Seed", default=0, min=0,
                                description="Seed of Random Identity (shown and editable)")
    picker_start: bpy.props.IntProperty(name="First Seed Shown", default=0, min=0,
                                        description="Seed of the identity picker's first picture")
    identities: bpy.props.CollectionProperty(type=SDFM_PG_identity)
    active_identity: bpy.props.IntProperty(name="Active Identity", default=0)
    mix_identities: bpy.props.BoolProperty(name="Mix Identities", default=False, update=face_changed,
                                           description="Show the interpolation of two stored identities")
    mix_a: bpy.props.StringProperty(name="From", update=face_changed)
    mix_b: bpy.props.StringProperty(name="To", update=face_changed)
    mix_factor: bpy.props.FloatProperty(name="Factor", default=0.0, min=0.0, max=1.0,
                                        options={'ANIMATABLE'}, override={'LIBRARY_OVERRIDABLE'},
                                        update=face_changed)

    texture_size: bpy.props.IntProperty(name="Texture Size", default=256, min=16, max=1024,
                                        description="Resolution of the live low-resolution albedo")
    pack_texture: bpy.props.BoolProperty(name="Pack Texture", default=False,
                                         description="Pack the albedo image into the .blend when saving")
    sr_path: bpy.props.StringProperty(name="Super-resolution", subtype='FILE_PATH',
                                      description="Super-resolution network file (1024² albedo on demand and before rendering)")


CLASSES = (SDFM_PG_face,)
