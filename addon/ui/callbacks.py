"""Property update callbacks shared by the verbs: they only ask core to re-decode, and never
raise (an exception in an RNA update is printed by Blender and would hide the real status).
Blender checks the callback's signature, so this is a plain two-argument function."""

from ..core import face, handlers


def face_changed(self, context):
    try:
        face.update(self.id_data)
    except Exception as exc:  # face.update already turns problems into status; belt and braces
        handlers.record_error("face_changed", exc)
