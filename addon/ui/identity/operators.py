"""Random Identity, Reset to Mean, Encode from Selected Mesh, and the stored identities."""

import bpy

from ...core import face, identity, view
from ..base import SdfmOperator


def _set_identity(obj, code):
    props = obj.sdfm
    props.mix_identities = False
    identity.set_code(props, code)
    face.update(obj)


class SDFM_OT_random_identity(SdfmOperator, bpy.types.Operator):
    """A new identity from the face's seed: a blend of a few of the model's training faces"""
    bl_idname = "sdfm.random_identity"
    bl_label = "Random Identity"
    needs_face = True
    next_seed: bpy.props.BoolProperty(name="Next Seed", default=False,
                                      description="Advance the seed by one first")

    def run(self, context):
        obj = context.active_object
        if self.next_seed:
            obj.sdfm.seed += 1
        model = view.model_of(obj)
        _set_identity(obj, identity.random_code(model, obj.sdfm.seed))
        return f"identity sampled with seed {obj.sdfm.seed}"


class SDFM_OT_pick_identity(SdfmOperator, bpy.types.Operator):
    """Show this sampled identity (its picture is its neutral face)"""
    bl_idname = "sdfm.pick_identity"
    bl_label = "Pick Identity"
    needs_face = True
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)

    def run(self, context):
        obj = context.active_object
        obj.sdfm.seed = self.seed
        _set_identity(obj, identity.random_code(view.model_of(obj), self.seed))
        return f"identity of seed {self.seed}"


class SDFM_OT_mean_identity(SdfmOperator, bpy.types.Operator):
    """Set the identity to the model's mean"""
    bl_idname = "sdfm.mean_identity"
    bl_label = "Reset to Mean"
    needs_face = True

    def run(self, context):
        obj = context.active_object
        _set_identity(obj, identity.mean_code(view.model_of(obj)))


class SDFM_OT_encode_identity(SdfmOperator, bpy.types.Operator):
    """Encode the identity of the other selected mesh (in correspondence with the model, placed
    over the face) into the active face"""
    bl_idname = "sdfm.encode_identity"
    bl_label = "Encode from Selected Mesh"
    needs_face = True

    def run(self, context):
        obj = context.active_object
        sources = [o for o in context.selected_objects if o is not obj and o.type == 'MESH']
        if len(sources) != 1:
            raise ValueError("select exactly one mesh to encode, and the face last (active)")
        model = view.model_of(obj)
        _set_identity(obj, identity.encode(model, sources[0], obj))
        return f"identity encoded from {sources[0].name}"


class SDFM_OT_store_identity(SdfmOperator, bpy.types.Operator):
    """Store the face's current identity under a name"""
    bl_idname = "sdfm.store_identity"
    bl_label = "Store Identity"
    needs_face = True
    name: bpy.props.StringProperty(name="Name", default="Identity")

    def run(self, context):
        props = context.active_object.sdfm
        code = identity.current(props)
        item = props.identities.add()
        item.name = self.name
        item.seed = props.seed
        identity.set_code(item, code)
        props.active_identity = len(props.identities) - 1
        return f"stored identity '{item.name}'"


class SDFM_OT_apply_identity(SdfmOperator, bpy.types.Operator):
    """Show the active stored identity"""
    bl_idname = "sdfm.apply_identity"
    bl_label = "Apply Stored Identity"
    needs_face = True

    def run(self, context):
        obj = context.active_object
        props = obj.sdfm
        if not 0 <= props.active_identity < len(props.identities):
            raise ValueError("no stored identity selected")
        code = identity.get_code(props.identities[props.active_identity])
        _set_identity(obj, code)


class SDFM_OT_remove_identity(SdfmOperator, bpy.types.Operator):
    """Remove the active stored identity"""
    bl_idname = "sdfm.remove_identity"
    bl_label = "Remove Stored Identity"
    needs_face = True

    def run(self, context):
        props = context.active_object.sdfm
        if not 0 <= props.active_identity < len(props.identities):
            raise ValueError("no stored identity selected")
        props.identities.remove(props.active_identity)
        props.active_identity = max(0, props.active_identity - 1)
        face.update(context.active_object)


CLASSES = (SDFM_OT_random_identity, SDFM_OT_pick_identity, SDFM_OT_mean_identity, SDFM_OT_encode_identity,
           SDFM_OT_store_identity, SDFM_OT_apply_identity, SDFM_OT_remove_identity)
