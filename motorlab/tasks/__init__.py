"""Tasks: one subpackage per paradigm, found through a registry."""
