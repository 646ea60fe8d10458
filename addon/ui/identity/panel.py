"""Identity: random (seeded), mean, encode, stored identities and mixing."""

import bpy

from ...core import identity_gallery, registry, view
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
        _draw_picker(layout, context.active_object)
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


def _draw_picker(layout, obj):
    """A grid of sampled identities, a picture each; clicking one shows it on the face."""
    props = obj.sdfm
    box = layout.box()
    row = box.row(align=True)
    row.label(text="Pick an identity")
    row.prop(props, "picker_start", text="From Seed")
    try:
        model = view.model_of(obj)
        seeds = identity_gallery.page_seeds(props.picker_start)
        icons = identity_gallery.icons(registry.key(props.model_path), model, seeds)
    except Exception as exc:  # no model or a failed decode: the panel still draws
        box.label(text=f"no pictures: {exc}", icon='ERROR')
        return
    grid = box.grid_flow(columns=4, even_columns=True, even_rows=True, align=True)
    for seed, icon in zip(seeds, icons):
        col = grid.column(align=True)
        col.template_icon(icon_value=icon, scale=4.0)
        op = col.operator("sdfm.pick_identity", text=f"{seed}", depress=seed == props.seed)
        op.seed = seed


CLASSES = (SDFM_UL_identities, SDFM_PT_identity)
