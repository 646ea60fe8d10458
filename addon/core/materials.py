"""Physically based materials for a face's parts: the head a model records parts for (trained on
an `sdfm synth --head ict` dataset: ICT-FaceKit's 17 parts) gets one material per kind of part —
skin, eye, tear film, eye occlusion, teeth, gums and tongue, mouth socket, eyelashes — and each
polygon the material of its part. A model without parts has one skin part: one material, as
before. The same materials in Cycles and EEVEE, in the add-on and in blender_scripts/render_batch.py
(which builds its faces through core/face.py); docs/blender.md, "Materials", says what each is.

The skin is a Principled BSDF with random-walk subsurface scattering fed by the face's albedo
image (the `sdfm Albedo` node core/texture.py writes). The other parts do not read that image:
ICT lays its parts' UVs out in tiles of their own (teeth in u 3..4, lashes in 6..7) and its
eyeballs over the face's own tile (`sdfm synth --head ict` moves them to tiles 7–14), so the one
albedo image, tile 0, is the skin's. The eyeball's iris,
pupil and sclera are drawn from its UVs (ICT centres the iris at (0.5, 0.5)), under a clear
coat at the cornea's index of refraction, 1.376: the coat is the cornea's reflection, in both
engines (ICT's eyeball is an outer shell over an inner iris; a transmissive shell would show the
iris only with EEVEE's ray-traced refraction, and no better in Cycles at a few samples)."""

import bpy
import numpy as np

from . import blender_compat

CORNEA_IOR = 1.376  # the human cornea's refractive index (Gullstrand's schematic eye)
TEAR_IOR = 1.336
ENAMEL_IOR = 1.62
SKIN_IOR = 1.4

# Kinds in material-slot order (the skin first: a face without parts has only it).
KINDS = ("skin", "eye", "tear_film", "eye_occlusion", "teeth", "gums", "mouth", "eyelashes")
SKIN = "skin"
NODE_NAME = "sdfm Albedo"  # the skin's Image Texture node, which core/texture.py writes
IRIS_NODE = "sdfm Iris"  # an RGB node on the eye material: the iris colour, for the user to set

# ICT-FaceKit's part names (native/core/src/synth/head.rs ICT_PARTS) → kind. Any other name is
# skin: a part the add-on does not know still renders, as skin.
PART_KINDS = {
    "face": "skin", "head_and_neck": "skin", "eye_socket_left": "skin", "eye_socket_right": "skin",
    "mouth_socket": "mouth", "gums_and_tongue": "gums", "teeth": "teeth",
    "eyeball_left": "eye", "eyeball_right": "eye",
    "lacrimal_fluid_left": "tear_film", "lacrimal_fluid_right": "tear_film",
    "eye_blend_left": "eye_occlusion", "eye_blend_right": "eye_occlusion",
    "eye_occlusion_left": "eye_occlusion", "eye_occlusion_right": "eye_occlusion",
    "eyelashes_left": "eyelashes", "eyelashes_right": "eyelashes",
}


def has_parts(model):
    """Whether the model records parts (more than the one skin part every model has)."""
    parts = getattr(model, "parts", None) or []
    return len(parts) > 1 or any(kind_of(p["name"]) != SKIN for p in parts)


def kind_of(part_name):
    return PART_KINDS.get(part_name, SKIN)


def model_parts(model):
    """The model's parts (sdfm.model.FaceModel.parts: dicts with name and [start, end) triangle
    ranges), or one skin part over every triangle for an sdfm from before parts."""
    parts = getattr(model, "parts", None)
    if parts:
        return list(parts)
    n = len(model.triangles)
    return [{"name": SKIN, "triangles": [0, n]}]


