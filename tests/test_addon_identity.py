"""Identity and expression operators of the add-on."""

import numpy as np
import pytest

from addon_helpers import call, add_face, mesh_co, native_vertices, weights, z_of


def test_random_identity_is_seeded_and_mean_resets(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    m = face_model_files["api"].load(face_model_files["main"])
    obj.sdfm.seed = 7
    bpy.ops.sdfm.random_identity()
    np.testing.assert_allclose(z_of(obj), m.sample_identity(7), atol=1e-6)
    first = mesh_co(obj).copy()
    bpy.ops.sdfm.random_identity(next_seed=True)
    assert obj.sdfm.seed == 8
    assert not np.allclose(mesh_co(obj), first, atol=1e-3)
    bpy.ops.sdfm.mean_identity()
    np.testing.assert_allclose(z_of(obj), m.mean_identity(), atol=1e-6)
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                             m.mean_identity(), weights(obj))[0], atol=1e-5)


def test_encode_from_selected_mesh_and_vertex_count_mismatch(addon, face_model_files):
    import bpy

    from addon.ui import base
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    obj.sdfm.seed = 3
    bpy.ops.sdfm.random_identity()
    # A copy placed over the face, in correspondence: encoding it gives back its identity.
    src = obj.copy()
    src.data = obj.data.copy()
    src.sdfm.is_face = False
    bpy.context.collection.objects.link(src)
    bpy.ops.sdfm.mean_identity()
    src.select_set(True)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.sdfm.encode_identity() == {'FINISHED'}
    m = face_model_files["api"].load(face_model_files["main"])
    expected = m.encode_identity(mesh_co(src))
    np.testing.assert_allclose(z_of(obj), expected, atol=1e-5)

    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    src.select_set(False)
    cube.select_set(True)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    before = z_of(obj)
    assert call(bpy.ops.sdfm.encode_identity) == {'CANCELLED'}
    assert "8 vertices" in state.reports.operator_error[1] and str(m.vertex_count) in state.reports.operator_error[1]
    np.testing.assert_array_equal(z_of(obj), before)


def test_interpolate_stored_identities_with_animated_factor(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    props = obj.sdfm
    props.seed = 1
    bpy.ops.sdfm.random_identity()
    bpy.ops.sdfm.store_identity(name="A")
    props.seed = 2
    bpy.ops.sdfm.random_identity()
    bpy.ops.sdfm.store_identity(name="B")
    za, zb = (np.asarray(props.identities[n]["z_id"].to_list(), np.float32) for n in "AB")
    props.mix_a, props.mix_b = "A", "B"
    props.mix_identities = True
    props.mix_factor = 0.0
    props.keyframe_insert("mix_factor", frame=1)
    props.mix_factor = 1.0
    props.keyframe_insert("mix_factor", frame=5)
    bpy.context.scene.frame_set(3)
    f = props.mix_factor
    assert 0.2 < f < 0.8
    z = (1 - f) * za + f * zb
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                             z, weights(obj))[0], atol=1e-4)
    bpy.context.scene.frame_set(5)
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                             zb, weights(obj))[0], atol=1e-4)


def test_expression_presets(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    n = len(obj.sdfm.weights)
    bpy.ops.sdfm.one_hot(index=2)
    np.testing.assert_array_equal(weights(obj), np.eye(n, dtype=np.float32)[2])
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                             z_of(obj), np.eye(n)[2])[0], atol=1e-5)
    obj.sdfm.expression_seed = 4
    bpy.ops.sdfm.random_expression(next_seed=False)
    first = weights(obj)
    assert 1 <= np.count_nonzero(first) <= 3 and first.min() >= 0 and first.max() <= 1
    bpy.ops.sdfm.reset_expression()
    assert not weights(obj).any()
    bpy.ops.sdfm.random_expression(next_seed=False)
    np.testing.assert_array_equal(weights(obj), first)
    bpy.ops.sdfm.reset_expression()
    obj.sdfm.weights[0].value = 0.5
    obj.sdfm.weights[1].value = 0.7
    obj.sdfm.weights[1].mute = True  # decodes as 0, like a muted shape key
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                             z_of(obj), np.eye(n)[0] * 0.5)[0], atol=1e-5)
    obj.sdfm.weights[1].mute = False
    bpy.ops.sdfm.random_expression(next_seed=False)
    obj.sdfm.weights[0].value = 0.5
    bpy.ops.sdfm.solo_expression(index=0)
    assert weights(obj)[0] == pytest.approx(0.5) and np.count_nonzero(weights(obj)) == 1


