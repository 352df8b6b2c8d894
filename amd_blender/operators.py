"""The panel's operators: Decompose, Generate, In-between, Edit Upper Body, Detect Bones, Cancel.

Generation runs as a modal operator over a worker thread (``jobs``): invoked from the
panel it returns at once, shows progress in the panel and the status bar, and Esc or
Cancel stops it. Run with ``execute`` (scripts, tests, the headless main job) the same
job runs to its end before returning. Either way the scene is touched only after the
model has finished, in one ``apply`` on the main thread, and an apply that fails puts
back what it changed, so a cancelled or failed run leaves the scene as it was. Each
operator is one undo step.
"""
from __future__ import annotations

import traceback
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

import bpy

from . import actions, dependencies, jobs, keyframes, preferences, rig
from ..runtime.motion.skeleton import CONTACT_JOINTS, FPS, LOWER_BODY_JOINTS, PELVIS
from .properties import generation_request

CONTEXT_SECONDS = 2.0          # kept animation on each side of an edited range the model sees
STANCE_SECONDS = 10.0          # of a target's action read for how its feet stand (Generate)
JOIN_SECONDS = 0.3             # how long the joins at the ends of an edited range blend
# An edited range's fewest frames: one frame is a key to set by hand, and Blender turns a
# preview range whose start is set past its end into one (a tester's 120..60 became 60..60,
# then 15 s of work and a new action for it).
MIN_EDIT_FRAMES = 2
NAME_CHARS = 48


class UserError(Exception):
    """A problem with the user's input or scene, reported as it is (no traceback)."""


@dataclass
class Plan:
    label: str
    work: Callable[[jobs.Job], Any]          # worker thread: runtime only, no bpy
    apply: Callable[[Any, Any], str]         # main thread: (context, result) -> report


@dataclass(frozen=True)
class _Model:
    """What a job needs from the preferences, read on the main thread before it starts."""
    checkpoint: Any
    database: Any
    decomposer: Any                          # an LLMDecomposer, or None: the offline splitter
    notices: tuple = field(default=())       # (level, line) to show with the result


# --------------------------------------------------------------------------- shared checks
def _missing_dependencies() -> str | None:
    """Why the model cannot run yet: the runtime packages a stock Blender lacks."""
    if missing := dependencies.missing():
        return (f"Needs {', '.join(missing)}: Install Dependencies in Preferences > Add-ons "
                "> AMD for Blender")
    return None


def _scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def _target(context):
    target = context.scene.amd.target
    if target is None:
        raise UserError("Choose a target armature in the AMD panel (or Create Armature)")
    if target.type != "ARMATURE":
        raise UserError(f"{target.name!r} is not an armature")
    if target.name not in context.scene.objects:
        raise UserError(f"{target.name!r} is not in this scene")
    return target


def _bone_map(target):
    mapping, root, kind = rig.bone_map_of(target)
    problems = rig.check_bone_map(target, mapping)
    if problems:
        raise UserError(f"Bone map of {target.name!r}: " + "; ".join(problems)
                        + " (fix it in the AMD panel's Bone Map list)")
    return mapping, root, kind


def _model_paths(context) -> _Model:
    checkpoint = preferences.checkpoint_path(context)
    problem = preferences.folder_problem(checkpoint, preferences.CHECKPOINT_FILES)
    if problem:
        raise UserError(f"No AMD model at {checkpoint}: {problem} (set the checkpoint in the "
                        "add-on's preferences)")
    try:
        database = preferences.database_path(context)
        decomposer = preferences.llm_decomposer(context)
    except ValueError as error:
        raise UserError(str(error)) from None
    problem = database and preferences.folder_problem(database, preferences.DATABASE_FILES)
    if problem:
        raise UserError(f"No retrieval database at {database}: {problem} (set it in the "
                        "preferences or turn the database off)")
    notices = ()
    if decomposer is not None and not bpy.app.online_access:
        # Blender's switch for every add-on's network use: the LLM is not contacted
        decomposer = None
        notices = (("INFO", "Online access is off (Preferences > System > Network), so the "
                    "offline splitter decomposed the prompt, not the LLM"),)
    return _Model(checkpoint, database, decomposer, notices)


def _decided(job: jobs.Job, request, model: _Model):
    """``request`` with its scripts decided (worker thread): the user's own, else the LLM's,
    else the offline splitter's. An LLM that is down, slow or answers nonsense leaves a
    notice for the panel, and the offline splitter's scripts are used."""
    from ..runtime.text.decompose import decompose
    from ..runtime.model.sampling import Cancelled
    if request.scripts or not request.decompose or request.unconditional:
        return request
    for level, line in model.notices:
        job.notify(line, level)
    if model.decomposer is None:
        scripts = decompose(request.prompt)
    else:
        from ..runtime.text.llm_decompose import LLMError
        job.say(f"{job.label}: asking the LLM to decompose the prompt…")
        try:
            scripts = model.decomposer.request(request.prompt)
        except LLMError as error:
            job.notify(f"The LLM gave no usable scripts ({error}); the offline splitter's "
                       "were used")
            scripts = decompose(request.prompt)
        if job.cancelled:
            raise Cancelled()
    return replace(request, scripts=tuple(scripts))


def _request(context):
    request = generation_request(context)
    try:
        request.validate()
    except ValueError as error:
        raise UserError(f"Cannot generate: {error}") from None
    return request


def _loader(job, checkpoint, database, decomposer):
    def load():
        def loading():
            job.say("Loading the AMD model (first run after start-up)…")
        return jobs.pipeline_for(checkpoint, database, decomposer, on_loading=loading)
    return load


def _action_name(prompt: str) -> str:
    words = " ".join(prompt.split())
    return "AMD " + (words if len(words) <= NAME_CHARS else words[:NAME_CHARS - 1] + "…")


