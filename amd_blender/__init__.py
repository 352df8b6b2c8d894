"""The Blender side of AMD for Blender: panel, operators, retargeting.

Its modules register in order and unregister in reverse: preferences, the data
(``Scene.amd``, ``Object.amd``), Create Armature, the generation operators, the panel.
"""
from __future__ import annotations

from . import character, gui, operators, preferences, properties

_MODULES = (preferences, properties, character, operators, gui)


def register() -> None:
    for module in _MODULES:
        module.register()


def unregister() -> None:
    for module in reversed(_MODULES):
        module.unregister()
