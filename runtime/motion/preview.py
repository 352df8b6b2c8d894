"""A stick-figure preview of a motion: an animated GIF drawn with matplotlib."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .skeleton import FPS, HUMANML3D, Skeleton


def write_preview(path: str | Path, joints: np.ndarray, title: str, fps: float = FPS,
                  skeleton: Skeleton = HUMANML3D, every: int = 2) -> None:
    """joints (T, J, 3) metres, Y-up -> GIF at fps / every (the title wraps at 60 chars)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    import textwrap

    joints = np.asarray(joints)[::every]
    figure = plt.figure(figsize=(4.5, 4.5))
    axis = figure.add_subplot(projection="3d")
    figure.suptitle("\n".join(textwrap.wrap(title, 60)[:3]), fontsize=8)
    low, high = joints.min(axis=(0, 1)), joints.max(axis=(0, 1))
    centre, radius = (low + high) / 2, max(float((high - low).max()) / 2, 1.0)
    colours = ["tab:red", "tab:blue", "black", "tab:red", "tab:blue"]
    lines = [axis.plot([], [], [], color=colours[i % len(colours)], lw=2)[0]
             for i in range(len(skeleton.chains))]

    def draw(frame: int):
        pose = joints[frame]
        for line, chain in zip(lines, skeleton.chains):
            p = pose[list(chain)]
            # matplotlib's 3-D axes are Z-up: plot (x, z, y).
            line.set_data(p[:, 0], p[:, 2])
            line.set_3d_properties(p[:, 1])
        return lines

    axis.set_xlim(centre[0] - radius, centre[0] + radius)
    axis.set_ylim(centre[2] - radius, centre[2] + radius)
    axis.set_zlim(0, 2 * radius)
    axis.set_xlabel("x")
    axis.set_ylabel("z")
    axis.set_zlabel("y")
    animation = FuncAnimation(figure, draw, frames=len(joints), blit=False)
    animation.save(str(path), writer=PillowWriter(fps=max(1, int(round(fps / every)))))
    plt.close(figure)
