"""What changes from image to image of a batch: head pose, camera (focal length, distance) and
lighting (a three-point rig or Blender's own sky), drawn per image from the documented RANGES with
a seed of its own, recorded in the sidecar's `scene` and applied from there (so an image is
rendered again from its sidecar alone). docs/synthetic-data.md lists the ranges."""

import math

import numpy as np

# (low, high), uniform; degrees, millimetres, fractions. `framing` is the head's bounding-box
# size over the image's width: the camera distance follows from it and the focal length.
RANGES = {
    "yaw": (-45.0, 45.0), "pitch": (-25.0, 25.0), "roll": (-15.0, 15.0),
    "lens_mm": (35.0, 135.0), "framing": (0.45, 0.8),
    "key_azimuth": (-90.0, 90.0), "key_elevation": (-10.0, 60.0), "key_energy": (0.5, 1.5),
    "fill_ratio": (0.1, 0.6), "rim_energy": (0.0, 1.0),
    "sun_elevation": (5.0, 70.0), "sun_rotation": (0.0, 360.0), "sky_strength": (0.3, 1.2),
}
SKY_SHARE = 0.3  # of images with lighting varied, this share is lit by the sky instead of the rig
DEFAULT = {"head_rotation_degrees": [0.0, 0.0, 0.0], "lens_mm": 85.0, "framing": 1 / 1.3,
           "lighting": {"kind": "rig", "key_azimuth": 34.0, "key_elevation": 22.0, "key_energy": 1.0,
                        "fill_ratio": 0.32, "rim_energy": 1.0}}
ASPECTS = ("pose", "camera", "light")


def sample(seed, index, view, vary):
    """The scene of image `index` (view `view`) of a batch whose variety seed is `seed`: DEFAULT
    with the aspects in `vary` (a subset of ASPECTS) drawn from RANGES."""
    rng = np.random.default_rng([int(seed), int(index), int(view)])
    u = {k: float(rng.uniform(*r)) for k, r in RANGES.items()}  # always drawn: a fixed stream per image
    sky = bool(rng.random() < SKY_SHARE)
    scene = {"head_rotation_degrees": list(DEFAULT["head_rotation_degrees"]), "lens_mm": DEFAULT["lens_mm"],
             "framing": DEFAULT["framing"], "lighting": dict(DEFAULT["lighting"])}
    if "pose" in vary:
        scene["head_rotation_degrees"] = [u["yaw"], u["pitch"], u["roll"]]
    if "camera" in vary:
        scene["lens_mm"], scene["framing"] = u["lens_mm"], u["framing"]
    if "light" in vary:
        if sky:
            scene["lighting"] = {"kind": "sky", "sun_elevation": u["sun_elevation"], "sun_rotation": u["sun_rotation"],
                                 "strength": u["sky_strength"]}
        else:
            scene["lighting"] = {"kind": "rig", **{k: u[k] for k in ("key_azimuth", "key_elevation", "key_energy",
                                                                       "fill_ratio", "rim_energy")}}
    return scene


def head_rotation(yaw, pitch, roll):
    """World rotation (3×3) turning the head by yaw (about world Z, up), pitch (about world X) and
    roll (about world −Y, towards the camera): R = Rz(yaw)·Rx(pitch)·R₋y(roll). The camera looks
    along +Y, so these are the camera-space angles the sidecar's head_pose reports."""
    y, p, r = math.radians(yaw), math.radians(pitch), -math.radians(roll)
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    ry = np.array([[math.cos(r), 0, math.sin(r)], [0, 1, 0], [-math.sin(r), 0, math.cos(r)]])
    return rz @ rx @ ry


def pose_face(face, base_matrix, center, rotation_degrees):
    """Sets the face's transform: its upright one (`base_matrix`) turned about `center`."""
    from mathutils import Matrix, Vector

    r = Matrix(head_rotation(*rotation_degrees).tolist()).to_4x4()
    c = Vector(center)
    face.matrix_world = Matrix.Translation(c) @ r @ Matrix.Translation(-c) @ base_matrix


def place_camera(cam, center, size, lens_mm, framing):
    """The camera in front of the head (−Y in Blender, +Z canonical) at the distance where the
    head's bounding-box size `size` spans `framing` of the image width at `lens_mm`."""
    from mathutils import Vector

    cam.data.lens = lens_mm
    half_fov = math.atan(cam.data.sensor_width / (2 * lens_mm))
    distance = size / (2 * framing * math.tan(half_fov))
    cam.location = Vector(center) + Vector((0.0, -distance, 0.0))
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    cam.data.clip_start, cam.data.clip_end = distance * 0.05, distance * 10
    return distance


def light(scene, center, size, lighting):
    """Replaces the batch's lights and world with `lighting`: the rig (key at azimuth/elevation,
    fill opposite at `fill_ratio` of its energy, rim behind) or the physical sky with its sun."""
    import bpy
    from mathutils import Vector

    from addon.core import blender_compat

    for obj in [o for o in scene.objects if o.get("sdfm_light")]:
        data = obj.data
        bpy.data.objects.remove(obj)
        bpy.data.lights.remove(data)
    world = scene.world
    nodes = blender_compat.use_nodes(world).nodes
    links = world.node_tree.links
    background = nodes["Background"]
    for link in list(background.inputs["Color"].links):
        links.remove(link)
    if lighting["kind"] == "sky":
        sky = nodes.get("sdfm Sky") or nodes.new("ShaderNodeTexSky")
        sky.name = "sdfm Sky"
        blender_compat.physical_sky(sky)
        sky.sun_elevation = math.radians(lighting["sun_elevation"])
        sky.sun_rotation = math.radians(lighting["sun_rotation"])
        links.new(sky.outputs["Color"], background.inputs["Color"])
        background.inputs["Strength"].default_value = lighting["strength"]
        return
    background.inputs["Color"].default_value = (0.05, 0.05, 0.06, 1.0)
    background.inputs["Strength"].default_value = 0.6
    az, el = math.radians(lighting["key_azimuth"]), math.radians(lighting["key_elevation"])
    key_dir = Vector((math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)))
    fill_dir = Vector((-key_dir.x, key_dir.y, 0.1)).normalized()
    rim_dir = Vector((0.0, 1.2, 0.8)).normalized()
    base = 25.0 * lighting["key_energy"]
    for name, direction, energy in (("Key", key_dir, base), ("Fill", fill_dir, base * lighting["fill_ratio"]),
                                    ("Rim", rim_dir, 15.0 * lighting["rim_energy"])):
        data = bpy.data.lights.new(name, "AREA")
        data.size = size
        data.energy = energy * size * size * 5  # W; ∝ size² keeps the irradiance as the rig scales
        obj = bpy.data.objects.new(name, data)
        obj["sdfm_light"] = True
        obj.location = Vector(center) + direction * size * 2.5 * 1.56  # the rig's old offsets' length
        obj.rotation_euler = (Vector(center) - obj.location).to_track_quat("-Z", "Y").to_euler()
        scene.collection.objects.link(obj)
