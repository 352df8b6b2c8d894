"""The panel's settings: one PropertyGroup on the scene (``Scene.amd``), as Hydra Storm does.

``generation_request(context)`` turns them into the runtime's frozen request in one place
(Dream Textures' ``generate_args``), so operators never read loose properties.
"""
from __future__ import annotations

import bpy


def _armature_only(_self, obj) -> bool:
    return obj.type == "ARMATURE"


class AMD_PG_settings(bpy.types.PropertyGroup):
    prompt: bpy.props.StringProperty(
        name="Prompt", description="What the character should do, in plain English",
        default="a person walks forward, then waves with the right hand")
    lam: bpy.props.FloatProperty(
        name="λ", description="Probability of the reference branch at each denoising step: "
        "0 follows the prompt alone, 1 follows the retrieved reference motions",
        default=0.5, min=0.0, max=1.0)
    guidance: bpy.props.FloatProperty(
        name="Guidance s", description="Classifier-free guidance scale: higher follows the "
        "text more closely, lower is more varied", default=2.5, min=0.0, soft_max=10.0)
    seconds: bpy.props.FloatProperty(
        name="Duration", description="Length of the generated motion", default=6.0,
        min=0.1, max=120.0, subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE")
    seed: bpy.props.IntProperty(
        name="Seed", description="Same seed and settings give the same motion", default=0,
        min=0)
    steps: bpy.props.IntProperty(
        name="Steps", description="Denoising steps (more is slower and smoother)",
        default=50, min=1, max=1000)
    target: bpy.props.PointerProperty(
        name="Armature", description="The armature that receives the animation",
        type=bpy.types.Object, poll=_armature_only)


def generation_request(context):
    """The scene's settings as a ``runtime.pipeline.GenerationRequest``."""
    from ..runtime.pipeline import GenerationRequest
    from ..runtime.sampling import SamplingConfig
    settings = context.scene.amd
    sampling = SamplingConfig(lam=settings.lam, guidance=settings.guidance,
                              steps=settings.steps, seed=settings.seed)
    return GenerationRequest(prompt=settings.prompt, seconds=settings.seconds, sampling=sampling)


classes = (AMD_PG_settings,)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    _register_classes()
    bpy.types.Scene.amd = bpy.props.PointerProperty(type=AMD_PG_settings)


def unregister() -> None:
    del bpy.types.Scene.amd
    _unregister_classes()
