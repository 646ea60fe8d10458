"""Where the Blender versions the add-on supports (4.2 LTS through 5.x) differ, in one place: each
function wraps one API that changed and names the version that changed it. The rest of the
add-on (and blender_scripts/) calls these instead of testing bpy.app.version itself."""

import atexit
import contextlib
import os

import bpy

VERSION = bpy.app.version


# --- animation: slotted actions (4.4+, the only kind from 5.0 on) ----------------------------

def _channelbag_for_slot():
    """bpy_extras' channel-bag lookup (4.4+), or None where actions hold F-curves directly."""
    from bpy_extras import anim_utils
    return getattr(anim_utils, "action_get_channelbag_for_slot", None)


def action_slot(owner):
    """The action slot an AnimData or NLA strip plays (4.4+); None before slots existed."""
    return getattr(owner, "action_slot", None)


def action_curves(action, slot):
    """The F-curve collection `slot` of `action` animates, or None if the slot has none yet:
    the slot's channel bag from 4.4 on (5.0 removed Action.fcurves), Action.fcurves before."""
    lookup = _channelbag_for_slot()
    if lookup is None:
        return action.fcurves
    bag = lookup(action, slot)
    return bag.fcurves if bag is not None else None


def new_action_curves(action, owner):
    """The F-curve collection of a new, empty `action` in which curves for ID `owner` go: a slot
    for `owner` and its channel bag from 4.4 on (as Blender's pose library makes pose assets),
    Action.fcurves before slots existed."""
    slots = getattr(action, "slots", None)
    if slots is None:
        return action.fcurves
    from bpy_extras import anim_utils
    return anim_utils.action_ensure_channelbag_for_slot(action, slots.new(owner.id_type, owner.name)).fcurves


def action_first_curves(action):
    """The F-curves of `action`'s first slot (4.4+; a pose asset has one), or Action.fcurves
    before slots existed; None if there are none."""
    slots = getattr(action, "slots", None)
    if slots is None:
        return action.fcurves
    return action_curves(action, slots[0]) if len(slots) else None


# --- assets -------------------------------------------------------------------------------------

def asset_local_id(context):
    """The ID of the asset the Asset Browser's context names if it lives in this file
    (context.asset, an AssetRepresentation, from 4.0 on), else None."""
    asset = getattr(context, "asset", None)
    return getattr(asset, "local_id", None) if asset is not None else None


# --- drag and drop -----------------------------------------------------------------------------

def file_handler_base():
    """bpy.types.FileHandler (4.1+: files dropped onto an editor run its import operator), or
    None on a Blender without it."""
    return getattr(bpy.types, "FileHandler", None)


# --- node trees -------------------------------------------------------------------------------

def use_nodes(idblock):
    """Gives a material or world its node tree: opt-in before 5.0, always there from 5.0 on
    (where setting use_nodes is deprecated)."""
    if VERSION < (5, 0, 0):
        idblock.use_nodes = True
    return idblock.node_tree


# --- rendering --------------------------------------------------------------------------------

# EEVEE's identifier was BLENDER_EEVEE until 4.1, BLENDER_EEVEE_NEXT from 4.2 on through 4.x and
# BLENDER_EEVEE again in 5.0; the engine enum is built at run time, so the names are tried.
ENGINES = {"CYCLES": ("CYCLES",), "WORKBENCH": ("BLENDER_WORKBENCH",),
           "EEVEE": ("BLENDER_EEVEE_NEXT", "BLENDER_EEVEE")}


def set_engine(scene, name):
    """Sets render engine CYCLES, WORKBENCH or EEVEE under this Blender's identifier; returns
    the identifier, or raises ValueError naming the ones tried."""
    refusals = []
    for candidate in ENGINES[name]:
        try:
            scene.render.engine = candidate
            return candidate
        except TypeError as exc:  # 'enum "…" not found in (…the engines there are…)'
            refusals.append(str(exc))
    raise ValueError(f"render engine {name}: Blender {bpy.app.version_string} has none of "
                     f"{', '.join(ENGINES[name])} ({refusals[-1]})")


