"""The texture verb: properties, operators and panel."""
