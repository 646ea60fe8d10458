"""How a decoded face reaches the evaluated mesh, so that Blender's own exporters, shape keys and
modifiers all see it (docs/live-mesh.md says why this mechanism was chosen).

The mesh keeps fixed rest positions (the face as it was built); each decode writes the offset of
the live vertices from them into a point attribute, and a Geometry Nodes modifier at the top of
the stack adds that offset. So the user's shape keys (evaluated before any modifier) stack on the
live result, modifiers after this one (armature, subdivision, corrective smooth) deform it, and
Blender's USD and Alembic exporters treat the face as animated (their writers call any object
with a modifier other than a lone Subdivision Surface animated, and write its evaluated mesh per
frame; a frame handler writing plain vertex positions is written once, as static)."""

import bpy
import numpy as np

MODIFIER = "sdfm Live"
NODE_GROUP = "sdfm Live Offset"
# A leading '.' makes the attribute internal: Blender's exporters skip it (USD would otherwise
# write it as a primvar on every frame) and the node group removes it after use.
OFFSET = ".sdfm_offset"


def node_group():
    """The shared node group: position += the OFFSET attribute, which is then removed."""
    ng = bpy.data.node_groups.get(NODE_GROUP)
    if ng is not None and ng.bl_idname == "GeometryNodeTree" and ng.library is None:
        return ng
    ng = bpy.data.node_groups.new(NODE_GROUP, "GeometryNodeTree")
    ng.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    ng.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    ng.is_modifier = True
    nodes, links = ng.nodes, ng.links
    group_in, group_out = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    offset = nodes.new("GeometryNodeInputNamedAttribute")
    offset.data_type = 'FLOAT_VECTOR'
    offset.inputs["Name"].default_value = OFFSET
    move = nodes.new("GeometryNodeSetPosition")
    drop = nodes.new("GeometryNodeRemoveAttribute")
    drop.inputs["Name"].default_value = OFFSET
    links.new(group_in.outputs[0], move.inputs["Geometry"])
    links.new(offset.outputs["Attribute"], move.inputs["Offset"])
    links.new(move.outputs["Geometry"], drop.inputs["Geometry"])
    links.new(drop.outputs["Geometry"], group_out.inputs[0])
    for i, node in enumerate((group_in, offset, move, drop, group_out)):
        node.location = (200 * i, 0)
    return ng


def editable(obj):
    """Whether the add-on can write the face's offsets (not linked without an override)."""
    return obj.library is None and obj.data.library is None and obj.data.override_library is None


def ensure(obj):
    """Gives face `obj` its offset attribute and modifier (first in the stack) if missing; a
    library-overridden face gets a local copy of its linked mesh, whose geometry Blender keeps
    read-only. Returns None, or why the face cannot be written (linked, not overridden)."""
    if obj.library is not None:
        return (f"linked from {obj.library.filepath}: it shows the shape its library saved; make a "
                "library override (Object > Library Override > Make) to animate it here")
    if obj.data.library is not None or obj.data.override_library is not None:
        obj.data = obj.data.copy()
    mesh = obj.data
    attr = mesh.attributes.get(OFFSET)
    if attr is None or attr.data_type != 'FLOAT_VECTOR' or attr.domain != 'POINT':
        if attr is not None:
            mesh.attributes.remove(attr)
        mesh.attributes.new(OFFSET, 'FLOAT_VECTOR', 'POINT')
    mod = obj.modifiers.get(MODIFIER)
    if mod is None or mod.type != 'NODES':
        if mod is not None:
            obj.modifiers.remove(mod)
        mod = obj.modifiers.new(MODIFIER, 'NODES')
        obj.modifiers.move(len(obj.modifiers) - 1, 0)
    if mod.node_group is None or mod.node_group.name != NODE_GROUP:
        mod.node_group = node_group()
    return None


def rest_positions(mesh):
    n = len(mesh.vertices)
    co = np.empty(n * 3, dtype=np.float32)
    position = mesh.attributes.get("position")
    if position is not None and position.data_type == 'FLOAT_VECTOR':
        position.data.foreach_get("vector", co)
    else:
        mesh.vertices.foreach_get("co", co)
    return co.reshape(n, 3)


def write(obj, vertices):
    """Shows `vertices` (V, 3, the face's local space) as the face's live shape."""
    write_offsets(obj, np.asarray(vertices, dtype=np.float32).reshape(-1, 3) - rest_positions(obj.data))


def write_offsets(obj, offsets):
    """Shows the face at `offsets` (V, 3, float32 C-contiguous, as the decoder returns them) from
    its rest positions (the slider path: FaceView.offsets decodes them from rest_positions)."""
    mesh = obj.data
    # One memcpy into the attribute (20k vertices: ~0.03 ms, against ~20 ms through per-item
    # RNA access such as MeshVertex.co).
    mesh.attributes[OFFSET].data.foreach_set("vector", offsets.ravel())
    mesh.update()


def decoded_vertices(obj):
    """What the add-on last decoded into face `obj` (rest positions plus offsets)."""
    mesh = obj.data
    offset = np.zeros(len(mesh.vertices) * 3, dtype=np.float32)
    if OFFSET in mesh.attributes:
        mesh.attributes[OFFSET].data.foreach_get("vector", offset)
    return rest_positions(mesh) + offset.reshape(-1, 3)


def evaluated_vertices(obj, depsgraph=None):
    """The face's vertices as Blender shows them (shape keys and modifiers applied)."""
    dg = depsgraph if depsgraph is not None else bpy.context.evaluated_depsgraph_get()
    mesh = obj.evaluated_get(dg).data
    return rest_positions(mesh)