def slot_layout(parts, triangle_count):
    """(kinds in slot order, material index per triangle) for `parts`: one slot per kind present,
    in KINDS order; triangles no part covers are skin. Raises ValueError naming a part whose
    triangle range does not fit the mesh."""
    kinds = [k for k in KINDS if k == SKIN or any(kind_of(p["name"]) == k for p in parts)]
    slot = {k: i for i, k in enumerate(kinds)}
    index = np.zeros(triangle_count, dtype=np.int32)
    for p in parts:
        start, end = (int(x) for x in p["triangles"])
        if not 0 <= start <= end <= triangle_count:
            raise ValueError(f"part '{p['name']}': triangles [{start}, {end}) are not a range of the mesh's {triangle_count}")
        index[start:end] = slot[kind_of(p["name"])]
    return kinds, index


def skin_triangles(model):
    """Boolean mask (T,) of the model's triangles whose material is the skin's."""
    return slot_layout(model_parts(model), len(model.triangles))[1] == 0


def assign(mesh, model):
    """Sets each polygon's material index (the mesh's polygons are the model's triangles, in
    order) from the model's parts; returns the kinds in slot order."""
    kinds, index = slot_layout(model_parts(model), len(mesh.polygons))
    mesh.polygons.foreach_set("material_index", index)
    mesh.update()
    return kinds


def build(obj, model, albedo_image):
    """Gives face `obj` a material per kind of its model's parts (slots in KINDS order, the skin
    first, fed by `albedo_image`) and each polygon its part's material."""
    kinds = assign(obj.data, model)
    for kind in kinds:
        mat = bpy.data.materials.new(f"{obj.name} {kind.replace('_', ' ')}")
        tree = blender_compat.use_nodes(mat)
        bsdf = next((n for n in tree.nodes if n.type == 'BSDF_PRINCIPLED'), None) or _principled(tree)
        BUILDERS[kind](mat, tree, bsdf, albedo_image)
        mat["sdfm_part_kind"] = kind
        obj.data.materials.append(mat)
    return kinds


def _principled(tree):
    bsdf = tree.nodes.new("ShaderNodeBsdfPrincipled")
    out = next((n for n in tree.nodes if n.type == 'OUTPUT_MATERIAL'), None) or tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return bsdf


def _set(bsdf, **values):
    """Principled inputs by name (spaces as underscores: Subsurface_Weight)."""
    for key, value in values.items():
        bsdf.inputs[key.replace("_", " ")].default_value = value


def albedo_node(tree, bsdf, image):
    """The `sdfm Albedo` Image Texture node (core/texture.py finds it by name and writes the
    face's albedo into its image) feeding the BSDF's base colour."""
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.name = tex.label = NODE_NAME
    tex.image = image
    tex.location = (bsdf.location.x - 350, bsdf.location.y)
    tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    return tex


def skin(mat, tree, bsdf, image):
    """Skin: the albedo under random-walk subsurface scattering with skin's mean free paths
    (red 3.7 mm, green 1.4 mm, blue 0.7 mm: Jensen et al. 2001's skin, in metres, the world's
    unit: a face's object scale turns its model unit into metres), a dielectric sheen of IOR 1.4."""
    albedo_node(tree, bsdf, image)
    bsdf.subsurface_method = blender_compat.skin_subsurface_method(bsdf)
    _set(bsdf, Subsurface_Weight=1.0, Subsurface_Radius=(1.0, 0.37, 0.19), Subsurface_Scale=0.0037,
         Roughness=0.5, IOR=SKIN_IOR, Specular_IOR_Level=0.5)


