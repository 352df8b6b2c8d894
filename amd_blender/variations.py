"""Generate Variations: N candidates for the prompt, side by side, and keep the one picked.

One batched sampling run (``runtime.model.variations``) gives N motions; each becomes an action
played by a ghost copy of the target (an object copy sharing the armature data, shown as
wire beside it, ``delta_location`` so the action's own root motion still plays). The
target itself is untouched until **Keep** assigns the chosen candidate's action to it,
as Generate would. Keep and **Discard** remove every ghost, every other candidate's
action and the ghosts' collection, so nothing is left in the file.
"""
from __future__ import annotations

import bpy

from . import actions as rig_actions  # the module; `actions` below are candidates
from . import keyframes, rig
from . import operators as ops
from ..runtime.motion.skeleton import FPS

TAG = "amd_variation_of"        # ghost object -> the target object itself
INDEX = "amd_variation"         # ghost object -> 1-based candidate number
COLLECTION = "AMD Variations"


def ghosts_of(target) -> list:
    """The ghost objects of the ``target`` object, by candidate number. Their tag points at
    the target itself: by its name, renaming the target lost them (Keep and Discard said
    no variations were shown while they stood in the viewport, and they stayed in the
    file; QA, session 25). A ghost from a file of before then carries the name."""
    def of_target(tag) -> bool:
        return tag == target if isinstance(tag, bpy.types.ID) else tag == target.name
    found = [o for o in bpy.data.objects if TAG in o and of_target(o[TAG])]
    return sorted(found, key=lambda o: o.get(INDEX, 0))


def _retarget_ghost(ghost, target) -> None:
    """Constraints and drivers a copy still aims at the target (Rigify's mechanism bones
    copy its own other bones) aim at the ghost instead."""
    for bone in ghost.pose.bones:
        for constraint in bone.constraints:
            for attribute in ("target", "pole_target"):
                if getattr(constraint, attribute, None) == target:
                    setattr(constraint, attribute, ghost)
            for sub in getattr(constraint, "targets", ()):  # armature constraints
                if sub.target == target:
                    sub.target = ghost
    drivers = ghost.animation_data.drivers if ghost.animation_data else ()
    for fcurve in drivers:
        for variable in fcurve.driver.variables:
            for t in variable.targets:
                if t.id == target:
                    t.id = ghost


def remove_ghosts(target, keep=None) -> None:
    """Delete the ghosts of ``target``, their actions (all but ``keep``) and an empty ghost
    collection."""
    for ghost in ghosts_of(target):
        action = ghost.animation_data.action if ghost.animation_data else None
        bpy.data.objects.remove(ghost)
        if action is not None and action != keep and action.users == 0:
            bpy.data.actions.remove(action)
    collection = bpy.data.collections.get(COLLECTION)
    if collection is not None and not collection.objects and not collection.children:
        bpy.data.collections.remove(collection)