@contextlib.contextmanager
def multilayer_exr(settings):
    """Image format settings switched to a 32-bit multilayer EXR (every render pass in one file;
    depth in metres needs more than half precision) while the block runs, restored after.
    Multilayer is a media type from 5.0 on, a file format before."""
    props = settings.bl_rna.properties
    # Restored in this order: the codec while still EXR, the media type before the file format
    # it resets, the colour depth last (its choices depend on the format).
    saved = [(k, getattr(settings, k)) for k in ("exr_codec", "media_type", "file_format", "color_depth") if k in props]
    if "media_type" in props:
        settings.media_type = "MULTI_LAYER_IMAGE"
    else:
        settings.file_format = "OPEN_EXR_MULTILAYER"
    settings.color_depth = "32"
    settings.exr_codec = "ZIP"
    try:
        yield settings
    finally:
        for key, value in saved:
            setattr(settings, key, value)


def physical_sky(node):
    """Sets a Sky Texture node to Blender's physically based sky: NISHITA before 5.0, from 5.0 on
    MULTIPLE_SCATTERING (Nishita's model, renamed, with multiple scattering). Returns the type."""
    types = [item.identifier for item in node.bl_rna.properties["sky_type"].enum_items]
    for candidate in ("MULTIPLE_SCATTERING", "NISHITA"):
        if candidate in types:
            node.sky_type = candidate
            return candidate
    raise ValueError(f"Sky Texture: Blender {bpy.app.version_string} has no physical sky type ({', '.join(types)})")


# --- materials --------------------------------------------------------------------------------

def transparent_surface(material):
    """Lets EEVEE show what is behind a material with alpha (Cycles needs nothing): EEVEE Next
    (4.2+) renders it DITHERED (order-independent, shadows and SSS still right) and casts a
    transparent shadow; the legacy EEVEE before it had blend_method HASHED and shadow_method."""
    props = material.bl_rna.properties
    if "surface_render_method" in props:
        material.surface_render_method = 'DITHERED'
    else:
        material.blend_method = 'HASHED'
    if "use_transparent_shadow" in props:
        material.use_transparent_shadow = True
    elif "shadow_method" in props:
        material.shadow_method = 'HASHED'


def skin_subsurface_method(bsdf):
    """The Principled BSDF's skin subsurface method: RANDOM_WALK_SKIN (4.0+, kept in 5.3 beside
    the new RANDOM_WALK_LEGACY), else RANDOM_WALK."""
    methods = [item.identifier for item in bsdf.bl_rna.properties["subsurface_method"].enum_items]
    return "RANDOM_WALK_SKIN" if "RANDOM_WALK_SKIN" in methods else "RANDOM_WALK"


# --- process exit when Blender is a Python module ---------------------------------------------

def running_as_module():
    """True for bpy imported into a plain Python (pip's bpy), False inside Blender's program
    (4.2 has no bpy.app.module; its module build is the one without a binary path)."""
    return bool(getattr(bpy.app, "module", bpy.app.binary_path == ""))


def unregister_at_exit(unregister):
    """Runs `unregister` when a Python process that imported bpy exits, unless it ran before.

    Blender disables the add-ons it enabled itself (addon_utils) on exit, but not ones a script
    registered by calling register() directly (the tests, blender_scripts/ run with plain
    Python). bpy 4.2 as a module then frees its space types after Python has finalized and
    crashes (SIGSEGV in bpy_class_free) whenever a Python class, handler, menu entry or timer is
    still registered; 5.0.1 does not. Python's atexit hooks run while Python still lives.
    Inside Blender's program, Blender disables its add-ons itself before Python ends: no hook."""
    if running_as_module():
        atexit.unregister(unregister)  # registered once, however often register() runs
        atexit.register(unregister)


def cancel_unregister_at_exit(unregister):
    """Undoes unregister_at_exit: the add-on was unregistered in time."""
    atexit.unregister(unregister)


# --- user folders and network ----------------------------------------------------------------

def user_root():
    """Blender's user folder above the per-version ones (~/.config/blender, holding 4.2/, 5.0/):
    where files every Blender version shares go. bpy.utils.resource_path('USER') is the
    running version's folder in every supported version."""
    return os.path.dirname(os.path.normpath(bpy.utils.resource_path('USER')))


def online_access():
    """Whether Blender may use the network (Preferences > System > Network, or --offline-mode);
    bpy.app.online_access exists from 4.2 on, so older builds count as online."""
    return bool(getattr(bpy.app, "online_access", True))
