"""The Blender side of AMD for Blender: panel, operators, retargeting.

Its modules register in order and unregister in reverse: preferences, the data
(``Scene.amd``, ``Object.amd``), Create Armature, the generation operators, Edit Joints and
Extend, Variations, the panel and its newer sub-panels, Timing per script.
"""
from __future__ import annotations

from . import (character, edit_operators, gui, operators, panels, preferences, properties,
               script_timing, variations)

_MODULES = (preferences, properties, character, operators, edit_operators, variations, gui,
            panels, script_timing)


def register() -> None:
    for module in _MODULES:
        module.register()


def unregister() -> None:
    for module in reversed(_MODULES):
        module.unregister()