def eye(mat, tree, bsdf, image):
    """The eyeball: sclera, iris and pupil from the distance of its UV to ICT's iris centre
    (0.5, 0.5) — pupil inside 0.04, iris to 0.12 with a darker limbal ring, sclera beyond — and a
    clear coat at the cornea's IOR; the iris colour is the `sdfm Iris` RGB node's."""
    nodes, links = tree.nodes, tree.links
    uv, distance = _uv_distance(tree)
    ramp = nodes.new("ShaderNodeValToRGB")  # distance → (pupil, iris, limbus, sclera)
    stops = ramp.color_ramp.elements
    stops[0].position, stops[0].color = 0.036, (0.0, 0.0, 0.0, 1.0)     # pupil
    stops[1].position, stops[1].color = 0.2, (0.86, 0.83, 0.78, 1.0)    # sclera
    for position, grey in ((0.044, 1.0), (0.105, 0.75), (0.122, 0.25), (0.135, 0.86)):
        e = stops.new(position)
        e.color = (grey, grey, grey, 1.0)
    links.new(distance, ramp.inputs["Fac"])
    iris = nodes.new("ShaderNodeRGB")
    iris.name = iris.label = IRIS_NODE
    iris.outputs[0].default_value = (0.16, 0.09, 0.04, 1.0)
    # The iris mask (1 inside the limbus) picks the iris colour × the ramp's fibre shading.
    mask = nodes.new("ShaderNodeMapRange")
    mask.inputs["From Min"].default_value, mask.inputs["From Max"].default_value = 0.125, 0.115
    links.new(distance, mask.inputs["Value"])
    fibres = nodes.new("ShaderNodeTexNoise")
    fibres.inputs["Scale"].default_value = 60.0
    links.new(uv.outputs["UV"], fibres.inputs["Vector"])
    tinted = _mix(tree, 'MULTIPLY', iris.outputs[0], ramp.outputs["Color"], 1.0)
    grain = _mix(tree, 'MULTIPLY', tinted, fibres.outputs["Color"], 0.35)
    colour = _mix(tree, 'MIX', ramp.outputs["Color"], grain, mask.outputs["Result"])
    links.new(colour, bsdf.inputs["Base Color"])
    bsdf.subsurface_method = blender_compat.skin_subsurface_method(bsdf)
    _set(bsdf, Roughness=0.35, Subsurface_Weight=0.25, Subsurface_Radius=(1.0, 0.6, 0.4), Subsurface_Scale=0.001,
         Coat_Weight=1.0, Coat_IOR=CORNEA_IOR, Coat_Roughness=0.03)


def _uv_distance(tree):
    """(UV Map node, the distance of its UV within its UDIM tile from (0.5, 0.5) as a socket).
    Within its tile: `sdfm synth --head ict` moves the eyes' surfaces off ICT's tile 0 onto tiles
    of their own (synth/head_albedo.rs `TILES`), so only the fractional part is where they are."""
    uv = tree.nodes.new("ShaderNodeUVMap")
    in_tile = tree.nodes.new("ShaderNodeVectorMath")
    in_tile.operation = 'FRACTION'
    tree.links.new(uv.outputs["UV"], in_tile.inputs[0])
    distance = tree.nodes.new("ShaderNodeVectorMath")
    distance.operation = 'DISTANCE'
    distance.inputs[1].default_value = (0.5, 0.5, 0.0)
    tree.links.new(in_tile.outputs["Vector"], distance.inputs[0])
    return uv, distance.outputs["Value"]


def _mix(tree, blend, a, b, factor):
    """A Mix (colour) node's result: a blended with b by `factor` (a value or a socket)."""
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type, mix.blend_type = 'RGBA', blend
    if isinstance(factor, float):
        mix.inputs["Factor"].default_value = factor
    else:
        tree.links.new(factor, mix.inputs["Factor"])
    colour = [s for s in mix.inputs if s.type == 'RGBA']  # A and B have a socket per data type
    tree.links.new(a, colour[0])
    tree.links.new(b, colour[1])
    return next(s for s in mix.outputs if s.type == 'RGBA')


def tear_film(mat, tree, bsdf, image):
    """ICT's lacrimal fluid along the lid margins: a wet, clear film (tears' IOR), mostly seen
    through, so only its highlight shows."""
    _set(bsdf, Base_Color=(1.0, 1.0, 1.0, 1.0), Roughness=0.02, IOR=TEAR_IOR, Alpha=0.12)
    blender_compat.transparent_surface(mat)