class AMD_OT_generate_variations(ops._GenerationOperator, bpy.types.Operator):
    """Generate several candidates for the prompt in one run and show them side by side
    as ghost copies of the target; Keep the one you like"""
    bl_idname = "amd.generate_variations"
    bl_label = "Generate Variations"

    def plan(self, context) -> ops.Plan:
        request = ops._request(context)
        settings = context.scene.amd
        target = ops._target(context)
        if ghosts_of(target):
            raise ops.UserError(f"{target.name!r} already shows variations: Keep one or "
                                "Discard them first")
        solve = ops._solve_inputs(context, target)
        model = ops._model_paths(context)
        count, root_motion = settings.variations, settings.root_motion
        start = context.scene.frame_current
        spacing = max(max(target.dimensions), 1.0) * 1.2
        stance = ops.action_stance(context, solve)

        def work(job):
            from ..runtime.retarget.retarget import resample, retarget
            decided = ops._decided(job, request, model)
            pipeline = ops._loader(job, model.checkpoint, model.database, None)()
            results = pipeline.generate_variations(decided, count, on_step=job.step)
            out = []
            for r in results:
                joints = resample(r.joints, FPS, solve.fps,
                                  ops.scene_frame_count(len(r.joints), solve.fps))
                out.append(retarget(joints, solve.rest, solve.joint_bones,
                                    root_motion=root_motion, root_bone=solve.root_bone,
                                    floor=solve.floor, fps=solve.fps,
                                    foot_pitch=ops.foot_pitch(stance, r),
                                    planted=ops.feet_to_reach(
                                        r, ops.model_times(len(joints), solve.fps))))
            return results, out

        def apply(context, output):
            results, retargeted = output
            target = solve.resolve(context)
            previous = rig_actions.current_action(target)
            was_fake = previous[0].use_fake_user if previous[0] is not None else None
            switches = rig.rigify_switches(target)
            location = tuple(target.location)
            name = ops._action_name(request.prompt or "no prompt")
            actions, ghosts = [], []
            collection = bpy.data.collections.get(COLLECTION)
            made_collection = collection is None
            try:
                if collection is None:
                    collection = bpy.data.collections.new(COLLECTION)
                    context.scene.collection.children.link(collection)
                for i, motion in enumerate(retargeted, 1):
                    action = rig_actions.write_new_action(context, solve, motion,
                                                   f"{name} (variation {i})", start, stance)
                    actions.append(action)
                    # the copy plays the candidate (its action and slot come along) with the
                    # limbs' switches as the keys need them
                    ghost = target.copy()
                    ghost.name = f"{target.name} Variation {i}"
                    ghost[TAG], ghost[INDEX] = target, i
                    ghost.display_type = "WIRE"
                    ghost.delta_location = (spacing * i, 0.0, 0.0)
                    collection.objects.link(ghost)
                    ghosts.append(ghost)
                    _retarget_ghost(ghost, target)
                    rig_actions.put_back(target, previous, None, {})
            except BaseException:
                for ghost in ghosts:
                    bpy.data.objects.remove(ghost)
                for action in actions:
                    bpy.data.actions.remove(action)
                if made_collection and collection is not None:
                    bpy.data.collections.remove(collection)
                raise
            finally:   # the target as it was: its action, Rigify switches, place
                rig_actions.put_back(target, previous, None, switches)
                target.location = location
                if was_fake is not None:
                    previous[0].use_fake_user = was_fake
            ops._remember_scripts(context, results[0], request, request.seconds)
            frames = len(retargeted[0].rotations)
            return (f"{count} variations of {request.prompt or '(no prompt)'!r} beside "
                    f"{target.name!r}: Keep one (Variations panel) or Discard them"
                    + ops.scene_grown(context.scene, start, start + frames - 1))
        return ops.Plan("Variations", work, apply)


class AMD_OT_keep_variation(bpy.types.Operator):
    """Give the target this candidate's action (its previous one is kept) and remove the
    other candidates and every ghost"""
    bl_idname = "amd.keep_variation"
    bl_label = "Keep"
    bl_options = {"REGISTER", "UNDO"}

    index: bpy.props.IntProperty(name="Variation", description="Candidate number (1 = first)",
                                 default=1, min=1)

    def execute(self, context) -> set[str]:
        target = context.scene.amd.target
        ghosts = {g.get(INDEX): g for g in ghosts_of(target)} if target else {}
        if self.index not in ghosts:
            ops.say(self, "ERROR", f"No variation {self.index} is shown"
                    + (f" for {target.name!r}" if target else ""))
            return {"CANCELLED"}
        chosen = ghosts[self.index].animation_data.action
        previous = rig_actions.current_action(target)
        remove_ghosts(target, keep=chosen)
        if rig.rigify_switches(target):
            rig.prepare_rigify(target)
        keyframes.assign_action(target, chosen)
        rig_actions.keep_previous(previous[0])
        rig_actions.keep_in_file(chosen)
        chosen.name = chosen.name.replace(f" (variation {self.index})", "")
        ops.say(self, "INFO", f"Kept variation {self.index} on {target.name!r} as action "
                f"{chosen.name!r}")
        return {"FINISHED"}


class AMD_OT_discard_variations(bpy.types.Operator):
    """Remove every candidate and ghost; the target keeps the animation it had"""
    bl_idname = "amd.discard_variations"
    bl_label = "Discard"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context) -> set[str]:
        target = context.scene.amd.target
        if target is None or not ghosts_of(target):
            ops.say(self, "ERROR", "No variations are shown")
            return {"CANCELLED"}
        remove_ghosts(target)
        ops.say(self, "INFO", f"Variations of {target.name!r} discarded")
        return {"FINISHED"}


classes = (AMD_OT_generate_variations, AMD_OT_keep_variation, AMD_OT_discard_variations)
register, unregister = bpy.utils.register_classes_factory(classes)