def _remember_scripts(context, result, request, seconds: float) -> None:
    """The scripts and references in the panel, and a warning there when the scripts'
    equal shares of the ``seconds`` generated are too short (``timing.crowded_notice``;
    a timing the user set is theirs)."""
    from ..runtime.text.timing import crowded_notice
    settings = context.scene.amd
    if not settings.use_scripts:
        settings.scripts.clear()
        for text in result.scripts:
            settings.scripts.add().text = text
    # One reference per script for a single window; a long motion has one per window's
    # script. Each hit names the script it was found for.
    _show_references(settings, result.references)
    if not request.timing and (notice := crowded_notice(result.scripts, seconds)):
        jobs.last_notices.append(("WARNING", notice[0].upper() + notice[1:]))


def _show_references(settings, hits) -> None:
    from ..runtime.retrieval.database import vocabulary_notice
    settings.references.clear()
    for hit in hits:
        item = settings.references.add()
        item.script, item.motion, item.caption = hit.query, hit.motion_id, hit.caption
        item.similarity, item.close = hit.similarity, hit.close
    if notice := vocabulary_notice(hits):
        jobs.last_notices.append(("WARNING", notice[0].upper() + notice[1:]))


@dataclass
class _Solve:
    """Everything the main thread reads from the rig before the worker starts. Blender
    data is held by name: undo, a file load or a deletion while the job runs would leave
    a reference dangling, so ``resolve`` looks the target up again before applying."""
    target: Any
    rest: Any
    joint_bones: dict
    root_bone: int | None
    kind: str
    evaluate: bool
    fps: float
    target_name: str = ""
    scene_name: str = ""
    action_name: str | None = None
    floor: float = 0.0                # world height for the lowest foot joint (floor + soles)

    def resolve(self, context):
        scene = context.scene
        target = scene.objects.get(self.target_name) if scene.name == self.scene_name else None
        if target is None or target.type != "ARMATURE":
            raise UserError(f"{self.target_name!r} or its scene changed while generating; "
                            "nothing was applied")
        if context.mode not in {"OBJECT", "POSE"}:
            raise UserError("Leave Edit Mode to apply the generated motion; nothing was applied")
        if self.action_name is not None:
            action = target.animation_data.action if target.animation_data else None
            if action is None or action.name != self.action_name:
                raise UserError(f"The action of {self.target_name!r} changed while generating; "
                                "nothing was applied")
        self.target = target
        return target


def _solve_inputs(context, target, *, for_edit: bool = False) -> _Solve:
    mapping, root, kind = _bone_map(target)
    reference = rig.reference_frame_of(target)
    rest = rig.rig_rest(target, reference, context.scene)
    joint_bones = rig.joint_indices(rest, mapping)
    settings = context.scene.amd
    root_index = None
    if settings.root_motion == "ROOT" and not for_edit:
        if not root or root not in rest.names:
            raise UserError(f"{target.name!r} has no root bone above the hips for root motion; "
                            "choose Root Motion: Hips or name a Root Bone")
        root_index = rest.index(root)
    # Edits always let Blender evaluate: the kept animation (an animated root, the lower
    # body) plays underneath the bones being solved, which the rest-pose maths cannot know.
    evaluate = for_edit or rig.needs_evaluation(target, mapping.values())
    action = target.animation_data.action if for_edit and target.animation_data else None
    return _Solve(target, rest, joint_bones, root_index, kind, evaluate,
                  _scene_fps(context.scene), target.name, context.scene.name,
                  action.name if action is not None else None,
                  settings.floor + rig.sole_clearance(target, rest, joint_bones, reference,
                                                      context.scene))


