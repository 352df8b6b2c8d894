"""Add-on preferences: the checkpoint and database in use, the runtime dependencies and the
optional LLM endpoint for decomposing prompts.

Operators read them through the helpers at the bottom (``checkpoint_path``,
``database_path``, ``llm_decomposer``), never through the properties. ``runtime`` is
imported only inside those helpers: it needs torch, which a fresh Blender lacks, and the
preferences must still open to install it.
"""
from __future__ import annotations

import os
from pathlib import Path

import bpy

from . import dependencies

# With the manifest at the repository root, this package is "<root>.amd_blender" and the
# preferences belong to the root package.
ROOT_PACKAGE = __package__.rpartition(".")[0]

CHECKPOINT_FILES = ("config.json", "model.safetensors", "normalizer.safetensors")
DATABASE_FILES = ("database.json", "database.safetensors")

# The API key lives in a file of its own (mode 0600) in the extension's user folder: a
# property with get/set stores nothing itself, so the key reaches neither a .blend file nor
# userpref.blend. Where Blender gives no user folder it is kept for this session only.
_KEY_FILE = "llm_key"
_session_key = {"value": ""}


def _secrets_dir(create: bool) -> Path | None:
    try:
        path = bpy.utils.extension_path_user(ROOT_PACKAGE, path="secrets", create=create)
    except ValueError:  # not installed as an extension
        return None
    return Path(path) if path else None


def _get_key(_self) -> str:
    folder = _secrets_dir(create=False)
    if folder is not None:
        try:
            return (folder / _KEY_FILE).read_text(encoding="utf-8")
        except OSError:  # never set, or it could not be written: see _set_key
            pass
    return _session_key["value"]


def _set_key(_self, value: str) -> None:
    _session_key["value"] = value
    folder = _secrets_dir(create=bool(value))
    if folder is None:
        return
    path = folder / _KEY_FILE
    try:
        if not value:
            path.unlink(missing_ok=True)
            return
        os.chmod(folder, 0o700)
        # created 0600 before the key is written, so it is never readable by others
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(descriptor, "w", encoding="utf-8") as file:
            file.write(value)
        os.chmod(path, 0o600)  # a file left from before keeps its old mode through O_CREAT
    except OSError as error:
        print(f"AMD for Blender: API key kept for this session only ({error})")


def folder_problem(folder: Path, files: tuple[str, ...]) -> str | None:
    """Why ``folder`` cannot be used, or None."""
    if not folder.is_dir():
        return f"Folder not found: {folder}"
    if absent := [name for name in files if not (folder / name).is_file()]:
        return f"Missing {', '.join(absent)} in {folder}"
    return None


def _draw_folder(layout, prefs, name: str, folder: Path, files: tuple[str, ...]) -> None:
    layout.prop(prefs, name)
    if not getattr(prefs, name):
        layout.label(text="Using the shipped default")
    if problem := folder_problem(folder, files):
        row = layout.row()
        row.alert = True
        row.label(text=problem, icon="ERROR")


