"""The main job: build the extension, install it into a headless Blender, generate one
prompt onto the add-on's own armature and onto a Rigify rig, save a .blend and render a
preview a person can look at.

    python scripts/blender_demo.py ["a prompt"] [--seconds 6] [--steps 50] [--out build/demo]

Everything runs on the shipped default model; nothing is downloaded. Blender's user
folders go to ``<out>/blender-user`` so the job never touches a real Blender set-up.
"""
from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULE = "bl_ext.user_default.amd_blender"
DEFAULT_PROMPT = "a person walks forward, then waves with the right hand"


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("prompt", nargs="?", default=DEFAULT_PROMPT)
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--steps", type=int, default=50, help="denoising steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "demo")
    parser.add_argument("--every", type=int, default=6, help="render every n-th frame")
    return parser.parse_args()


def build_and_install(bpy, out: Path) -> Path:
    cli = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core/bl_pkg/cli/blender_ext.py"
    for old in out.glob("amd_blender-*.zip"):
        old.unlink()
    subprocess.run([sys.executable, str(cli), "build", "--source-dir", str(ROOT),
                    "--output-dir", str(out)], check=True, capture_output=True, text=True)
    package = next(out.glob("amd_blender-*.zip"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.extensions.package_install_files(filepath=str(package), repo="user_default",
                                                      enable_on_install=True)
    if result != {"FINISHED"}:
        raise SystemExit(f"installing {package} failed: {result}")
    return package


def rigify_rig(bpy, x: float):
    import addon_utils
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    metarig = bpy.context.object
    bpy.ops.pose.rigify_generate()
    rig = bpy.context.view_layer.objects.active
    rig.location.x = x
    metarig.hide_set(True)
    metarig.hide_render = True
    skin_deform_bones(bpy, rig)
    return rig


def skin_deform_bones(bpy, rig) -> None:
    """A rigid capsule body on the rig's deforming bones, so the render shows it move."""
    import bmesh
    from mathutils import Matrix, Vector
    mesh = bpy.data.meshes.new(rig.name + " Body")
    body = bpy.data.objects.new(rig.name + " Body", mesh)
    bpy.context.scene.collection.objects.link(body)
    bm = bmesh.new()
    deform = [b for b in rig.data.bones if b.use_deform and b.length > 0.02
              and not b.name.startswith(("DEF-breast", "DEF-pelvis", "DEF-f_", "DEF-thumb",
                                         "DEF-palm"))]
    groups = {}
    layer = bm.verts.layers.deform.verify()
    for bone in deform:
        radius = min(0.06, max(0.018, bone.length * 0.22))
        head, tail = Vector(bone.head_local), Vector(bone.tail_local)
        axis = (tail - head)
        rotation = Vector((0, 0, 1)).rotation_difference(axis.normalized()).to_matrix().to_4x4()
        placed = Matrix.Translation((head + tail) / 2) @ rotation
        made = bmesh.ops.create_cone(bm, cap_ends=True, segments=10, radius1=radius,
                                     radius2=radius * 0.8, depth=axis.length, matrix=placed)
        index = groups.setdefault(bone.name, len(groups))
        for vert in made["verts"]:
            vert[layer][index] = 1.0
    bm.to_mesh(mesh)
    bm.free()
    for name in groups:
        body.vertex_groups.new(name=name)
    body.parent = rig
    body.matrix_parent_inverse = rig.matrix_world.inverted()
    body.modifiers.new("Armature", "ARMATURE").object = rig


def generate(bpy, target, args) -> tuple[str, float]:
    settings = bpy.context.scene.amd
    settings.prompt, settings.seconds, settings.steps, settings.seed = (
        args.prompt, args.seconds, args.steps, args.seed)
    settings.target = target
    bpy.context.scene.frame_set(1)
    started = time.perf_counter()
    result = bpy.ops.amd.generate()
    if result != {"FINISHED"}:
        raise SystemExit(f"generating onto {target.name} failed: {result}")
    return target.animation_data.action.name, time.perf_counter() - started


def stage(bpy, frames: int) -> None:
    from mathutils import Vector
    scene = bpy.context.scene
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    # Three-quarter view from the front: the characters walk towards -Y (HumanML3D's +Z).
    camera.location = (7.0, -11.0, 2.4)
    camera.rotation_euler = (Vector((0.0, -2.0, 0.9)) - camera.location).to_track_quat("-Z", "Y").to_euler()
    camera.data.lens = 50
    scene.camera = camera
    floor = bpy.data.objects.new("Floor", bpy.data.meshes.new("Floor"))
    floor.data.from_pydata([(-8, -8, 0), (8, -8, 0), (8, 8, 0), (-8, 8, 0)], [], [(0, 1, 2, 3)])
    scene.collection.objects.link(floor)
    scene.frame_start, scene.frame_end = 1, frames
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = 640, 360
    scene.display.shading.light = "STUDIO"
    scene.display.shading.show_shadows = True
    scene.display.shading.show_cavity = True


def render(bpy, out: Path, every: int) -> list[Path]:
    scene = bpy.context.scene
    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    for old in frames_dir.glob("*.png"):
        old.unlink()
    written = []
    for frame in range(scene.frame_start, scene.frame_end + 1, every):
        scene.frame_set(frame)
        scene.render.filepath = str(frames_dir / f"frame_{frame:04d}.png")
        bpy.ops.render.render(write_still=True)
        written.append(Path(scene.render.filepath))
    return written


def contact_sheet(frames: list[Path], path: Path, columns: int = 5) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = (len(frames) + columns - 1) // columns
    figure, axes = plt.subplots(rows, columns, figsize=(columns * 3.2, rows * 1.9))
    for axis in axes.ravel():
        axis.axis("off")
    for axis, frame in zip(axes.ravel(), frames):
        axis.imshow(plt.imread(frame))
        axis.set_title(frame.stem.replace("frame_", "frame "), fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main() -> None:
    args = parse_args()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    os.environ["BLENDER_USER_RESOURCES"] = str(out / "blender-user")
    import bpy
    started = time.perf_counter()
    package = build_and_install(bpy, out)
    print(f"built and installed {package.name}")
    bpy.ops.amd.create_armature()
    builtin = bpy.context.scene.amd.target
    builtin.location.x = -1.2
    rig = rigify_rig(bpy, 1.2)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    for target in (builtin, rig):
        action, seconds = generate(bpy, target, args)
        print(f"{target.name}: action {action!r} in {seconds:.1f} s")
    scripts = [s.text for s in bpy.context.scene.amd.scripts]
    print(f"scripts: {' | '.join(scripts)}")
    stage(bpy, int(round(args.seconds * fps)))
    blend = out / "amd_demo.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    print(f"saved {blend}")
    frames = render(bpy, out, args.every)
    sheet = out / "preview.png"
    contact_sheet(frames, sheet)
    print(f"rendered {len(frames)} frames into {frames[0].parent}; contact sheet {sheet}")
    print(f"main job done in {time.perf_counter() - started:.0f} s")
    importlib.import_module("addon_utils").disable(MODULE, default_set=True)


if __name__ == "__main__":
    main()
