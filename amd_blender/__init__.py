"""The Blender side of AMD for Blender: panel, operators, retargeting.

Its modules register in order and unregister in reverse. Today: preferences, the scene
settings (``Scene.amd``) and the sidebar panel; the operators arrive with the extension
issue.
"""
from __future__ import annotations

from . import gui, preferences, properties

_MODULES = (preferences, properties, gui)


def register() -> None:
    for module in _MODULES:
        module.register()


def unregister() -> None:
    for module in reversed(_MODULES):
        module.unregister()
