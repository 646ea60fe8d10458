"""Identity: random (seeded), mean, encode, stored identities and mixing."""

import bpy

from ..base import FaceSubPanel


class SDFM_UL_identities(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        layout.prop(item, "name", text="", emboss=False, icon='USER')
        if item.seed >= 0:
            layout.label(text=f"seed {item.seed}")


class SDFM_PT_identity(FaceSubPanel, bpy.types.Panel):
    bl_label = "Identity"

    def draw(self, context):
        props = context.active_object.sdfm
        layout = self.layout
        row = layout.row(align=True)
        row.operator("sdfm.random_identity", icon='RNDCURVE')
        row.prop(props, "seed", text="Seed")
        row.operator("sdfm.random_identity", text="", icon='FORWARD').next_seed = True
        row = layout.row(align=True)
        row.operator("sdfm.mean_identity", icon='LOOP_BACK')
        row.operator("sdfm.encode_identity", icon='IMPORT')
        layout.label(text="Stored identities")
        row = layout.row()
        row.template_list("SDFM_UL_identities", "", props, "identities", props, "active_identity", rows=3)
        col = row.column(align=True)
        col.operator("sdfm.store_identity", text="", icon='ADD')
        col.operator("sdfm.remove_identity", text="", icon='REMOVE')
        col.operator("sdfm.apply_identity", text="", icon='CHECKMARK')
        box = layout.box()
        box.prop(props, "mix_identities")
        col = box.column()
        col.enabled = props.mix_identities
        col.prop_search(props, "mix_a", props, "identities")
        col.prop_search(props, "mix_b", props, "identities")
        col.prop(props, "mix_factor", slider=True)


CLASSES = (SDFM_UL_identities, SDFM_PT_identity)
