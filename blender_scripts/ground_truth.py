"""Per-image ground truth for face trackers (docs/synthetic-data.md): an integer class-id mask,
2D/3D landmarks (iBUG-68 plus the pupils) with visibility, 6-DoF head pose and gaze.

Classes are labels of the model's triangles, decided once per model from the landmark contours in
UV space (model-agnostic: any model carrying the 68 iBUG landmark vertices and UVs):
inside the eye contour (36–41, 42–47) = that eye; inside the inner lip contour (60–67) = mouth
interior; between the inner and outer (48–59) contours = upper or lower lip (by the side of the
mouth-corner line 48–54 the nose is on); within a band around a brow polyline (17–21, 22–26) =
that brow; inside the nose outline 27–31…35 or within a band of its bridge (27–30) and base
(31–35) = nose; on the chin side of the jaw line 0–16, below its ends = neck;
everything else skin; a model that records the head's parts (ICT's) labels its eye and mouth
parts by part instead (part_class). Mouths and eyes cut open in the mesh (the built-in template's) get a flat
"cap" across the contour, drawn in the mask only, so an open mouth reads as mouth interior and not
as background (the caps lie a little behind the contour, so the face's own triangles win where
it has them). Where fewer than half of a landmark's triangles got its class (the lids of eyes cut
open there, landmarks off the contours they name, as on test grids), they all get it, so every
landmark lies in its class's region and the rendered check tests the projection and the mask.

The mask is a second Cycles render of the same scene: one sample through a 0.01-px box filter
(the pixel centre, never a blend of two triangles), an emission override whose value is the
triangle's class id, no bounces, a black world; written to float EXR, rounded, and stored as an
8-bit grey PNG by write_gray_png (exact integer ids, no colour management in the way).
"""

import contextlib
import math
import os
import struct
import zlib

import numpy as np

CLASSES = ("background", "skin", "nose", "right_eye", "left_eye", "right_brow", "left_brow",
           "upper_lip", "lower_lip", "mouth_interior", "neck")
CLASS_ID = {name: k for k, name in enumerate(CLASSES)}
CLASS_ATTRIBUTE = "sdfm_class"  # FLOAT on faces: the class id (Cycles reads float face attributes)
LANDMARK_NAMES = [f"ibug{k}" for k in range(68)] + ["right_pupil", "left_pupil"]

# The class of each iBUG-68 landmark, then of the two pupils (the eye contours' centroids).
LANDMARK_CLASSES = (["skin"] * 17 + ["right_brow"] * 5 + ["left_brow"] * 5 + ["nose"] * 9
                    + ["right_eye"] * 6 + ["left_eye"] * 6
                    + ["upper_lip"] * 7 + ["lower_lip"] * 5  # 48–54 corner to corner over the top, 55–59 back
                    + ["upper_lip"] * 5 + ["lower_lip"] * 3  # inner: 60–64, then 65–67
                    + ["right_eye", "left_eye"])
CONTOURS = {"right_eye": list(range(36, 42)), "left_eye": list(range(42, 48)),
            "outer_lips": list(range(48, 60)), "inner_lips": list(range(60, 68)),
            "nose": [27, 31, 32, 33, 34, 35]}
BROW_BAND = 0.08  # half-width of a brow, as a fraction of the outer eye corners' UV distance
NOSE_BAND = 0.08  # half-width of the nose bridge and base lines, the same way


# --- labels (once per model) ------------------------------------------------------------------

def _inside(points, polygon):
    """Even-odd point-in-polygon for (N, 2) points against an (M, 2) closed polygon."""
    x, y = points[:, 0:1], points[:, 1:2]
    ax, ay = polygon[:, 0], polygon[:, 1]
    bx, by = np.roll(ax, -1), np.roll(ay, -1)
    crosses = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = ax + (y - ay) * (bx - ax) / (by - ay)
    return (crosses & (x < at)).sum(1) % 2 == 1


