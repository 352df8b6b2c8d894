"""BVH motion capture files: read any skeleton, forward kinematics, write.

A small numpy parser rather than a library: the maintained option on PyPI (``bvhio``)
walks a Python object per joint per frame and needs PyGLM, which makes forward kinematics
over thousands of clips slow; the older ``bvh`` package (2017) is unmaintained and does no
kinematics. This one vectorises over frames and accepts what our sources need: position
channels on any joint (Bandai-Namco's rig has six channels everywhere), any Euler order
per joint, and End Sites.

Conventions (the ones Blender's importer and the common exporters use): a joint's
translation is its position channels where it has them (they replace the OFFSET axis by
axis) and its OFFSET otherwise; rotation channels are intrinsic Euler angles in degrees
applied in the listed order, ``R = R_1 R_2 R_3``; column vectors, ``p_child = p_parent +
R_parent_global @ t_child``.
"""
from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

_AXES = {"X": 0, "Y": 1, "Z": 2}


class BvhError(ValueError):
    """A BVH file that cannot be read; the message names the file and the problem."""


@dataclass
class BvhJoint:
    name: str
    parent: int
    offset: np.ndarray                      # (3,)
    channels: tuple[str, ...]
    end_site: np.ndarray | None = None      # (3,) offset of the End Site, if any


