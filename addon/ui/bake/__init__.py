"""The bake verb: properties, operators and panel."""
