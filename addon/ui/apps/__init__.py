"""The apps verb: retargeting, editing and landmark capture operators and their panel."""
