"""A stored, named identity; its code is an ID-property float array under `z_id` (any n_id)."""

import bpy


class SDFM_PG_identity(bpy.types.PropertyGroup):
    seed: bpy.props.IntProperty(name="Seed", description="Seed it was sampled with (-1: not sampled)", default=-1)


CLASSES = (SDFM_PG_identity,)
