"""Task families: built in (builtin.py, and the projects' tables named in core/projects.py), added by
packages' entry points or defined in task files (definition.py), found by name or by a spec's own
definition (registry.py)."""