def _polyline_distance(points, line):
    """(distance to the polyline, signed side of its nearest segment, nearest point interior)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.einsum("nsk,sk->ns", points[:, None] - a, ab) / np.maximum((ab * ab).sum(1), 1e-20)
    tc = np.clip(t, 0, 1)
    nearest = a + tc[..., None] * ab
    d = np.linalg.norm(points[:, None] - nearest, axis=2)
    k = d.argmin(1)
    rows = np.arange(len(points))
    rel = points - a[k]
    side = np.sign(ab[k, 0] * rel[:, 1] - ab[k, 1] * rel[:, 0])
    interior = ~(((k == 0) & (t[rows, k] <= 0)) | ((k == len(a) - 1) & (t[rows, k] >= 1)))
    return d[rows, k], side, interior


def triangle_classes(model):
    """Class id (F,) of each of the model's triangles (module doc); all skin without landmark
    vertices or UVs; then the classes of the head's parts where the model records them
    (part_class)."""
    labels = _contour_classes(model)
    from addon.core import materials

    if materials.has_parts(model):
        for part in materials.model_parts(model):
            name = part_class(part["name"])
            if name is not None:
                labels[part["triangles"][0]:part["triangles"][1]] = CLASS_ID[name]
    return labels


def part_class(part_name):
    """The class of a head part's every triangle, or None where the landmark contours decide
    (the skin). ICT's eyeballs lie in the face's UV tile and its mouth parts in tiles of their
    own, so their UVs say nothing of their class: an eye's parts (eyeball, tear film, occlusion,
    lashes, socket; `_left` is the subject's left, as iBUG's left eye) are that eye, the teeth,
    gums, tongue and mouth socket the mouth interior."""
    from addon.core import materials

    kind = materials.kind_of(part_name)
    if kind in ("teeth", "gums", "mouth"):
        return "mouth_interior"
    side = next((s for s in ("left", "right") if part_name.endswith(f"_{s}")), None)
    if side is not None and (kind != materials.SKIN or part_name.startswith("eye_socket")):
        return f"{side}_eye"
    return None


def _contour_classes(model):
    """The classes the landmark contours give each triangle by its UV centroid (module doc)."""
    tris = np.asarray(model.triangles)
    labels = np.full(len(tris), CLASS_ID["skin"], np.int32)
    uvs, tri_uvs = np.asarray(model.uvs), np.asarray(model.triangle_uvs)
    lv = model.landmark_vertices
    if lv is None or model.landmark_layout != "ibug68" or uvs.size == 0 or tri_uvs.shape != tris.shape:
        return labels
    centroid = uvs[tri_uvs].mean(1)
    # A landmark's UV: that of the first triangle corner at its vertex.
    corner = np.full(int(tris.max()) + 1, -1, np.int64)
    flat = tris.ravel()
    corner[flat[::-1]] = np.arange(len(flat))[::-1]
    lm_uv = uvs[tri_uvs.ravel()[corner[lv]]]

    def set_class(mask, name):
        labels[mask] = CLASS_ID[name]

    eye_span = max(float(np.linalg.norm(lm_uv[36] - lm_uv[45])), 1e-9)
    _, side, interior = _polyline_distance(centroid, lm_uv[:17])
    _, nose_side, _ = _polyline_distance(lm_uv[30:31], lm_uv[:17])
    up = (lm_uv[27] - lm_uv[8]) / max(float(np.linalg.norm(lm_uv[27] - lm_uv[8])), 1e-9)
    height = (centroid - lm_uv[8]) @ up
    below_ears = height < min((lm_uv[[0, 16]] - lm_uv[8]) @ up)
    set_class((side == -nose_side[0]) & interior & below_ears, "neck")
    nose = _inside(centroid, lm_uv[CONTOURS["nose"]])
    for line in (lm_uv[27:31], lm_uv[31:36]):  # the bridge and the base have a width of their own
        nose |= _polyline_distance(centroid, line)[0] < NOSE_BAND * eye_span
    set_class(nose, "nose")
    for name, pts in (("right_brow", lm_uv[17:22]), ("left_brow", lm_uv[22:27])):
        set_class(_polyline_distance(centroid, pts)[0] < BROW_BAND * eye_span, name)
    lips = _inside(centroid, lm_uv[CONTOURS["outer_lips"]]) & ~_inside(centroid, lm_uv[CONTOURS["inner_lips"]])
    corners = lm_uv[[48, 54]]
    _, lip_side, _ = _polyline_distance(centroid, corners)
    _, nose_lip_side, _ = _polyline_distance(lm_uv[30:31], corners)
    set_class(lips & (lip_side == nose_lip_side[0]), "upper_lip")
    set_class(lips & (lip_side != nose_lip_side[0]), "lower_lip")
    set_class(_inside(centroid, lm_uv[CONTOURS["inner_lips"]]), "mouth_interior")
    for name in ("right_eye", "left_eye"):
        set_class(_inside(centroid, lm_uv[CONTOURS[name]]), name)
    for vertex, name in zip(lv, LANDMARK_CLASSES[:68]):
        around = np.nonzero((tris == vertex).any(1))[0]
        if (labels[around] == CLASS_ID[name]).mean() < 0.5:
            labels[around] = CLASS_ID[name]
    return labels


# --- scene objects ----------------------------------------------------------------------------

def label_face(face, labels):
    """Writes the class ids onto the face mesh's faces (the live decode keeps attributes)."""
    mesh = face.data
    attr = mesh.attributes.get(CLASS_ATTRIBUTE)
    if attr is None or attr.domain != 'FACE' or attr.data_type != 'FLOAT':
        if attr is not None:
            mesh.attributes.remove(attr)
        attr = mesh.attributes.new(CLASS_ATTRIBUTE, 'FLOAT', 'FACE')
    attr.data.foreach_set("value", labels.astype(np.float32))


