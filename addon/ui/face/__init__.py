"""The face verb: properties, operators and panel."""