class AMD_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ROOT_PACKAGE

    checkpoint: bpy.props.StringProperty(
        name="Checkpoint", subtype="DIR_PATH",
        description="Folder with config.json, model.safetensors and normalizer.safetensors; "
        "empty uses the model shipped with the extension")
    database: bpy.props.StringProperty(
        name="Database", subtype="DIR_PATH",
        description="Retrieval database folder (database.json, database.safetensors); "
        "empty uses the database shipped with the extension")
    use_database: bpy.props.BoolProperty(
        name="Use Retrieval Database", default=True,
        description="Guide generation with reference motions retrieved from the database")
    use_llm: bpy.props.BoolProperty(
        name="Decompose with an LLM", default=False,
        description="Split prompts into simple actions with an OpenAI-compatible server "
        "instead of the offline splitter (sends the prompt to that server)")
    llm_base_url: bpy.props.StringProperty(
        name="Base URL", description="OpenAI-compatible API root, e.g. "
        "http://127.0.0.1:11434/v1 (Ollama) or https://api.openai.com/v1")
    llm_model: bpy.props.StringProperty(
        name="Model", description="Model name on that server, e.g. llama3.2 or gpt-4o-mini")
    llm_key: bpy.props.StringProperty(
        name="API Key", subtype="PASSWORD", get=_get_key, set=_set_key,
        description="Sent as a Bearer token; empty for local servers. Stored in the "
        "extension's user folder, never in .blend files or the preferences file")

    def draw(self, context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        self._draw_assets(layout.box())
        self._draw_dependencies(layout.box())
        self._draw_llm(layout.box())

    def _draw_assets(self, box) -> None:
        box.label(text="Model", icon="ARMATURE_DATA")
        _draw_folder(box, self, "checkpoint", _checkpoint_folder(self), CHECKPOINT_FILES)
        box.prop(self, "use_database")
        column = box.column()
        column.active = self.use_database
        _draw_folder(column, self, "database", _database_folder(self), DATABASE_FILES)

    def _draw_dependencies(self, box) -> None:
        box.label(text="Dependencies", icon="SCRIPTPLUGINS")
        column = box.column(align=True)
        for module, version in dependencies.status():
            row = column.row()
            row.alert = version is None
            row.label(text=module, icon="CHECKMARK" if version else "ERROR")
            row.label(text=version or "missing")
        if not dependencies.draw_status(box):
            box.operator("amd.install_dependencies", icon="IMPORT")
        if not bpy.app.online_access:
            box.label(text="Installing needs Preferences > System > Network > Allow Online "
                      "Access", icon="INFO")
        target = dependencies.target_dir(create=False)
        if target is not None:
            box.label(text=f"Installs into {target}")
        if "torch" in dependencies.missing():
            _, _, note = dependencies.pip_arguments(["torch"])
            if note:
                box.label(text=f"On Linux: {note}", icon="INFO")

    def _draw_llm(self, box) -> None:
        box.prop(self, "use_llm")
        column = box.column()
        column.active = self.use_llm
        column.prop(self, "llm_base_url")
        column.prop(self, "llm_model")
        column.prop(self, "llm_key")
        column.label(text="The key is kept in the extension's user folder, never in .blend "
                     "files", icon="LOCKED")


def addon_preferences(context) -> AMD_AddonPreferences:
    return context.preferences.addons[ROOT_PACKAGE].preferences


def _resolve(path: str) -> Path:
    return Path(bpy.path.abspath(path)).expanduser().resolve()


def _checkpoint_folder(prefs: AMD_AddonPreferences) -> Path:
    from ..runtime.defaults import DEFAULT_CHECKPOINT
    return _resolve(prefs.checkpoint) if prefs.checkpoint else DEFAULT_CHECKPOINT


def _database_folder(prefs: AMD_AddonPreferences) -> Path:
    from ..runtime.defaults import DEFAULT_DATABASE
    return _resolve(prefs.database) if prefs.database else DEFAULT_DATABASE


def checkpoint_path(context) -> Path:
    """The checkpoint folder in use: the preference, else the shipped default model."""
    return _checkpoint_folder(addon_preferences(context))


def database_path(context) -> Path | None:
    """The retrieval database folder in use; None when retrieval is switched off."""
    prefs = addon_preferences(context)
    return _database_folder(prefs) if prefs.use_database else None


def llm_decomposer(context):
    """A ``runtime.text.llm_decompose.LLMDecomposer`` when the LLM is switched on, else None.

    Raises ValueError naming the preference when the endpoint is switched on but unusable."""
    import urllib.parse
    prefs = addon_preferences(context)
    if not prefs.use_llm:
        return None
    from ..runtime.text.llm_decompose import LLMConfig, LLMDecomposer
    url = prefs.llm_base_url.strip()
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise ValueError(f"LLM base URL must be an http:// or https:// address, got {url!r} "
                         "(Preferences > Add-ons > AMD for Blender)")
    if not prefs.llm_model.strip():
        raise ValueError("LLM model is empty (Preferences > Add-ons > AMD for Blender)")
    return LLMDecomposer(LLMConfig(base_url=url, model=prefs.llm_model.strip(),
                                   api_key=prefs.llm_key or None))


classes = (AMD_AddonPreferences,)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    dependencies.register()
    _register_classes()


def unregister() -> None:
    _unregister_classes()
    dependencies.unregister()