def eye_occlusion(mat, tree, bsdf, image):
    """ICT's eye occlusion and eye blend shells over the eye: dark where they meet the lids (the
    edges of their UV square), clear in the middle — the soft shadow the lids cast on the eye."""
    nodes, links = tree.nodes, tree.links
    _, distance = _uv_distance(tree)
    fade = nodes.new("ShaderNodeMapRange")
    fade.inputs["From Min"].default_value, fade.inputs["From Max"].default_value = 0.3, 0.7
    fade.inputs["To Max"].default_value = 0.4
    links.new(distance, fade.inputs["Value"])
    links.new(fade.outputs["Result"], bsdf.inputs["Alpha"])
    _set(bsdf, Base_Color=(0.04, 0.025, 0.02, 1.0), Roughness=0.8, Specular_IOR_Level=0.0)
    blender_compat.transparent_surface(mat)
    mat.use_backface_culling = False


def teeth(mat, tree, bsdf, image):
    """Teeth: off-white enamel, slightly translucent (a short subsurface path), glossy and wet."""
    bsdf.subsurface_method = blender_compat.skin_subsurface_method(bsdf)
    _set(bsdf, Base_Color=(0.86, 0.82, 0.72, 1.0), Roughness=0.22, IOR=ENAMEL_IOR, Subsurface_Weight=0.35,
         Subsurface_Radius=(1.0, 0.85, 0.6), Subsurface_Scale=0.0012, Coat_Weight=0.4, Coat_Roughness=0.08)


def gums(mat, tree, bsdf, image):
    """Gums and tongue: pink, translucent tissue under a wet coat."""
    bsdf.subsurface_method = blender_compat.skin_subsurface_method(bsdf)
    _set(bsdf, Base_Color=(0.62, 0.24, 0.24, 1.0), Roughness=0.35, Subsurface_Weight=0.6,
         Subsurface_Radius=(1.0, 0.3, 0.2), Subsurface_Scale=0.002, Coat_Weight=0.6, Coat_Roughness=0.1)


def mouth(mat, tree, bsdf, image):
    """The mouth socket: dark, dull, reddish (little light reaches the inside of a mouth)."""
    _set(bsdf, Base_Color=(0.07, 0.025, 0.025, 1.0), Roughness=0.6, Specular_IOR_Level=0.2)


def eyelashes(mat, tree, bsdf, image):
    """Eyelashes: dark hair cut into strands by their UV (a strand every 1/90 across ICT's lash
    strips), the gaps transparent."""
    nodes, links = tree.nodes, tree.links
    strands = nodes.new("ShaderNodeTexWave")
    strands.wave_type, strands.bands_direction = 'BANDS', 'X'
    strands.inputs["Scale"].default_value = 90.0
    strands.inputs["Distortion"].default_value = 2.0
    cut = nodes.new("ShaderNodeMapRange")
    cut.inputs["From Min"].default_value, cut.inputs["From Max"].default_value = 0.45, 0.6
    links.new(strands.outputs["Fac"], cut.inputs["Value"])
    links.new(cut.outputs["Result"], bsdf.inputs["Alpha"])
    _set(bsdf, Base_Color=(0.018, 0.013, 0.01, 1.0), Roughness=0.45, Coat_Weight=0.0)
    blender_compat.transparent_surface(mat)
    mat.use_backface_culling = False


BUILDERS = {"skin": skin, "eye": eye, "tear_film": tear_film, "eye_occlusion": eye_occlusion,
            "teeth": teeth, "gums": gums, "mouth": mouth, "eyelashes": eyelashes}
assert set(BUILDERS) == set(KINDS)


def set_iris_colour(obj, rgb):
    """Sets the iris colour of face `obj`'s eye material; False where it has none."""
    for slot in obj.material_slots:
        mat = slot.material
        node = mat.node_tree.nodes.get(IRIS_NODE) if mat is not None and mat.node_tree is not None else None
        if node is not None:
            node.outputs[0].default_value = (*rgb[:3], 1.0)
            return True
    return False