def caps_object(scene):
    """The mask-only mesh that closes the eye and inner-lip contours (fans to their centroids),
    hidden from the beauty render; its vertices follow the face each image (update_caps)."""
    import bpy

    fans = [("right_eye", CONTOURS["right_eye"]), ("left_eye", CONTOURS["left_eye"]),
            ("mouth_interior", CONTOURS["inner_lips"])]
    verts, faces, classes = [], [], []
    for name, ring in fans:
        base = len(verts)
        verts.extend([(0.0, 0.0, 0.0)] * (len(ring) + 1))
        for k in range(len(ring)):
            faces.append((base + len(ring), base + k, base + (k + 1) % len(ring)))
            classes.append(CLASS_ID[name])
    mesh = bpy.data.meshes.new("sdfm mask caps")
    mesh.from_pydata(verts, [], faces)
    mesh.attributes.new(CLASS_ATTRIBUTE, 'FLOAT', 'FACE').data.foreach_set("value", np.asarray(classes, np.float32))
    obj = bpy.data.objects.new("sdfm mask caps", mesh)
    obj.hide_render = True
    scene.collection.objects.link(obj)
    obj["fans"] = [ring for _, ring in fans]
    return obj


def update_caps(caps, landmarks_world, camera_position, margin):
    """Moves the caps onto the landmark contours (world positions, (68, 3)), pushed `margin`
    (metres) away from the camera: they show through holes, never over the face's own triangles."""
    positions = []
    for ring in caps["fans"]:
        ring_points = landmarks_world[list(ring)]
        positions.extend(ring_points)
        positions.append(ring_points.mean(0))
    positions = np.asarray(positions, np.float64)
    away = positions - np.asarray(camera_position)
    positions += margin * away / np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-12)
    caps.data.vertices.foreach_set("co", positions.astype(np.float32).ravel())
    caps.data.update()


def mask_material():
    """Emission = the class id (a face attribute), for the mask render's material override."""
    import bpy

    from addon.core import blender_compat

    mat = bpy.data.materials.get("sdfm class id")
    if mat is not None:
        return mat
    mat = bpy.data.materials.new("sdfm class id")
    nodes = blender_compat.use_nodes(mat).nodes
    for node in list(nodes):
        nodes.remove(node)
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_type = 'GEOMETRY'
    attr.attribute_name = CLASS_ATTRIBUTE
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Strength"].default_value = 1.0
    out = nodes.new("ShaderNodeOutputMaterial")
    mat.node_tree.links.new(attr.outputs["Fac"], emission.inputs["Color"])
    mat.node_tree.links.new(emission.outputs["Emission"], out.inputs["Surface"])
    return mat