# --------------------------------------------------------------------------- the job mixin
class _GenerationOperator:
    bl_options = {"REGISTER", "UNDO"}
    _plan: Plan | None = None
    _job: jobs.Job | None = None
    _timer = None
    _workspace = None

    needs_object_or_pose_mode = True

    @classmethod
    def poll(cls, context) -> bool:
        if reason := _missing_dependencies():
            cls.poll_message_set(reason)
            return False
        if jobs.current() is not None:
            cls.poll_message_set("A generation is already running (Esc or Cancel stops it)")
            return False
        # Pose Mode is where animators select keys and scrub; Edit Mode holds the bones'
        # rest data, which the solve reads (and a job's result is not applied there).
        if cls.needs_object_or_pose_mode and context.mode not in {"OBJECT", "POSE"}:
            cls.poll_message_set("Switch to Object or Pose Mode first")
            return False
        return True

    def plan(self, context) -> Plan:
        raise NotImplementedError

    def _say(self, level: str, line: str) -> None:
        """The operator's report, and the same line in the panel."""
        self.report({level}, line)
        jobs.last_notices.append((level, line))

    def _start(self, context) -> bool:
        jobs.last_notices.clear()
        try:
            self._plan = self.plan(context)
            self._job = jobs.Job(self._plan.label, self._plan.work).start()
        except UserError as error:
            self._say("ERROR", str(error))
            return False
        except RuntimeError as error:  # another job is running
            self._say("ERROR", str(error))
            return False
        return True

    def execute(self, context) -> set[str]:
        if not self._start(context):
            return {"CANCELLED"}
        return self._finish(context, self._job.wait())

    def invoke(self, context, _event) -> set[str]:
        if context.window is None:  # no window to drive a modal loop (scripts, timers)
            return self.execute(context)
        if not self._start(context):
            return {"CANCELLED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        self._workspace = context.workspace
        wm.modal_handler_add(self)
        self._status(self._job.message)
        return {"RUNNING_MODAL"}

    def modal(self, context, event) -> set[str]:
        if event.type == "ESC" and event.value == "PRESS":
            self._job.cancel()
            return {"RUNNING_MODAL"}  # Esc was for us: do not also stop playback etc.
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        self._status(self._job.message)
        _redraw(context)
        # A cancelled job ends here at once even if its thread still waits (on an LLM's
        # reply, say): what it returns later is never applied.
        if not self._job.done and not self._job.cancelled:
            return {"PASS_THROUGH"}  # TIMER events of other operators must go on
        self._stop(context)
        return self._finish(context, self._job)

    def cancel(self, context) -> None:
        """Blender ends the modal loop itself (file load, window closed): stop the job."""
        if self._job is not None:
            self._job.cancel()
        self._stop(context)

    def _stop(self, context) -> None:
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        self._status(None)

    def _status(self, text) -> None:
        workspace = getattr(self, "_workspace", None)
        if workspace is not None:
            try:
                workspace.status_text_set(text)
            except ReferenceError:  # the workspace went away with a file load
                self._workspace = None

    def _finish(self, context, job: jobs.Job) -> set[str]:
        from ..runtime.model.sampling import Cancelled
        jobs.last_notices[:] = job.notices
        if job.cancelled or isinstance(job.error, Cancelled):
            self._say("WARNING", f"{job.label} cancelled; nothing was changed")
            return {"CANCELLED"}
        if job.error is not None:
            message = str(job.error) or type(job.error).__name__
            self._say("ERROR", f"{job.label} failed: {message}")
            return {"CANCELLED"}
        try:
            outcome = self._plan.apply(context, job.result)
            level, message = outcome if isinstance(outcome, tuple) else ({"INFO"}, outcome)
            if "WARNING" in level:   # what did not come out right stays in the panel too
                self._say("WARNING", message)
            else:
                self.report(*with_panel_warnings(level, message, jobs.last_notices))
        except UserError as error:
            jobs.last_notices[:] = job.notices
            self._say("ERROR", str(error))
            return {"CANCELLED"}
        except Exception as error:  # a bug, not bad input: the console gets the traceback
            traceback.print_exc()
            jobs.last_notices[:] = job.notices
            self._say("ERROR", f"{job.label} could not be applied ({error}); "
                      "the scene was left as it was")
            return {"CANCELLED"}
        return {"FINISHED"}


def with_panel_warnings(level: set[str], message: str, notices) -> tuple[set[str], str]:
    """An operator's report (``level``, ``message``) as a warning naming the warnings among
    the panel's ``notices`` ((level, line) pairs), if there are any: a result that left one
    (no reference close to a script: the model may not know the action) had the status bar
    and the Info log say plain success while only the panel warned."""
    if "WARNING" in level:
        return level, message
    return with_problems((level, message), [line[0].lower() + line[1:]
                                            for notice, line in notices if notice == "WARNING"])


def _redraw(context) -> None:
    screen = getattr(context, "screen", None)
    for area in (screen.areas if screen else ()):
        if area.type == "VIEW_3D":
            area.tag_redraw()


# --------------------------------------------------------------------------- generate
def action_stance(context, solve) -> np.ndarray | None:
    """How the feet stand in the target's current action (its first ``STANCE_SECONDS``;
    ``stance_pitch``), for a new action on it (``foot_pitch``); None when it has none or
    less than a second of keys; the stance an action made here remembers
    (``actions.remembered_stance``). A rig imported with its take (CMU's stands at 13° and
    26°, the motions at 40°) then gets a generated stance on its own feet, not on tiptoe."""
    from ..runtime.motion.foot_cleanup import motion_contacts
    from ..runtime.retarget.range_edit import rig_window
    from ..runtime.retarget.retarget import stance_pitch
    target = solve.target
    action = target.animation_data.action if target.animation_data else None
    if action is None:
        return None
    made_here, stance = actions.remembered_stance(action)
    if made_here:
        return stance
    low, high = actions.keyed_range(action)
    high = min(high, low + int(round(STANCE_SECONDS * solve.fps)))
    if high - low < solve.fps:
        return None
    frames = np.arange(low, high + 1)
    names = [solve.rest.names[b] for b in solve.joint_bones.values()]
    heads, _ = rig.evaluated_pose(context, target, names, frames, world=True)  # (F, K, 3)
    if not np.isfinite(heads).all():
        return None
    read = rig_window(heads, list(solve.joint_bones), frames, solve.fps, low, high)
    return stance_pitch(read.joints, motion_contacts(read.features))


def foot_pitch(take_stance, result, frames=slice(None)) -> np.ndarray | None:
    """``retarget(foot_pitch=...)``: the take's stance (``action_stance``, an edit's
    window; None: none) against the generated ``result``'s own on its model ``frames``
    (``foot_pitch_offsets``)."""
    from ..runtime.retarget.retarget import foot_pitch_offsets, stance_pitch
    if take_stance is None:
        return None
    return foot_pitch_offsets(take_stance, stance_pitch(result.joints[frames],
                                                        model_contacts(result)[frames]))


class AMD_OT_generate(_GenerationOperator, bpy.types.Operator):
    """Generate a new action on the target armature from the prompt, starting at the
    current frame (the armature's current action is kept)"""
    bl_idname = "amd.generate"
    bl_label = "Generate"

    def plan(self, context) -> Plan:
        request = _request(context)
        target = _target(context)
        solve = _solve_inputs(context, target)
        model = _model_paths(context)
        root_motion = context.scene.amd.root_motion
        start = context.scene.frame_current
        hint = _reference_hint(context, target)   # before the new action replaces the take
        stance = action_stance(context, solve)

        def work(job):
            from ..runtime.retarget.retarget import resample, retarget
            decided = _decided(job, request, model)
            pipeline = _loader(job, model.checkpoint, model.database, None)()
            result = pipeline.generate(decided, on_step=job.step)
            joints = resample(result.joints, FPS, solve.fps,
                              scene_frame_count(len(result.joints), solve.fps))
            return result, retarget(joints, solve.rest, solve.joint_bones,
                                    root_motion=root_motion, root_bone=solve.root_bone,
                                    floor=solve.floor, fps=solve.fps,
                                    foot_pitch=foot_pitch(stance, result),
                                    planted=feet_to_reach(
                                        result, model_times(len(joints), solve.fps)))

        def apply(context, output):
            result, retargeted = output
            solve.resolve(context)
            try:
                action = actions.write_new_action(context, solve, retargeted,
                                                  _action_name(request.prompt), start, stance)
            except ValueError as error:   # non-finite values: nothing was written
                raise UserError(str(error)) from None
            frames = len(retargeted.rotations)
            _remember_scripts(context, result, request, frames / solve.fps)
            outcome = _checked(context, solve, retargeted, start + np.arange(frames),
                               f"Generated {frames} frames ({frames / solve.fps:.1f} s) from "
                               f"{len(result.scripts)} script(s) onto {solve.target.name!r} as "
                               f"action {action.name!r}; {retargeted.carrier}{hint}"
                               + scene_grown(context.scene, start, start + frames - 1))
            actions.keep_in_file(action)          # last: a step that raised leaves it unkept
            return outcome
        return Plan("Generate", work, apply)


def scene_frame_count(model_frames: int, fps: float) -> int:
    """Scene frames for a motion of ``model_frames`` at the model's rate: as long in time
    (each frame a 1/fps slot), the last pose held where the rates do not divide. Joint
    resampling's default spans first to last frame, which came out 1-2 frames short of
    the Duration at 30 and 60 fps (178 for 3 s at 60; QA, session 25)."""
    return max(int(round(model_frames * fps / FPS)), 1)


def scene_grown(scene, first: int, last: int) -> str:
    """Grow ``scene``'s frame range to take in ``first..last``, and say so (empty: it
    already did): a Generate longer than the scene stopped playing at its end unsaid. No
    scene starts before frame 0 (a Prepend left before it is warned of by its caller)."""
    first = max(first, 0)
    said = []
    if first < scene.frame_start:
        said.append(f"start frame moved from {scene.frame_start} to {first}")
        scene.frame_start = first
    if last > scene.frame_end:
        said.append(f"end frame moved from {scene.frame_end} to {last}")
        scene.frame_end = last
    if not said:
        return ""
    preview = " (the preview range still limits playback)" if scene.use_preview_range else ""
    return f"; the scene's {' and '.join(said)} to play it all{preview}"


def model_times(frames: int, fps: float) -> np.ndarray:
    """The model frames (fractional) that ``resample(joints, FPS, fps)`` puts on each of
    ``frames`` scene frames."""
    from ..runtime.retarget.retarget import resample_times
    return resample_times(frames, FPS, fps)


def require_rigify_fk(solve: _Solve, target) -> None:
    """Edits read and write a Rigify rig's FK controls: refuse while any limb is in IK."""
    if solve.kind == "Rigify rig" and any(v != 1.0 for v in rig.rigify_switches(target).values()):
        raise UserError("Switch the Rigify rig's arms and legs to FK (IK_FK = 1) first: the "
                        "edit reads and writes the FK controls")


def feet_to_reach(result, times):
    """``retarget(planted=...)`` for a generation or an edit, at the model frames ``times``
    the joints were resampled at: where the foot clean-up ran (``result.foot_cleanup``),
    its planted foot joints, so the rig's legs reach the planted places with the rig's own
    leg lengths (``solve_legs``); where it did not (Plant Feet off, joint edits, Edit Upper
    Body) nothing is locked, but the legs still reach the generated feet where the model
    put them down (``motion_contacts``: sliding as the model made them). With directions
    only, the stance after "runs forward then stops" hovered 6-9 cm on the built-in
    character and on Bandai and CMU rigs from Blender's BVH importer, and a legs edit on
    CMU put the feet 10 cm into the take's floor. (Edit Upper Body writes no leg bone, so
    its legs stay as they are.)"""
    from ..runtime.retarget.retarget import planted_at
    return planted_at(model_contacts(result), times)


def edit_stance(remembered, take: np.ndarray, contacts: np.ndarray):
    """The take's stance for an edit: the one its action remembers (``remembered``, from
    ``actions.remembered_stance``), else measured on the window's joints ``take``."""
    from ..runtime.retarget.retarget import stance_pitch
    made_here, stance = remembered
    return stance if made_here else stance_pitch(take, contacts)


def model_contacts(result) -> np.ndarray:
    """(T, 4) bool: the generated result's planted foot joints on its model frames, the
    clean-up's where it ran, else where the model put them down (``motion_contacts``)."""
    from ..runtime.motion.foot_cleanup import motion_contacts
    report = getattr(result, "foot_cleanup", None)
    return motion_contacts(result.features) if report is None else report.planted


def with_problems(outcome, problems: list[str]):
    """``outcome`` (a message, or (level, message)) as a warning that also names
    ``problems`` (none: as it is)."""
    if not problems:
        return outcome
    level, message = outcome if isinstance(outcome, tuple) else ({"INFO"}, outcome)
    joiner = "; and " if "WARNING" in level else "; but "
    return {"WARNING"}, message + joiner + "; ".join(problems)


def pops_checked(context, solve: _Solve, outcome, frames, joints, kept_floor=None):
    """``outcome`` (``with_problems``), naming the bones of ``joints`` that pop between two
    of the scene ``frames`` as Blender plays them (``retarget.pop_problems``). An edit
    checks its whole written range and the kept frame on either side this way, joins
    included: the landing check leaves the joins out (they blend towards the kept keys on
    purpose), and a foot that flipped 100° at a join's last frame went unreported.
    ``kept_floor``: the world height of the kept animation's lowest foot around the range
    (``RigWindow.kept_floor``, read before the edit); a foot of ``frames`` going below it
    is named too (``retarget.sunk_feet_problems``: an in-between's join swung a foot 10 cm
    through a built-in walk's floor, session 23)."""
    from ..runtime.retarget.retarget import (pop_problems, sunk_feet_problems,
                                             world_units_per_metre)
    landed = rig.landed_joints(context, solve.target, solve.rest, solve.joint_bones, frames)
    problems = pop_problems(landed, solve.rest, solve.joint_bones, joints=joints, frames=frames)
    if kept_floor is not None:
        problems += sunk_feet_problems(landed, kept_floor, solve.joint_bones, frames,
                                       joints=joints, metre=world_units_per_metre(
                                           solve.rest, solve.joint_bones))
    return with_problems(outcome, problems)


def _checked(context, solve: _Solve, retargeted, frames, message: str, *, joints=None,
             floor=True, path=True, pops=True):
    """``message``, or a warning naming what did not land right: the written animation is
    played back by Blender and measured (``runtime.retarget.retarget.landing_problems``;
    ``pops`` False: not its pop check, which the caller makes over more frames)."""
    from ..runtime.retarget.retarget import landing_problems, world_units_per_metre
    landed = rig.landed_joints(context, solve.target, solve.rest, solve.joint_bones, frames)
    target = retargeted.target[:len(frames)]
    # Legs solved onto planted feet (retarget(planted=...)) leave the generated directions
    # on purpose, by as much as the model's leg lengths differ from the rig's on that
    # frame: their thigh, shin and foot are not checked there (every other bone and frame
    # is).
    solved = retargeted.legs_solved
    problems = landing_problems(landed, target, solve.rest, solve.joint_bones,
                                floor=solve.floor if floor else None, path=path, joints=joints,
                                legs_solved=None if solved is None else solved[:len(frames)],
                                frames=frames, foot_pitch=retargeted.foot_pitch, pops=pops,
                                metre=world_units_per_metre(solve.rest, solve.joint_bones))
    return with_problems(message, problems)


# --------------------------------------------------------------------------- editing
def _edit_range(context, target) -> tuple[int, int, int, int]:
    """First and last scene frame (inclusive) to regenerate, and the action's keyed range."""
    settings, scene = context.scene.amd, context.scene
    action = target.animation_data.action if target.animation_data else None
    if action is None:
        raise UserError(f"{target.name!r} has no action to edit; Generate one first")
    if settings.range_source == "PREVIEW":
        if not scene.use_preview_range:
            raise UserError("Set a preview range on the timeline (or choose Range: Selected Keys)")
        first, last = scene.frame_preview_start, scene.frame_preview_end
    else:
        points = [k for fc in (keyframes.fcurves_for(action, target) or ())
                  for k in fc.keyframe_points]
        selected = sorted({k.co[0] for k in points if k.select_control_point})
        if len(selected) < 2:
            raise UserError("Select at least two keyframes: the range lies between the first "
                            "and the last")
        if len(selected) > 2 and all(k.select_control_point for k in points):
            # Blender's BVH import leaves every key selected: the "range" would be the take.
            raise UserError("Every key of the action is selected: select the keys the range "
                            "lies between (or choose Range: Preview)")
        first, last = int(round(selected[0])) + 1, int(round(selected[-1])) - 1
    if first > last:
        raise UserError(f"The range {first}..{last} is inverted or empty")
    if last - first + 1 < MIN_EDIT_FRAMES:
        raise UserError(f"The range {first}..{last} holds {last - first + 1} frame; choose at "
                        f"least {MIN_EDIT_FRAMES} (a preview range set end before start "
                        "becomes one frame)")
    low, high = actions.keyed_range(action)
    if first <= low or last >= high:
        raise UserError(f"The range {first}..{last} must lie inside the action's keys "
                        f"({low}..{high}) with animation on both sides to join")
    return first, last, low, high


def model_window(model) -> int:
    """The loaded model's window in frames (its config's ``max_frames``), read without torch."""
    from ..runtime.model.config import model_config
    try:
        return model_config(model.checkpoint).max_frames
    except (OSError, ValueError) as error:
        raise UserError(f"Cannot read the AMD model at {model.checkpoint}: {error}") from None


def _read_window(context, solve: _Solve, first: int, last: int, low: int, high: int,
                 max_frames: int):
    """The rig's own animation around the range as the model's features
    (``runtime.retarget.range_edit``), the bones' orientations to keep their twist, and
    the unmapped bones' relations to keep as the take has them (``held_relations``)."""
    from ..runtime.retarget.range_edit import rig_window, window_frames
    from ..runtime.retarget.retarget import held_bones, held_relations
    try:
        window = window_frames(first, last, low, high, solve.fps, CONTEXT_SECONDS, max_frames)
    except ValueError as error:
        raise UserError(str(error)) from None
    mapped = len(solve.joint_bones)
    bone_names = [solve.rest.names[b] for b in solve.joint_bones.values()]
    read_names = bone_names + [solve.rest.names[b] for b in held_bones(solve.rest,
                                                                        solve.joint_bones)]
    heads, orientations = rig.evaluated_pose(context, solve.target, read_names, window,
                                             world=True)                     # (F, K, 3)
    if not np.isfinite(heads).all() or not np.isfinite(orientations).all():
        rest = solve.rest
        bad = {bone_names[k] for k in np.nonzero(~np.isfinite(orientations).all(axis=(0, 2, 3))
                                                 | ~np.isfinite(heads).all(axis=(0, 2)))[0]}
        # Name where it starts: the bones below a broken one break with it.
        first_bad = sorted(b for b in bad if _mapped_ancestor(rest, b, bad) is None)
        raise UserError(f"The action of {solve.target.name!r} has non-finite values: "
                        f"{', '.join(first_bad)} (and the bones below); fix or regenerate it "
                        "first")
    # The new bones keep the twist the animation has (continuity into the kept keys).
    guides = {b: orientations[:, k] for k, b in enumerate(solve.joint_bones.values())}
    held = held_relations(solve.rest, solve.joint_bones, read_names, orientations)
    return (rig_window(heads[:, :mapped], list(solve.joint_bones), window, solve.fps, first,
                       last), guides, held)


def _mapped_ancestor(rest, name: str, among: set[str]):
    """The nearest ancestor of bone ``name`` that is in ``among`` (None if none)."""
    p = rest.parents[rest.index(name)]
    while p >= 0 and rest.names[p] not in among:
        p = rest.parents[p]
    return rest.names[p] if p >= 0 else None


def _edit_plan(context, label: str, upper_body: bool, joints=None) -> Plan:
    """In-between (``upper_body`` False), Edit Upper Body, or, with ``joints`` (indices,
    ``runtime.model.joint_groups``), an edit of those joints only."""
    from ..runtime.model.joint_groups import edits_root, joints_of
    request = _request(context)
    edited = (tuple(joints) if joints is not None
              else joints_of(["upper_body" if upper_body else "whole_body"]))
    custom = joints is not None
    target = _target(context)
    solve = _solve_inputs(context, target, for_edit=True)
    require_rigify_fk(solve, target)
    model = _model_paths(context)
    first, last, low, high = _edit_range(context, target)
    read, guides, held = _read_window(context, solve, first, last, low, high,
                                      model_window(model))
    window, features, start, end = read.frames, read.features, read.start, read.end
    written_joints = [j for j in solve.joint_bones if j in edited]
    if not written_joints:
        raise UserError(f"None of the joints to edit has a bone on {target.name!r}")
    written = {solve.joint_bones[j] for j in written_joints}
    if edits_root(edited):   # a connected hips bone's path is written on the bone that carries it
        from ..runtime.retarget.retarget import root_carrier
        carrier = root_carrier(solve.rest, solve.joint_bones[PELVIS])
        written |= {carrier} if carrier >= 0 else set()
    written = sorted(written)
    written_names = [solve.rest.names[b] for b in written]
    border = rig.evaluated_basis(context, target, written_names,
                                 [max(first - 2, low), first - 1, last + 1, min(last + 2, high)])
    remembered = actions.remembered_stance(actions.current_action(target)[0])
    eulers = rig.evaluated_eulers(context, target, written_names, first - 1)

    def work(job):
        from ..runtime.motion.foot_cleanup import motion_contacts
        from ..runtime.retarget.range_edit import legs_joined_to_the_rig, position_join
        from ..runtime.retarget.retarget import OBJECT, fit_take_placement, resample, retarget
        decided = _decided(job, request, model)
        pipeline = _loader(job, model.checkpoint, model.database, None)()
        if custom:
            result = pipeline.edit_joints(features, start, end, edited, decided,
                                          on_step=job.step)
        else:
            edit = pipeline.edit_upper_body if upper_body else pipeline.inbetween
            result = edit(features, start, end, decided, on_step=job.step)
        contacts = motion_contacts(read.features)
        placement = fit_take_placement(read.canonical, read.joints, contacts)
        joints = resample(placement(result.joints), FPS, solve.fps, len(window))
        reach = resample(placement.reach(result.joints), FPS, solve.fps, len(window))
        # The new joints start where the window's kept ones continue (the network's first
        # and last new frames need not; positions keep the feet out of the floor there,
        # and the rotation joins below blend what is left).
        borders = (int(np.searchsorted(window, first)), int(np.searchsorted(window, last)),
                   int(round(JOIN_SECONDS * solve.fps)))
        joints = joints + position_join(joints, joints, *borders)
        reach = reach + position_join(reach, reach, *borders)
        # Only the range is generated (and written): the legs are solved there only.
        planted = feet_to_reach(result, model_times(len(window), solve.fps)) * (
            (window >= first) & (window <= last))[:, None]
        reach, _ = placement.on_the_floor(reach, planted, written_joints)
        pitch = foot_pitch(edit_stance(remembered, read.joints, contacts), result,
                           slice(start, end))

        def solved(joints, reach, planted):
            return retarget(joints, solve.rest, solve.joint_bones, in_rig_space=True,
                            guides=guides, planted=planted, reach=reach, held=held,
                            kept_floor=read.kept_floor, foot_pitch=pitch, fps=solve.fps)
        retargeted = solved(joints, reach, planted)
        legs = set(LOWER_BODY_JOINTS) & set(solve.joint_bones)
        joinable = {PELVIS, *CONTACT_JOINTS} <= set(solve.joint_bones)   # else nothing to join
        if joinable and legs <= set(written_joints) and OBJECT not in retargeted.moved:
            # The hips and feet join the rig's own kept ones in position (the model's
            # reproduction of the kept frames stands a few cm off them), then the rest.
            # Only where every leg bone is written: the second pass solves them all.
            bones = [solve.joint_bones[j] for j in read.mapped]
            landed = solve.rest.to_world(retargeted.heads[:, bones])
            dropped = (np.zeros(len(window)) if retargeted.hips_drop is None
                       else retargeted.hips_drop)
            retargeted = solved(*legs_joined_to_the_rig(read, landed, dropped, joints, reach,
                                                        planted, *borders))
        return result, retargeted

    def apply(context, output):
        result, retargeted = output
        from ..runtime.retarget.range_edit import join_borders
        target = solve.resolve(context)
        previous = actions.current_action(target)
        action = previous[0]
        copy = action.copy()
        actions.name_edited_copy(copy, action, label)
        try:
            with actions.put_back_on_error(target, previous, copy):
                keyframes.assign_action(target, copy, slot=actions.same_slot(copy, previous[1]))
                # Only the range is written, so only the range is solved (the context
                # frames were the model's to see).
                inside = (window >= first) & (window <= last)
                frames = window[inside].astype(np.float64)
                in_range = replace(retargeted, rotations=retargeted.rotations[inside],
                                   locations=retargeted.locations[inside],
                                   world=retargeted.world[inside], heads=retargeted.heads[inside])
                quats, locs = actions.channel_values(context, solve, in_range, written, frames)
                quats, locs = join_borders(window[inside], first, last, quats, locs, border,
                                           int(round(JOIN_SECONDS * solve.fps)))
                # Keys far apart around the range would interpolate into the new ones.
                channels, holds = keyframes.held_around(copy, target, rig.channels_for(
                    target, solve.rest, written, frames, quats, locs, retargeted.moved,
                    previous_eulers=eulers), first, last)
                keyframes.write_channels(copy, target, channels)
        except ValueError as error:   # non-finite values: nothing is written
            raise UserError(f"{label} cannot retarget onto {target.name!r}: {error}") from None
        actions.keep_previous(action)
        _remember_scripts(context, result, request, (last - first + 1) / solve.fps)
        message = (f"{label}: frames {first}..{last} of {target.name!r} regenerated into action "
                   f"{copy.name!r} ({len(written)} bones; the original action is kept)"
                   + _held_note(holds))
        # The joins blend towards the kept keys by design: check the frames between them,
        # and for pops the whole range and the kept frame on either side, its feet against
        # the kept animation's floor.
        span = int(round(JOIN_SECONDS * solve.fps))
        message = with_problems(message, short_range_problems(last - first + 1, span))
        core = np.nonzero(inside & (window >= first + span) & (window <= last - span))[0]
        if len(core):
            checked = replace(retargeted, target=retargeted.target[core],
                              legs_solved=None if retargeted.legs_solved is None
                              else retargeted.legs_solved[core])
            message = _checked(context, solve, checked, window[core], message, floor=False,
                               path=edits_root(edited), joints=written_joints, pops=False)
        outcome = pops_checked(context, solve, message, np.arange(max(first - 1, low),
                                                                  min(last + 1, high) + 1),
                               written_joints, kept_floor=read.kept_floor)
        actions.keep_in_file(copy)                # last: a step that raised leaves it unkept
        return outcome
    return Plan(label, work, apply)


def short_range_problems(frames: int, span: int) -> list[str]:
    """In words, that an edited range of ``frames`` is no longer than its two joins of
    ``span`` frames each: they then blend every frame towards the kept animation, so the
    prompt hardly shows (a built-in walk's 5-frame in-betweens came out the same for
    "walks", "jumps" and "waves"), and they can jerk the feet (the left foot's
    acceleration 30.6 cm/frame² on one, the walk's own at most 7.6; QA, session 26)."""
    if frames > 2 * span:
        return []
    return [f"the range's {frames} frames are no more than its two joins' {2 * span} "
            f"({JOIN_SECONDS:g} s each), which blend every frame, so the prompt hardly shows "
            f"and the joins may jerk: a range of {2 * span + 1} frames or more gives the model "
            f"room"]


def _held_note(held: list[tuple[int, int]]) -> str:
    """What an edit says of the kept frames it keyed to hold (``keyframes.held_around``)."""
    if not held:
        return ""
    spans = ", ".join(f"{a}..{b}" if b > a else f"{a}" for a, b in _merged(held))
    return (f"; frames {spans} between the range and the keys around it were keyed as they "
            "played, so they play as before")


def _merged(spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Overlapping or touching (first, last) spans as one each, in order."""
    out: list[list[int]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1] + 1:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


class AMD_OT_inbetween(_GenerationOperator, bpy.types.Operator):
    """Regenerate the selected frame range of the target's action from the prompt; keys
    outside the range are kept exactly (the result is a copy of the action)"""
    bl_idname = "amd.inbetween"
    bl_label = "In-between"

    def plan(self, context) -> Plan:
        return _edit_plan(context, "In-between", upper_body=False)


class AMD_OT_edit_upper_body(_GenerationOperator, bpy.types.Operator):
    """Regenerate the upper body on the selected frame range from the prompt; the lower
    body keeps its animation exactly (the result is a copy of the action)"""
    bl_idname = "amd.edit_upper_body"
    bl_label = "Edit Upper Body"

    def plan(self, context) -> Plan:
        return _edit_plan(context, "Upper Body", upper_body=True)


# --------------------------------------------------------------------------- small ones
class AMD_OT_cancel(bpy.types.Operator):
    """Stop the running generation; nothing is changed"""
    bl_idname = "amd.cancel"
    bl_label = "Cancel"

    @classmethod
    def poll(cls, context) -> bool:
        if jobs.current() is None:
            cls.poll_message_set("Nothing is running")
            return False
        return True

    def execute(self, context) -> set[str]:
        jobs.cancel_current()
        return {"FINISHED"}


class AMD_OT_decompose(_GenerationOperator, bpy.types.Operator):
    """Split the prompt into anatomical scripts (editable below) and look up the reference
    motion for each"""
    bl_idname = "amd.decompose"
    bl_label = "Decompose"
    needs_object_or_pose_mode = False  # it changes no object

    def plan(self, context) -> Plan:
        # the prompt itself, not the scripts the animator edited from the last one
        request = replace(_request(context), scripts=None)
        model = _model_paths(context)

        def work(job):
            job.say("Decompose: splitting the prompt…")
            scripts = list(_decided(job, request, model).scripts)
            job.fraction = 0.3
            pipeline = _loader(job, model.checkpoint, model.database, None)()
            job.say("Decompose: looking up the reference motions…")
            job.fraction = 0.7
            hits = pipeline.database.query(scripts) if pipeline.database is not None else []
            return scripts, [top[0] for top in hits]

        def apply(context, output):
            scripts, hits = output
            settings = context.scene.amd
            settings.scripts.clear()
            for text in scripts:
                settings.scripts.add().text = text
            _show_references(settings, hits)
            settings.use_scripts = True
            from ..runtime.data.captions import SCRIPT_SEPARATOR
            from .script_timing import set_equal_shares
            set_equal_shares(settings)
            return f"{len(scripts)} script(s): " + SCRIPT_SEPARATOR.join(scripts)
        return Plan("Decompose", work, apply)


class AMD_OT_known_actions(bpy.types.Operator):
    """List the actions the retrieval database holds: prompts made of these find close
    reference motions"""
    bl_idname = "amd.known_actions"
    bl_label = "Known Actions"

    _actions: list[str] = []

    @classmethod
    def poll(cls, context) -> bool:
        if reason := _missing_dependencies():
            cls.poll_message_set(reason)
            return False
        if preferences.database_path(context) is None:
            cls.poll_message_set("The retrieval database is switched off in the preferences")
            return False
        return True

    def _load(self, context) -> bool:
        from ..runtime.retrieval.database import MotionDatabase
        folder = preferences.database_path(context)
        try:
            self._actions = MotionDatabase.load(folder).known_actions()
        except (OSError, ValueError) as error:
            self.report({"ERROR"}, f"Cannot read the database at {folder}: {error}")
            return False
        return True

    def execute(self, context) -> set[str]:
        if not self._load(context):
            return {"CANCELLED"}
        self.report({"INFO"}, f"{len(self._actions)} known actions: " + "; ".join(self._actions))
        return {"FINISHED"}

    def invoke(self, context, _event) -> set[str]:
        if not self._load(context):
            return {"CANCELLED"}
        return context.window_manager.invoke_popup(self, width=520)

    def draw(self, _context) -> None:
        layout = self.layout
        layout.label(text=f"{len(self._actions)} actions the database holds (most examples "
                     "first)", icon="ARMATURE_DATA")
        columns = layout.grid_flow(columns=2, even_columns=True)
        for action in self._actions:
            columns.label(text=action)


def _reference_hint(context, target) -> str:
    """Advice when the rest pose is the reference but the take stands otherwise."""
    if target.amd.reference_pose != "REST":
        return ""
    frame = target.amd.reference_frame
    tilted = rig.tilted_from_rest(target, frame, context.scene)
    if tilted is None:
        return ""
    bone, degrees = tilted
    return (f"; {bone!r} at frame {frame} is tilted {degrees:.0f}° from the rest pose, which "
            "the bones outside the map would keep: Reference Pose 'Pose at Frame' keeps the "
            "take's stance")


def say(operator, level: str, line: str) -> None:
    """An immediate operator's report, and the panel's notices replaced by it: what the
    panel said before (a Generate that had no target, a refused Variations) no longer
    holds."""
    operator.report({level}, line)
    jobs.last_notices[:] = [(level, line)]


class AMD_OT_detect_bones(bpy.types.Operator):
    """Fill the target's bone map from its bone names (editable afterwards)"""
    bl_idname = "amd.detect_bones"
    bl_label = "Detect Bones"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context) -> set[str]:
        try:
            target = _target(context)
        except UserError as error:
            say(self, "ERROR", str(error))
            return {"CANCELLED"}
        detected = rig.detect(target)
        rig.store_bone_map(target, detected)
        missing = rig.check_bone_map(target, detected.bones)
        from ..runtime.motion.skeleton import HUMANML3D
        unmapped = [j for j in HUMANML3D.names if j not in detected.bones]
        say(self, "WARNING" if missing else "INFO",
            f"{target.name!r}: {detected.kind}, {len(detected.bones)} of 22 "
            "joints mapped" + ("; " + "; ".join(missing) if missing else "")
            + (f" ({', '.join(unmapped)} follow{'s' if len(unmapped) == 1 else ''} "
               "their parent joint)"
               if unmapped and not missing else "") + _reference_hint(context, target))
        return {"FINISHED"}


class AMD_OT_script_add(bpy.types.Operator):
    """Add an anatomical script"""
    bl_idname = "amd.script_add"
    bl_label = "Add Script"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context) -> set[str]:
        settings = context.scene.amd
        settings.scripts.add().text = "a person waves with the right hand"
        settings.scripts_index = len(settings.scripts) - 1
        settings.use_scripts = True
        from .script_timing import set_equal_shares
        set_equal_shares(settings)
        return {"FINISHED"}


