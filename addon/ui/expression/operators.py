"""Expression presets: reset, one-hot, solo, random plausible (seeded)."""

import bpy
import numpy as np

from ...core import face, view
from ..base import SdfmOperator


def random_plausible(n, seed):
    """A sparse expression like those a face makes: 1–3 expressions at 0.3–1, the rest 0."""
    rng = np.random.default_rng(seed)
    b = np.zeros(n, dtype=np.float32)
    k = int(rng.integers(1, min(3, n) + 1))
    b[rng.choice(n, size=k, replace=False)] = rng.uniform(0.3, 1.0, size=k)
    return b


class SDFM_OT_reset_expression(SdfmOperator, bpy.types.Operator):
    """Set every blendweight to 0 (neutral)"""
    bl_idname = "sdfm.reset_expression"
    bl_label = "Reset Expression"
    needs_face = True

    def run(self, context):
        obj = context.active_object
        face.set_weights_silently(obj, np.zeros(len(obj.sdfm.weights)))


class SDFM_OT_one_hot(SdfmOperator, bpy.types.Operator):
    """Only this expression, at weight 1"""
    bl_idname = "sdfm.one_hot"
    bl_label = "One-hot Expression"
    needs_face = True
    index: bpy.props.IntProperty(name="Expression", default=-1, description="-1: the active one")

    def run(self, context):
        obj = context.active_object
        i = obj.sdfm.active_weight if self.index < 0 else self.index
        n = len(obj.sdfm.weights)
        if not 0 <= i < n:
            raise ValueError(f"expression index {i} out of range (0..{n - 1})")
        b = np.zeros(n, dtype=np.float32)
        b[i] = 1.0
        face.set_weights_silently(obj, b)


class SDFM_OT_solo(SdfmOperator, bpy.types.Operator):
    """Keep only this expression's weight, zero the others"""
    bl_idname = "sdfm.solo_expression"
    bl_label = "Solo Expression"
    needs_face = True
    index: bpy.props.IntProperty(name="Expression", default=0)

    def run(self, context):
        obj = context.active_object
        b = view.weights(obj)
        keep = np.zeros_like(b)
        keep[self.index] = b[self.index]
        face.set_weights_silently(obj, keep)


class SDFM_OT_random_expression(SdfmOperator, bpy.types.Operator):
    """A random plausible expression from the face's expression seed"""
    bl_idname = "sdfm.random_expression"
    bl_label = "Random Expression"
    needs_face = True
    next_seed: bpy.props.BoolProperty(name="Next Seed", default=True)

    def run(self, context):
        obj = context.active_object
        if self.next_seed:
            obj.sdfm.expression_seed += 1
        face.set_weights_silently(obj, random_plausible(len(obj.sdfm.weights), obj.sdfm.expression_seed))
        return f"expression seed {obj.sdfm.expression_seed}"


CLASSES = (SDFM_OT_reset_expression, SDFM_OT_one_hot, SDFM_OT_solo, SDFM_OT_random_expression)
