"""The raw mocap sources in ../shared/data: unpacking and the list of takes with labels.

The archives are unpacked once into a cache folder outside git (``AMD_CACHE``, default
``~/.cache/amd-blender``); a marker records which archive (size, mtime) was unpacked, so a
second run reuses it and a changed archive is unpacked again.
"""
from __future__ import annotations

import csv
import os
import re
import tarfile
from dataclasses import dataclass
from pathlib import Path

ARCHIVES = {"bandai": "bandai-namco-research-motiondataset.tar.xz",
            "cmu": "cmu-mocap-subset.tar.xz"}

ATTRIBUTION = {
    "bandai": "Bandai Namco Research Motion Dataset, (c) Bandai Namco Research Inc., "
              "CC BY-NC 4.0",
    "cmu": "The data used in this project was obtained from mocap.cs.cmu.edu. The database "
           "was created with funding from NSF EIA-0196217.",
}


def cache_dir() -> Path:
    return Path(os.environ.get("AMD_CACHE", Path.home() / ".cache" / "amd-blender"))


def extract_archives(data_dir: str | Path, cache: Path | None = None) -> dict[str, Path]:
    """Unpack each archive found in ``data_dir`` (once) and return {source: folder}."""
    data_dir = Path(data_dir)
    cache = cache or cache_dir() / "sources"
    out = {}
    for key, name in ARCHIVES.items():
        archive = data_dir / name
        if not archive.is_file():
            continue
        target = cache / key
        stat = archive.stat()
        stamp = f"{name} {stat.st_size} {int(stat.st_mtime)}"
        marker = target / ".unpacked"
        if not (marker.is_file() and marker.read_text() == stamp):
            target.mkdir(parents=True, exist_ok=True)
            print(f"[sources] unpacking {name} into {target}", flush=True)
            with tarfile.open(archive, "r:xz") as tar:
                tar.extractall(target, filter="data")
            marker.write_text(stamp)
        out[key] = target
    if not out:
        raise FileNotFoundError(f"no mocap archives ({', '.join(ARCHIVES.values())}) "
                                f"in {data_dir}")
    return out


@dataclass(frozen=True)
class Take:
    """One source recording and the labels its captions are made from."""
    take_id: str          # unique, file-name safe: "bn2_walk_normal_001", "cmu_002_01"
    path: Path
    source: str           # "bandai" | "cmu"
    skip_frames: int      # leading frames known not to be motion (more are detected)
    content: str = ""     # Bandai content label
    style: str = ""       # Bandai style label
    description: str = ""  # CMU index description


_BANDAI_NAME = re.compile(r"dataset-(\d)_(.+)_([a-z-]+)_(\d{3})\.bvh$")


def bandai_takes(root: Path) -> list[Take]:
    takes = []
    for path in sorted(root.glob("dataset/Bandai-Namco-Research-Motiondataset-*/data/*.bvh")):
        match = _BANDAI_NAME.match(path.name)
        if match is None:
            continue
        part, content, style, number = match.groups()
        takes.append(Take(f"bn{part}_{content}_{style}_{number}", path, "bandai", 0,
                          content=content, style=style))
    return takes


def cmu_takes(root: Path) -> list[Take]:
    index = {}
    csv_path = root / "iclone-cmu" / "CMU data.csv"
    if csv_path.is_file():
        with open(csv_path, newline="", encoding="utf-8", errors="replace") as handle:
            for row in csv.DictReader(handle):
                try:
                    index[(int(row["Subject"]), int(row["Trial #"]))] = row["Motion Description"]
                except (KeyError, ValueError):
                    continue
    takes = []
    for path in sorted(root.glob("iclone-cmu/All_BVH/subjects/*/*.bvh")):
        subject, trial = (int(v) for v in path.stem.split("_"))
        if (subject, trial) in index:
            takes.append(Take(f"cmu_{path.stem}", path, "cmu", 0,
                              description=index[(subject, trial)].strip()))
    for path in sorted(root.glob("bvh11/resources/*.bvh")):
        subject, trial = (int(v) for v in path.stem.split("_"))
        if (subject, trial) in index:
            takes.append(Take(f"cmu_{path.stem}", path, "cmu", 0,
                              description=index[(subject, trial)].strip().lower()))
    return takes


def all_takes(folders: dict[str, Path]) -> list[Take]:
    takes = []
    if "bandai" in folders:
        takes += bandai_takes(folders["bandai"])
    if "cmu" in folders:
        takes += cmu_takes(folders["cmu"])
    return takes
