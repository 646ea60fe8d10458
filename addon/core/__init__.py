"""Logic of the add-on without UI: model registry, face state and decoding, identity math,
textures, bakes and the handlers that keep faces live. Imports bpy but never draws."""