@contextlib.contextmanager
def mask_settings(scene, caps):
    """The scene switched to the mask render (module doc) while the block runs, restored after."""
    import bpy

    from addon.core import blender_compat

    saved_engine = scene.render.engine
    blender_compat.set_engine(scene, "CYCLES")
    c = scene.cycles
    saved = {k: getattr(c, k) for k in ("samples", "pixel_filter_type", "filter_width", "max_bounces",
                                        "use_denoising", "use_adaptive_sampling", "device")}
    layer = scene.view_layers[0]
    saved_override, saved_world = layer.material_override, scene.world
    lights = [o for o in scene.objects if o.type == 'LIGHT' and not o.hide_render]
    black = bpy.data.worlds.get("sdfm mask world") or bpy.data.worlds.new("sdfm mask world")
    background = blender_compat.use_nodes(black).nodes["Background"]
    background.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    background.inputs["Strength"].default_value = 0.0
    try:
        c.samples, c.pixel_filter_type, c.filter_width, c.max_bounces = 1, 'BOX', 0.01, 0
        c.use_denoising = c.use_adaptive_sampling = False
        c.device = "CPU"
        layer.material_override = mask_material()
        scene.world = black
        for o in lights:
            o.hide_render = True
        caps.hide_render = False
        yield
    finally:
        caps.hide_render = True
        for o in lights:
            o.hide_render = False
        scene.world = saved_world
        layer.material_override = saved_override
        for k, v in saved.items():
            setattr(c, k, v)
        scene.render.engine = saved_engine


def render_mask(scene, caps, path, save_render):
    """Renders the class-id mask and writes it to `path` as an 8-bit grey PNG; returns (H, W) ids."""
    import bpy

    exr = path.with_name(f".{path.stem}.mask.exr")
    settings = scene.render.image_settings
    saved = [(k, getattr(settings, k)) for k in ("file_format", "color_depth", "color_mode")]
    with mask_settings(scene, caps):
        bpy.ops.render.render()
        settings.file_format = "OPEN_EXR"
        settings.color_depth = "32"
        settings.color_mode = "RGB"
        try:
            save_render(scene, exr)
        finally:
            for k, v in saved:
                setattr(settings, k, v)
    try:
        ids = np.rint(load_rgba(exr)[..., 0]).astype(np.int64)
    finally:
        exr.unlink()
    if ids.min() < 0 or ids.max() >= len(CLASSES):
        raise RuntimeError(f"{path}: the mask render gave class ids outside 0..{len(CLASSES) - 1} "
                           f"({ids.min()}..{ids.max()})")
    write_gray_png(path, ids.astype(np.uint8))
    return ids


# --- files ------------------------------------------------------------------------------------

def load_rgba(path):
    """(H, W, 4) float32 pixels of an image file, top row first (Blender's loader; Blender stores
    the bottom row first)."""
    import bpy

    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        w, h = img.size
        px = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    return px.reshape(h, w, 4)[::-1]


def write_gray_png(path, pixels):
    """An 8-bit greyscale PNG of (H, W) uint8 `pixels` (top row first), atomically."""
    h, w = pixels.shape

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    raw = np.concatenate([np.zeros((h, 1), np.uint8), np.ascontiguousarray(pixels, np.uint8)], 1).tobytes()
    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def read_gray_png(path):
    """(H, W) uint8 of an 8-bit greyscale PNG as write_gray_png writes it (filter 0 rows);
    refuses others, naming the file."""
    data = path.read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG file")
    pos, idat, header = 8, b"", None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    if header is None or header[2:5] != (8, 0, 0) or header[6] != 0:
        raise ValueError(f"{path}: IHDR {header}: not an 8-bit greyscale, non-interlaced PNG")
    w, h = header[:2]
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, w + 1)
    if rows[:, 0].any():
        raise ValueError(f"{path}: filtered rows (filter types {sorted(set(rows[:, 0]))}): not a mask written by sdfm")
    return rows[:, 1:].copy()


# --- landmarks, visibility, pose and gaze -----------------------------------------------------

