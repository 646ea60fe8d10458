"""The model verb: properties, operators and panel."""
