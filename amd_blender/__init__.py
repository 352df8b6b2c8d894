"""The Blender side of AMD for Blender: panel, operators, retargeting.

Its modules register in order and unregister in reverse. The panel and operators arrive
with the extension issue; today the add-on registers a single preferences class so that
enabling, disabling and re-enabling it is exercised from the start.
"""
from __future__ import annotations

from . import preferences

_MODULES = (preferences,)


def register() -> None:
    for module in _MODULES:
        module.register()


def unregister() -> None:
    for module in reversed(_MODULES):
        module.unregister()
