"""The identity verb: properties, operators and panel."""
