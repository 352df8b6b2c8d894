"""Shared fixtures. Tests that need ../shared skip with a clear reason when it is absent
(a new user's clone) and run when it is present (CI)."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from support import ADDON_MODULE, REFERENCE, SHARED, build_extension

# bpy reads and writes its user resources here instead of the real home directory. The
# folder holds installed extensions (~40 MB a run), so the session that made it removes it:
# left behind, a few hundred runs filled the disk that CI shares.
if "BLENDER_USER_RESOURCES" not in os.environ:
    _USER_RESOURCES = os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(
        prefix="amd-blender-user-")
else:
    _USER_RESOURCES = None


def pytest_sessionfinish(session, exitstatus):
    if _USER_RESOURCES is not None:
        shutil.rmtree(_USER_RESOURCES, ignore_errors=True)

requires_shared = pytest.mark.skipif(
    not (SHARED / "data").is_dir(),
    reason=f"needs the shared data folder at {SHARED} (absent in a fresh clone; CI has it)")


@pytest.fixture(scope="session")
def reference():
    """The HumanML3D reference clip 012314: features (170, 263), joints (170, 22, 3)."""
    import numpy as np
    if not REFERENCE.is_dir():
        pytest.skip(f"needs {REFERENCE}")
    return (np.load(REFERENCE / "new_joint_vecs" / "012314.npy"),
            np.load(REFERENCE / "new_joints" / "012314.npy"))


@pytest.fixture(scope="session")
def extracted_sources(tmp_path_factory):
    """../shared's mocap archives unpacked once per session into the build cache."""
    if not (SHARED / "data").is_dir():
        pytest.skip(f"needs the shared data folder at {SHARED}")
    from runtime.data.sources import extract_archives
    return extract_archives(SHARED / "data")


@pytest.fixture
def blender():
    """bpy with factory settings and an empty scene, reset after the test."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory) -> Path:
    """The extension built once per session with Blender's own ``extension build``."""
    pytest.importorskip("bpy")
    return build_extension(tmp_path_factory.mktemp("extension"))


@pytest.fixture(scope="session")
def installed_extension(extension_zip) -> str:
    """The built zip installed (not enabled) into the user repo; returns the module name."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.extensions.package_install_files(
        filepath=str(extension_zip), repo="user_default", enable_on_install=False)
    assert result == {"FINISHED"}
    return ADDON_MODULE


@pytest.fixture
def addon(installed_extension, blender):
    """The installed add-on enabled on an empty factory scene; disabled afterwards.

    Yields the add-on's ``amd_blender`` package as Blender imported it from the zip, so
    tests call the very code an animator runs."""
    import importlib

    import addon_utils

    import support
    addon_utils.enable(installed_extension, default_set=True)
    package = importlib.import_module(installed_extension + ".amd_blender")
    operator = package.operators._GenerationOperator
    finish = operator._finish

    def recording_finish(self, context, job):
        # What a finished job produced (the runtime's result and its retarget), for tests
        # that compare the rig with the generated joints (support.last_result); the add-on
        # itself keeps no such copy.
        outcome = finish(self, context, job)
        if outcome == {"FINISHED"}:
            support.finished_results.append(job.result)
        return outcome
    operator._finish = recording_finish
    support.finished_results.clear()
    try:
        yield package
    finally:
        operator._finish = finish
        support.finished_results.clear()
        addon_utils.disable(installed_extension, default_set=True)
