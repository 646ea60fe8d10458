"""The export verb: USD from File > Export and from the face panel."""
