"""Blender glue, one folder per verb an animator uses (model, face, identity, expression,
texture, bake): properties, thin operators that call core/, and panels."""