def landmarks_world(face_world_vertices, landmark_vertices):
    """(70, 3): the 68 landmark vertices, then the right and left pupils (eye-contour centroids)."""
    lm = face_world_vertices[np.asarray(landmark_vertices)]
    return np.concatenate([lm, lm[36:42].mean(0, keepdims=True), lm[42:48].mean(0, keepdims=True)])


def to_camera(camera, points_world):
    """Blender camera space (X right, Y up, looking down −Z; metres) of world points."""
    p = np.c_[points_world, np.ones(len(points_world))] @ np.asarray(camera["world_to_camera"]).T
    return p[:, :3]


def visibility(occluders, camera_position, points_world, tolerance):
    """Whether each point is seen from the camera: the first hit of the ray towards it on any of
    `occluders` (BVH trees, world space) is no nearer than the point minus `tolerance` (metres)."""
    from mathutils import Vector

    origin = Vector(camera_position)
    seen = []
    for p in points_world:
        direction = Vector(p) - origin
        distance = direction.length
        direction.normalize()
        hits = [tree.ray_cast(origin, direction, distance + tolerance) for tree in occluders]
        nearest = min((h[3] for h in hits if h[0] is not None), default=math.inf)
        seen.append(bool(nearest >= distance - tolerance))
    return seen


def bvh_of(obj, depsgraph):
    """A BVH tree of an object's evaluated mesh in world space."""
    from mathutils.bvhtree import BVHTree

    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        m = np.asarray(obj.matrix_world)
        co = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        world = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
        polys = [tuple(p.vertices) for p in mesh.polygons]
        return BVHTree.FromPolygons(world.tolist(), polys)
    finally:
        evaluated.to_mesh_clear()


def rotation_of(matrix4):
    """The rotation part of a similarity transform (scale divided out)."""
    m = np.asarray(matrix4, np.float64)[:3, :3]
    return m / np.cbrt(np.linalg.det(m))


def yaw_pitch_roll(rotation):
    """Degrees (yaw about the head's up axis, pitch about its right axis, roll about its forward
    axis) with R = Ry(yaw)·Rx(pitch)·Rz(roll); (0, 0, 0) faces the camera upright."""
    r = np.asarray(rotation)
    pitch = math.asin(max(-1.0, min(1.0, -r[1, 2])))
    yaw = math.atan2(r[0, 2], r[2, 2])
    roll = math.atan2(r[1, 0], r[1, 1])
    return [math.degrees(yaw), math.degrees(pitch), math.degrees(roll)]


def head_pose(camera, face_to_world):
    """6-DoF pose of the head's canonical frame (the model's space: x right, +y up, +z out of the
    face; its origin) in the camera: rotation (3×3), translation (metres), yaw/pitch/roll (degrees).
    `face_to_world` maps model space and unit to Blender's world (the face object's matrix)."""
    head_to_camera = np.asarray(camera["world_to_camera"]) @ np.asarray(face_to_world)
    r = rotation_of(head_to_camera)
    return {"rotation": r.tolist(), "translation": head_to_camera[:3, 3].tolist(),
            "yaw_pitch_roll_degrees": yaw_pitch_roll(r),
            "convention": "head frame: canonical (x right, +y up, +z out of the face, the model's origin) "
                          "→ Blender camera (X right, Y up, looking down -Z), metres; R = Ry(yaw)·Rx(pitch)·Rz(roll)"}


def gaze(camera, face_to_world, pupils_world):
    """Per eye: origin (the pupil) and unit direction in world and camera space. The model has no
    eye rotation, so each eye looks along the head's forward axis (+z canonical)."""
    forward_world = rotation_of(face_to_world) @ np.array([0.0, 0.0, 1.0])
    forward_camera = rotation_of(camera["world_to_camera"]) @ forward_world
    pupils_camera = to_camera(camera, pupils_world)
    return {side: {"origin_world": pupils_world[k].tolist(), "direction_world": forward_world.tolist(),
                   "origin_camera": pupils_camera[k].tolist(), "direction_camera": forward_camera.tolist()}
            for k, side in enumerate(("right_eye", "left_eye"))} | {"source": "head forward (the model has no eye rotation)"}