def test_encode_reads_the_mesh_as_placed_in_the_scene(addon, face_model_files):
    """A mesh in correspondence whose data is in Blender world metres (Z up, like an OBJ
    imported with axis conversion) and an identity transform encodes like the canonical mesh:
    the face's transform is the one place the conventions meet."""
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    obj.sdfm.seed = 11
    bpy.ops.sdfm.random_identity()
    canonical = mesh_co(obj).copy()
    m = np.array(obj.matrix_world)
    world = canonical @ m[:3, :3].T + m[:3, 3]
    assert np.ptp(world[:, 2]) > np.ptp(world[:, 1])  # face height is along Blender's Z, in metres
    mesh = obj.data.copy()
    mesh.vertices.foreach_set("co", world.astype(np.float32).ravel())
    src = bpy.data.objects.new("Scan", mesh)
    bpy.context.collection.objects.link(src)
    bpy.ops.sdfm.mean_identity()
    for o in bpy.context.view_layer.objects:
        o.select_set(o in (src, obj))
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.sdfm.encode_identity() == {'FINISHED'}
    expected = face_model_files["api"].load(face_model_files["main"]).encode_identity(canonical)
    np.testing.assert_allclose(z_of(obj), expected, atol=1e-3)


def test_identity_picker_draws_pictures_picks_a_seed_and_undoes(addon, face_model_files):
    import bpy

    from addon.core import identity_gallery as gallery, registry, state

    obj = add_face(bpy, face_model_files["main"])
    name = obj.name
    m = face_model_files["api"].load(face_model_files["main"])
    model, key = registry.get(obj.sdfm.model_path), registry.key(obj.sdfm.model_path)
    seeds = gallery.page_seeds(obj.sdfm.picker_start)
    icons = gallery.icons(key, model, seeds)
    # Background mode has no icon system, so every icon_id reads 0 there; the previews and their
    # pixels are what it can check.
    assert len(icons) == gallery.PICKS == len(seeds)
    assert gallery.icons(key, model, seeds) == icons, "drawn once, then cached"
    previews = state.identity_gallery.previews
    pictures = [np.asarray(p.image_pixels_float[:], np.float32).reshape(gallery.SIZE, gallery.SIZE, 4) for p in previews.values()]
    assert len(pictures) == gallery.PICKS
    for pic in pictures:  # a face covers much of each picture, in shades (lit, not flat)
        face_pixels = np.abs(pic - np.asarray(gallery.BACKGROUND, np.float32)).max(axis=2) > 0.01
        assert 0.2 < face_pixels.mean() < 1.0
        assert pic[face_pixels][:, :3].std() > 0.01
    assert not np.allclose(pictures[0], pictures[1]), "each identity its own picture"

    # Choosing one sets its code (the model's sample of that seed) and the mesh; undo restores.
    before = z_of(obj).copy()
    bpy.ops.ed.undo_push(message="before the pick")
    assert bpy.ops.sdfm.pick_identity('EXEC_DEFAULT', True, seed=seeds[3]) == {'FINISHED'}
    np.testing.assert_allclose(z_of(obj), m.sample_identity(seeds[3]), atol=1e-6)
    assert obj.sdfm.seed == seeds[3]
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                             m.sample_identity(seeds[3]), weights(obj))[0], atol=1e-5)
    bpy.ops.ed.undo()
    obj = bpy.data.objects[name]
    np.testing.assert_allclose(z_of(obj), before, atol=0)

    # Further seeds: the picker shows PICKS from its first seed.
    obj.sdfm.picker_start = gallery.PICKS
    assert gallery.page_seeds(obj.sdfm.picker_start) == list(range(gallery.PICKS, 2 * gallery.PICKS))
