"""Panels and lists draw (headless Blender has no window, so a recording layout checks that
every property and operator they show exists, and that every keyword and icon they pass exists
in the running Blender's UILayout) and show the face's status message."""

import bpy
import pytest

from addon_helpers import add_face


def _check_call(function, kwargs):
    """The keywords (and icon names) a draw call passes exist in this Blender's UILayout."""
    params = bpy.types.UILayout.bl_rna.functions[function].parameters
    unknown = set(kwargs) - set(params.keys())
    assert not unknown, f"UILayout.{function}() in Blender {bpy.app.version_string} has no {sorted(unknown)}"
    if "icon" in kwargs:
        assert kwargs["icon"] in params["icon"].enum_items.keys(), \
            f"Blender {bpy.app.version_string} has no icon {kwargs['icon']!r}"


class Layout:
    def __init__(self, log):
        self.log = log
        self.enabled = True

    def _child(function):
        def child(self, **kwargs):
            _check_call(function, kwargs)
            return Layout(self.log)
        return child

    row, column, box, split, grid_flow = _child("row"), _child("column"), _child("box"), _child("split"), _child("grid_flow")

    def template_icon(self, **kwargs):
        _check_call("template_icon", kwargs)
        self.log.append(("icon", kwargs.get("icon_value")))

    def prop(self, data, name, **kwargs):
        _check_call("prop", kwargs)
        assert name in data.bl_rna.properties, f"{data} has no property {name}"
        self.log.append(("prop", name))

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        _check_call("prop_search", kwargs)
        assert name in data.bl_rna.properties and search_name in search_data.bl_rna.properties

    def operator(self, idname, **kwargs):
        _check_call("operator", kwargs)
        module, op = idname.split(".")
        assert hasattr(getattr(bpy.ops, module), op), idname
        self.log.append(("operator", idname))

        class Props:  # operator properties set by the panel must exist
            def __setattr__(self, key, value):
                props = getattr(getattr(bpy.ops, module), op).get_rna_type().properties
                assert key in props, f"{idname} has no property {key}"
        return Props()

    def label(self, text="", **kwargs):
        _check_call("label", kwargs)
        self.log.append(("label", text))

    def template_list(self, list_type, list_id, data, prop, active_data, active_prop, **kwargs):
        _check_call("template_list", kwargs)
        assert hasattr(bpy.types, list_type) and prop in data.bl_rna.properties
        assert active_prop in active_data.bl_rna.properties
        self.log.append(("list", list_type))

    def separator(self, **kwargs):
        _check_call("separator", kwargs)

    def panel(self, idname, **kwargs):
        """A collapsible sub-panel (layout.panel): drawn open, so its contents are checked too."""
        _check_call("panel", kwargs)
        self.log.append(("panel", idname))
        return Layout(self.log), Layout(self.log)


def _draw(panel_cls, context):
    log = []
    panel_cls.draw(type("P", (), {"layout": Layout(log)})(), context)
    return log


def test_panels_draw_with_face_and_status(addon, face_model_files):
    from addon.core import view
    from addon.ui.apps.panel import SDFM_PT_apps
    from addon.ui.bake.panel import SDFM_PT_bake
    from addon.ui.expression.panel import SDFM_PT_expression, SDFM_UL_weights
    from addon.ui.face.panel import SDFM_PT_face
    from addon.ui.identity.panel import SDFM_PT_identity, SDFM_UL_identities
    from addon.ui.texture.panel import SDFM_PT_texture

    obj = add_face(bpy, face_model_files["main"])
    ctx = bpy.context
    for cls in (SDFM_PT_face, SDFM_PT_identity, SDFM_PT_expression, SDFM_PT_texture, SDFM_PT_bake, SDFM_PT_apps):
        assert cls.is_registered and (not hasattr(cls, "poll") or cls.poll(ctx))
        assert _draw(cls, ctx)
    # The identity picker: a picture and a pick button per sampled identity.
    from addon.core import identity_gallery
    drawn = _draw(SDFM_PT_identity, ctx)
    assert sum(kind == "icon" for kind, _ in drawn) == identity_gallery.PICKS
    assert drawn.count(("operator", "sdfm.pick_identity")) == identity_gallery.PICKS
    log = []
    SDFM_UL_weights.draw_item(None, ctx, Layout(log), obj.sdfm, obj.sdfm.weights[0], 0, obj.sdfm, "active_weight", 0)
    assert ("prop", "value") in log
    assert bpy.ops.sdfm.store_identity(name="A") == {'FINISHED'}
    SDFM_UL_identities.draw_item(None, ctx, Layout(log), obj.sdfm, obj.sdfm.identities[0], 0, obj.sdfm, "active_identity", 0)
    assert ("prop", "name") in log
    view.set_status(obj, 'ERROR', "model file missing: /somewhere/face.sdfm; the mesh keeps its last shape")
    labels = " ".join(t for kind, t in _draw(SDFM_PT_face, ctx) if kind == "label")
    assert "model file missing" in labels and "last shape" in labels


def test_face_panel_offers_adopt_expressions_when_sliders_differ(addon, face_model_files):
    from addon.ui.face.panel import SDFM_PT_face

    obj = add_face(bpy, face_model_files["main"])
    assert ("operator", "sdfm.adopt_expressions") not in _draw(SDFM_PT_face, bpy.context)
    obj.sdfm.weights.add().name = "grin"
    assert ("operator", "sdfm.adopt_expressions") in _draw(SDFM_PT_face, bpy.context)


def test_preferences_draw(addon):
    from addon import preferences

    log = []  # the AddonPreferences instance exists only when enabled: draw on a stand-in
    holder = type("P", (), {"layout": Layout(log), "device": "auto", "threads": 0, "model_files": [],
                            "torch_target": "", "bl_rna": preferences.SDFM_AddonPreferences.bl_rna})()
    preferences.SDFM_AddonPreferences.draw(holder, bpy.context)
    assert any(kind == "label" for kind, _ in log)