class AMD_OT_script_remove(bpy.types.Operator):
    """Remove the selected script"""
    bl_idname = "amd.script_remove"
    bl_label = "Remove Script"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context) -> bool:
        return len(context.scene.amd.scripts) > 0

    def execute(self, context) -> set[str]:
        settings = context.scene.amd
        settings.scripts.remove(settings.scripts_index)
        settings.scripts_index = max(0, min(settings.scripts_index, len(settings.scripts) - 1))
        from .script_timing import set_equal_shares
        set_equal_shares(settings)
        return {"FINISHED"}


classes = (AMD_OT_generate, AMD_OT_inbetween, AMD_OT_edit_upper_body, AMD_OT_cancel,
           AMD_OT_decompose, AMD_OT_known_actions, AMD_OT_detect_bones, AMD_OT_script_add,
           AMD_OT_script_remove)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


@bpy.app.handlers.persistent
def _cancel_on_data_change(*_args) -> None:
    """A file load, undo or redo replaces the data a running job was read from."""
    jobs.cancel_current()


@bpy.app.handlers.persistent
def _forget_notices(*_args) -> None:
    """Another file: the panel's notices were about the one before."""
    jobs.last_notices.clear()


_HANDLERS = ("load_pre", "undo_pre", "redo_pre")


def register() -> None:
    _register_classes()
    for name in _HANDLERS:
        getattr(bpy.app.handlers, name).append(_cancel_on_data_change)
    bpy.app.handlers.load_post.append(_forget_notices)


def unregister() -> None:
    for name in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if _cancel_on_data_change in handlers:
            handlers.remove(_cancel_on_data_change)
    if _forget_notices in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_forget_notices)
    jobs.cancel_current()
    job = jobs.current()
    if job is not None:
        job.wait(5.0)
    jobs.forget_pipelines()
    _unregister_classes()
