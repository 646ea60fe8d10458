"""A failed verb leaves nothing behind: the data-blocks it created before failing (objects,
meshes, materials, images, node groups, actions) are removed, so the scene is as it was."""

import contextlib

import bpy

# Users first: an object before its mesh, a material before its image.
KINDS = ("objects", "meshes", "materials", "images", "node_groups", "actions")


def snapshot():
    """{kind: pointers of the data-blocks that exist now}."""
    return {kind: {block.as_pointer() for block in getattr(bpy.data, kind)} for kind in KINDS}


def remove_created(before):
    """Removes every data-block of KINDS that is not in `before` (a snapshot())."""
    for kind in KINDS:
        blocks = getattr(bpy.data, kind)
        for block in [b for b in blocks if b.as_pointer() not in before[kind]]:
            try:
                blocks.remove(block)
            except (ReferenceError, RuntimeError):  # already gone with its owner
                pass


@contextlib.contextmanager
def removing_new_data_on_error():
    """Runs the block; if it raises, removes what it created, then re-raises."""
    before = snapshot()
    try:
        yield
    except BaseException:
        remove_created(before)
        raise
