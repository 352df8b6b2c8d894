"""The repository root as a Blender extension: Blender's own CLI validates and builds it,
and the built zip installs headless and enables, disables and re-enables cleanly."""
import subprocess
import sys
import zipfile

import pytest

from support import ADDON_MODULE as MODULE, ROOT, extension_cli


@pytest.fixture
def built_zip(extension_zip):
    return extension_zip


def test_manifest_validates():
    pytest.importorskip("bpy")
    result = subprocess.run([sys.executable, str(extension_cli()), "validate", str(ROOT)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Success" in result.stdout


def test_zip_holds_the_extension_and_nothing_else(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "amd_blender/__init__.py" in names and "runtime/motion/features.py" in names
    for excluded in ("tests/", "scripts/", ".ci/", ".venv/", "build/", "requirements.lock",
                     "benchmarks/", "assets/evaluator/", "assets/candidate_model/"):
        assert not any(n.startswith(excluded) for n in names), excluded
    # the shipped model and database stay in (the evaluator and a candidate model do not)
    for shipped in ("assets/default_model/model.safetensors",
                    "assets/default_database/database.safetensors", "assets/README.md"):
        assert shipped in names, shipped
    assert not any("__pycache__" in n for n in names)


def _addon_types(blender):
    return {name for name in dir(blender.types) if name.startswith("AMD_")}


def test_installs_enables_disables_and_reenables(built_zip, blender):
    import addon_utils
    import sys
    builtin_types = _addon_types(blender)
    result = blender.ops.extensions.package_install_files(
        filepath=str(built_zip), repo="user_default", enable_on_install=True)
    assert result == {"FINISHED"}
    assert addon_utils.check(MODULE) == (True, True)
    preferences = type(blender.context.preferences.addons[MODULE].preferences)
    assert preferences.__name__ == "AMD_AddonPreferences" and preferences.is_registered
    panel = blender.types.AMD_PT_generate
    assert panel.is_registered and panel.bl_category == "AMD" and panel.bl_region_type == "UI"
    registered = _addon_types(blender) - builtin_types
    for expected in ("AMD_OT_generate", "AMD_OT_inbetween", "AMD_OT_edit_upper_body",
                     "AMD_OT_decompose", "AMD_OT_create_armature", "AMD_OT_cancel",
                     "AMD_OT_install_dependencies", "AMD_UL_bone_map", "AMD_PT_rig"):
        assert expected in registered, expected
    assert hasattr(blender.types.Scene, "amd") and hasattr(blender.types.Object, "amd")
    for idname in ("amd.generate", "amd.inbetween", "amd.edit_upper_body", "amd.decompose",
                   "amd.create_armature", "amd.detect_bones", "amd.cancel"):
        module, name = idname.split(".")
        assert hasattr(getattr(blender.ops, module), name)
    addon_utils.disable(MODULE, default_set=True)
    assert addon_utils.check(MODULE)[1] is False
    assert not preferences.is_registered and not panel.is_registered
    assert _addon_types(blender) == builtin_types          # no leftover classes
    assert not hasattr(blender.types.Scene, "amd")          # no leftover properties
    assert not hasattr(blender.types.Object, "amd")
    assert not [p for p in sys.path if "amd_blender" in p]    # no extension site-packages
    assert MODULE not in blender.context.preferences.addons
    for name in dir(blender.app.handlers):                  # no leftover handlers
        handlers = getattr(blender.app.handlers, name)
        if isinstance(handlers, list):
            assert not [h for h in handlers if getattr(h, "__module__", "").startswith(MODULE)]
    addon_utils.enable(MODULE, default_set=True)
    assert addon_utils.check(MODULE) == (True, True)
    assert _addon_types(blender) - builtin_types == registered
    assert MODULE in blender.context.preferences.addons
    addon_utils.disable(MODULE, default_set=True)


def test_panel_settings_become_one_request(built_zip, blender):
    """The scene's settings reach the runtime as one frozen GenerationRequest."""
    import addon_utils
    import importlib
    blender.ops.extensions.package_install_files(filepath=str(built_zip), repo="user_default",
                                                 enable_on_install=True)
    try:
        settings = blender.context.scene.amd
        from runtime.model.sampling_config import SamplingConfig
        default = SamplingConfig()        # the panel starts from the runtime's defaults
        assert (settings.lam, settings.guidance, settings.steps, settings.seed) == (
            default.lam, default.guidance, default.steps, default.seed)
        settings.prompt, settings.lam, settings.guidance = "a man jumps twice", 0.3, 4.0
        settings.seconds, settings.seed, settings.steps = 3.0, 7, 20
        properties = importlib.import_module(MODULE + ".amd_blender.properties")
        request = properties.generation_request(blender.context)
        assert request.prompt == "a man jumps twice" and request.seconds == 3.0
        assert (request.sampling.lam, request.sampling.guidance) == (pytest.approx(0.3), 4.0)
        assert (request.sampling.seed, request.sampling.steps) == (7, 20)
        mesh = blender.data.objects.new("not an armature", None)
        assert not properties._armature_only(None, mesh)
        settings.lam = 2.0  # the property's range keeps λ a probability
        assert settings.lam == 1.0
    finally:
        addon_utils.disable(MODULE, default_set=True)
