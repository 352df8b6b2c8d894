"""The add-on's data: one PropertyGroup on the scene (``Scene.amd``, the panel's settings)
and one on objects (``Object.amd``, an armature's bone map), as Hydra Storm does.

``generation_request(context)`` turns the scene's settings into the runtime's frozen
request in one place (Dream Textures' ``generate_args``), so operators never read loose
properties.
"""
from __future__ import annotations

import bpy

# torch-free: the defaults the command line and the evaluation use too
from ..runtime.model.sampling_config import SamplingConfig
from ..runtime.motion.skeleton import MIN_SECONDS

_DEFAULT = SamplingConfig()


def _armature_only(_self, obj) -> bool:
    return obj.type == "ARMATURE"


def _edit_group_items():
    """The presets of ``runtime.model.joint_groups`` (numpy only: no torch needed) and Custom."""
    from ..runtime.model.joint_groups import PRESETS
    return tuple([(key.upper(), label, f"Regenerate the {label.lower()}; every other joint "
                   "keeps its keys") for key, (label, _names) in PRESETS.items()]
                 + [("CUSTOM", "Custom", "The joints ticked below")])


class AMD_PG_script(bpy.types.PropertyGroup):
    text: bpy.props.StringProperty(
        name="Script", description="One anatomical script: a single action of one body part")
    # Timing per script (amd_blender.script_timing), used when the settings' use_timing is on.
    start: bpy.props.FloatProperty(
        name="Start", description="When the script starts, from the generated motion's "
        "first frame", default=0.0, min=0.0, max=120.0, subtype="TIME_ABSOLUTE",
        unit="TIME_ABSOLUTE")
    duration: bpy.props.FloatProperty(
        name="Duration", description="How long the script lasts", default=1.0, min=0.05,
        max=120.0, subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE")


class AMD_PG_reference(bpy.types.PropertyGroup):
    script: bpy.props.StringProperty(name="Script", description="The script it was found for")
    motion: bpy.props.StringProperty(name="Motion", description="Motion id in the database")
    caption: bpy.props.StringProperty(name="Caption", description="The motion's own caption")
    similarity: bpy.props.FloatProperty(name="Similarity",
                                        description="Cosine similarity of the script and the row")
    close: bpy.props.BoolProperty(name="Close Match", default=True,
                                  description="The database holds this action (cosine at "
                                  "least runtime.retrieval.database.CLOSE_MATCH); otherwise the reference "
                                  "is merely the least unlike motion")


class AMD_PG_bone(bpy.types.PropertyGroup):
    joint: bpy.props.StringProperty(name="Joint", description="HumanML3D joint")
    bone: bpy.props.StringProperty(name="Bone",
                                   description="The armature's bone that follows this joint "
                                   "(empty: none)")


class AMD_PG_rig(bpy.types.PropertyGroup):
    bone_map: bpy.props.CollectionProperty(type=AMD_PG_bone, name="Bone Map",
                                           description="Which bone follows which joint")
    bone_map_index: bpy.props.IntProperty(name="Active Joint", description="Selected row")
    root_bone: bpy.props.StringProperty(
        name="Root Bone", description="Bone above the hips that carries root motion "
        "when root motion goes to the root")
    rig_kind: bpy.props.StringProperty(name="Rig", description="What the bone map was detected as")
    reference_pose: bpy.props.EnumProperty(
        name="Reference Pose", description="The pose the motion is retargeted from, and the "
        "pose unmapped bones keep",
        items=(("REST", "Rest Pose", "The armature's rest pose (Edit Mode)"),
               ("FRAME", "Pose at Frame", "The pose the rig has at a chosen frame, e.g. the "
                "T-pose at frame 1 of an imported take whose rest pose lies down")),
        default="REST")
    reference_frame: bpy.props.IntProperty(
        name="Reference Frame", description="The frame whose pose is the reference", default=1)


class AMD_PG_settings(bpy.types.PropertyGroup):
    prompt: bpy.props.StringProperty(
        name="Prompt", description="What the character should do, in plain English",
        default="a person walks forward, then waves with the right hand")
    prompt_text: bpy.props.PointerProperty(
        name="Prompt Text", description="Read the prompt from this text block instead (for "
        "long, multi-line prompts written in the Text Editor)", type=bpy.types.Text)
    lam: bpy.props.FloatProperty(
        name="λ", description="Probability of the reference branch at each denoising step: "
        "0 follows the prompt alone, 1 follows the retrieved reference motions",
        default=_DEFAULT.lam, min=0.0, max=1.0)
    guidance: bpy.props.FloatProperty(
        name="Guidance s", description="Classifier-free guidance scale: higher follows the "
        "text more closely, lower is more varied", default=_DEFAULT.guidance, min=0.0,
        soft_max=10.0)
    seconds: bpy.props.FloatProperty(
        name="Duration", description="Length of the generated motion", default=6.0,
        min=MIN_SECONDS, max=120.0, subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE")
    seed: bpy.props.IntProperty(
        name="Seed", description="Same seed and settings give the same motion", default=0,
        min=0)
    steps: bpy.props.IntProperty(
        name="Steps", description="Denoising steps (more is slower and smoother)",
        default=_DEFAULT.steps, min=1, max=1000)
    target: bpy.props.PointerProperty(
        name="Armature", description="The armature that receives the animation",
        type=bpy.types.Object, poll=_armature_only)
    root_motion: bpy.props.EnumProperty(
        name="Root Motion", description="Which bone carries the travel through the scene",
        items=(("HIPS", "Hips", "The hips bone moves; the root bone stays put"),
               ("ROOT", "Root", "The root bone travels along the ground, the hips ride on it")),
        default="HIPS")
    floor: bpy.props.FloatProperty(
        name="Floor", description="World height of the floor: the lowest foot of the "
        "generated clip lands on it", default=0.0, subtype="DISTANCE", unit="LENGTH")
    range_source: bpy.props.EnumProperty(
        name="Range", description="Which frames in-betweening and upper-body editing change",
        items=(("PREVIEW", "Preview Range", "The scene's preview range (Timeline › "
                "Playback › Preview Range)"),
               ("KEYS", "Selected Keys", "From the first to the last selected keyframe of "
                "the target's action; those two keys are kept")),
        default="PREVIEW")
    foot_cleanup: bpy.props.BoolProperty(
        name="Plant Feet", description="Lock each foot in place while it touches the floor "
        "(the legs follow by IK, the pelvis may come down a little) before retargeting; "
        "for Generate and In-between. Off, a generated foot is not locked but still "
        "reaches the floor where the model puts it down. Edit Upper Body keeps the legs as "
        "they are",
        default=True)
    use_scripts: bpy.props.BoolProperty(
        name="Use Edited Scripts", description="Generate from the scripts below instead of "
        "decomposing the prompt again", default=False)
    scripts: bpy.props.CollectionProperty(type=AMD_PG_script, name="Scripts",
                                          description="Anatomical scripts of the prompt")
    scripts_index: bpy.props.IntProperty(name="Active Script", description="Selected row")
    references: bpy.props.CollectionProperty(type=AMD_PG_reference, name="References",
                                             description="Reference motions found for the scripts")
    use_timing: bpy.props.BoolProperty(
        name="Timing per Script", description="Give each edited script its own Start and "
        "Duration, and generate each span from its own script (off: equal shares of the "
        "Duration, in order, each share from its own script too)", default=False,
        update=lambda settings, _context: _equal_shares(settings))
    no_prompt: bpy.props.BoolProperty(
        name="No Prompt", description="Generate without any text: the model's "
        "unconditional motion (the prompt and scripts are ignored)", default=False)
    edit_group: bpy.props.EnumProperty(
        name="Joints", description="Which body part Edit Joints regenerates; every other "
        "joint keeps its keys exactly", items=_edit_group_items(), default="UPPER_BODY")
    edit_joints: bpy.props.BoolVectorProperty(
        name="Custom Joints", description="The joints Edit Joints regenerates with Joints: "
        "Custom", size=22, default=(False,) * 22)
    extend_seconds: bpy.props.FloatProperty(
        name="Extend By", description="How much new motion Extend and Prepend add",
        # at least two of the model's frames, as Duration: at 0.05 s Prepend failed and
        # Extend wrote one frame (QA, session 25)
        default=2.0, min=MIN_SECONDS, max=8.0, subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE")
    variations: bpy.props.IntProperty(
        name="Variations", description="How many candidates Generate Variations makes "
        "(in one sampling run), shown side by side", default=3, min=2, max=8)


def _equal_shares(settings) -> None:
    if settings.use_timing:   # turning it on starts from the equal shares
        from .script_timing import set_equal_shares
        set_equal_shares(settings)


def generation_request(context):
    """The scene's settings as a ``runtime.pipeline.GenerationRequest``."""
    from ..runtime.motion.foot_cleanup import FootCleanupConfig
    from ..runtime.pipeline import GenerationRequest
    settings = context.scene.amd
    sampling = SamplingConfig(lam=settings.lam, guidance=settings.guidance,
                              steps=settings.steps, seed=settings.seed)
    scripts = None
    if settings.use_scripts:
        scripts = tuple(s.text.strip() for s in settings.scripts if s.text.strip()) or None
    prompt = settings.prompt_text.as_string() if settings.prompt_text else settings.prompt
    if settings.no_prompt:
        prompt, scripts = "", None
    from .script_timing import timing_of
    return GenerationRequest(prompt=" ".join(prompt.split()), seconds=settings.seconds,
                             sampling=sampling, scripts=scripts, timing=timing_of(settings),
                             foot_cleanup=FootCleanupConfig() if settings.foot_cleanup else None,
                             unconditional=settings.no_prompt)


classes = (AMD_PG_script, AMD_PG_reference, AMD_PG_bone, AMD_PG_rig, AMD_PG_settings)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    _register_classes()
    bpy.types.Scene.amd = bpy.props.PointerProperty(type=AMD_PG_settings)
    bpy.types.Object.amd = bpy.props.PointerProperty(type=AMD_PG_rig)


def unregister() -> None:
    del bpy.types.Object.amd
    del bpy.types.Scene.amd
    _unregister_classes()
