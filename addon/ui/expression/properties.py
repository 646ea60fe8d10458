"""One blendweight slider. The sliders live in a CollectionProperty on the object
(`obj.sdfm.weights[i].value`), so their F-curves are ordinary channels of the object's action
(data path `sdfm.weights[3].value`): keyframes, the Graph Editor, drivers and NLA strips treat
them exactly like `key_blocks["x"].value` of shape keys, they are saved in the .blend and
restored by undo. (ID custom properties would work too, but cannot carry soft/hard ranges per
slider through the UI as cleanly, nor be listed with a UIList filter.)"""

import bpy

from ..callbacks import face_changed


class SDFM_PG_weight(bpy.types.PropertyGroup):
    # `name` (the expression, from the model) comes from PropertyGroup.
    value: bpy.props.FloatProperty(
        name="Value", description="Blendweight of this expression",
        default=0.0, min=-1.0, max=2.0, soft_min=0.0, soft_max=1.0,
        options={'ANIMATABLE'}, override={'LIBRARY_OVERRIDABLE'}, update=face_changed)
    mute: bpy.props.BoolProperty(name="Mute", description="Decode as if this weight were 0 (like a muted shape key)",
                                 default=False, override={'LIBRARY_OVERRIDABLE'}, update=face_changed)


CLASSES = (SDFM_PG_weight,)
