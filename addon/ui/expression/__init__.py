"""The expression verb: properties, operators and panel."""