@dataclass
class Bvh:
    joints: list[BvhJoint]
    frame_time: float
    motion: np.ndarray                      # (F, C) channel values in file order
    channel_start: list[int] = field(default_factory=list)

    def __post_init__(self):
        if not self.channel_start:
            starts, n = [], 0
            for joint in self.joints:
                starts.append(n)
                n += len(joint.channels)
            self.channel_start = starts

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def num_frames(self) -> int:
        return len(self.motion)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def channel_values(self, index: int) -> np.ndarray:
        start = self.channel_start[index]
        return self.motion[:, start:start + len(self.joints[index].channels)]

    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint local translations (F, J, 3) and rotation matrices (F, J, 3, 3)."""
        frames, count = self.num_frames, len(self.joints)
        translations = np.empty((frames, count, 3))
        rotations = np.empty((frames, count, 3, 3))
        for j, joint in enumerate(self.joints):
            values = self.channel_values(j)
            translations[:, j] = joint.offset
            order, angles = "", []
            for k, channel in enumerate(joint.channels):
                axis, kind = channel[0].upper(), channel[1:].lower()
                if kind == "position":
                    translations[:, j, _AXES[axis]] = values[:, k]
                else:
                    order += axis
                    angles.append(values[:, k])
            if order:
                rot = Rotation.from_euler(order, np.stack(angles, axis=-1), degrees=True)
                rotations[:, j] = rot.as_matrix()
            else:
                rotations[:, j] = np.eye(3)
        return translations, rotations

    def forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """World joint positions (F, J, 3) in file units and world rotations (F, J, 3, 3)."""
        translations, rotations = self.local_transforms()
        positions = np.empty_like(translations)
        world = np.empty_like(rotations)
        for j, joint in enumerate(self.joints):
            if joint.parent < 0:
                positions[:, j] = translations[:, j]
                world[:, j] = rotations[:, j]
            else:
                p = joint.parent
                positions[:, j] = positions[:, p] + np.einsum("fab,fb->fa", world[:, p],
                                                              translations[:, j])
                world[:, j] = world[:, p] @ rotations[:, j]
        return positions, world


def read_bvh(path: str | Path) -> Bvh:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as error:
        raise BvhError(f"{path}: cannot read ({error.strerror})") from None
    try:
        return parse_bvh(text)
    except BvhError as error:
        raise BvhError(f"{path}: {error}") from None


def parse_bvh(text: str) -> Bvh:
    split = re.search(r"^\s*MOTION\s*$", text, flags=re.MULTILINE)
    if not text.lstrip().upper().startswith("HIERARCHY") or split is None:
        raise BvhError("not a BVH file (needs HIERARCHY and MOTION sections)")
    joints = _parse_hierarchy(text[:split.start()].split())
    header = re.match(r"\s*MOTION\s+Frames:\s*(\d+)\s+Frame\s+Time:\s*([0-9.eE+-]+)\s*",
                      text[split.start():])
    if header is None:
        raise BvhError("MOTION section lacks 'Frames:' and 'Frame Time:'")
    frames, frame_time = int(header.group(1)), float(header.group(2))
    if frame_time <= 0:
        raise BvhError(f"Frame Time must be positive, got {frame_time}")
    body = text[split.start() + header.end():]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        values = np.fromstring(body, sep=" ")
    channels = sum(len(j.channels) for j in joints)
    if channels == 0 or values.size < frames * channels:
        raise BvhError(f"expected {frames} frames of {channels} channels, "
                       f"found {values.size} numbers")
    return Bvh(joints, frame_time, values[:frames * channels].reshape(frames, channels))


def _parse_hierarchy(tokens: list[str]) -> list[BvhJoint]:
    joints: list[BvhJoint] = []
    stack: list[int] = []
    pending_end = False
    i = 1  # after HIERARCHY
    try:
        while i < len(tokens):
            token = tokens[i]
            if token in ("ROOT", "JOINT"):
                parent = stack[-1] if stack else -1
                joints.append(BvhJoint(tokens[i + 1], parent, np.zeros(3), ()))
                i += 2
            elif token == "End":
                pending_end = True
                i += 2
            elif token == "{":
                stack.append(-2 if pending_end else len(joints) - 1)
                pending_end = False
                i += 1
            elif token == "}":
                stack.pop()
                i += 1
            elif token == "OFFSET":
                offset = np.array([float(v) for v in tokens[i + 1:i + 4]])
                if stack[-1] == -2:
                    owner = next(k for k in reversed(stack[:-1]) if k >= 0)
                    joints[owner].end_site = offset
                else:
                    joints[stack[-1]].offset = offset
                i += 4
            elif token == "CHANNELS":
                count = int(tokens[i + 1])
                channels = tuple(tokens[i + 2:i + 2 + count])
                for channel in channels:
                    if channel[0].upper() not in _AXES or channel[1:].lower() not in (
                            "position", "rotation"):
                        raise BvhError(f"unknown channel {channel!r}")
                joints[stack[-1]].channels = channels
                i += 2 + count
            else:
                raise BvhError(f"unexpected token {token!r} in HIERARCHY")
    except (IndexError, StopIteration):
        raise BvhError("HIERARCHY is truncated or its braces do not match") from None
    except ValueError as error:
        if isinstance(error, BvhError):
            raise
        raise BvhError(f"bad number in HIERARCHY ({error})") from None
    if not joints:
        raise BvhError("HIERARCHY has no joints")
    # Nested ROOT/JOINT stacks store parent joints; End Site markers (-2) never own joints.
    for joint in joints:
        if joint.parent == -2:
            raise BvhError(f"joint {joint.name!r} is inside an End Site")
    return joints


def write_bvh(path: str | Path, *, names: list[str], parents: list[int], offsets: np.ndarray,
              root_positions: np.ndarray, rotations: np.ndarray, frame_time: float,
              end_sites: dict[int, np.ndarray] | None = None, order: str = "ZXY") -> None:
    """Write a rotation-driven BVH: position channels on the root only.

    offsets (J, 3) rest offsets in file units, root_positions (F, 3), rotations (F, J, 3, 3)
    local rotation matrices. Parents must come before children.
    """
    end_sites = end_sites or {}
    count = len(names)
    children: list[list[int]] = [[] for _ in range(count)]
    for j, p in enumerate(parents):
        if p >= 0:
            if p >= j:
                raise ValueError("parents must precede their children")
            children[p].append(j)
    lines = ["HIERARCHY"]
    rot_channels = " ".join(f"{axis}rotation" for axis in order)

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        keyword = "ROOT" if parents[j] < 0 else "JOINT"
        lines.append(f"{pad}{keyword} {names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {' '.join(f'{v:.6f}' for v in offsets[j])}")
        if parents[j] < 0:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rot_channels}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            tip = end_sites.get(j, np.zeros(3))
            lines.append(f"{pad}\tEnd Site")
            lines.append(f"{pad}\t{{")
            lines.append(f"{pad}\t\tOFFSET {' '.join(f'{v:.6f}' for v in tip)}")
            lines.append(f"{pad}\t}}")
        lines.append(f"{pad}}}")

    for root in (j for j in range(count) if parents[j] < 0):
        emit(root, 0)
    frames = len(root_positions)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: the angles stay valid
        euler = Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_euler(order, degrees=True)
    euler = euler.reshape(frames, count, 3)
    # Channel order in the file follows the hierarchy's depth-first order.
    visit: list[int] = []

    def walk(j: int) -> None:
        visit.append(j)
        for c in children[j]:
            walk(c)

    for root in (j for j in range(count) if parents[j] < 0):
        walk(root)
    columns = []
    for j in visit:
        if parents[j] < 0:
            columns.append(root_positions)
        columns.append(euler[:, j])
    table = np.concatenate(columns, axis=1)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time:.7f}"]
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in table)
    Path(path).write_text("\n".join(lines) + "\n" + body + "\n", encoding="utf-8")
