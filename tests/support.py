"""Paths and helpers the tests share (importable because pytest.ini puts tests/ on the path)."""
from __future__ import annotations

import contextlib
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("AMD_SHARED", ROOT.parent / "shared"))
REFERENCE = SHARED / "data" / "humanml3d-reference"

# The add-on as Blender names it once installed from its zip into the default user repo.
ADDON_MODULE = "bl_ext.user_default.amd_blender"


def extension_cli() -> Path:
    """Blender's own extension command line, shipped inside the bpy wheel."""
    import bpy
    cli = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core/bl_pkg/cli/blender_ext.py"
    assert cli.is_file(), "Blender's extension CLI is missing from the bpy wheel"
    return cli


def build_extension(out_dir: Path) -> Path:
    """``extension build`` of the repository root; returns the zip."""
    import subprocess
    import sys
    subprocess.run([sys.executable, str(extension_cli()), "build", "--source-dir", str(ROOT),
                    "--output-dir", str(out_dir)], check=True, capture_output=True, text=True)
    zips = list(Path(out_dir).glob("amd_blender-*.zip"))
    assert len(zips) == 1, zips
    return zips[0]


def install_and_enable():
    """For the benchmarks that drive the real add-on outside pytest: factory settings, the
    extension built, installed into the user repository and enabled (as the ``addon``
    fixture does); returns the installed add-on's module prefix."""
    import tempfile

    import addon_utils  # (Blender's: importable once bpy is)
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    zip_path = build_extension(Path(tempfile.mkdtemp(prefix="amd-zip-")))
    assert bpy.ops.extensions.package_install_files(
        filepath=str(zip_path), repo="user_default", enable_on_install=False) == {"FINISHED"}
    addon_utils.enable(ADDON_MODULE, default_set=True)
    return ADDON_MODULE


@contextlib.contextmanager
def loopback_server(handler):
    """An HTTP server on 127.0.0.1 (a free port) in a thread, for the LLM client's tests:
    the real client talks to it over a real socket; nothing leaves this machine."""
    import threading
    from http.server import ThreadingHTTPServer
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    httpd.daemon_threads = True
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        yield httpd
    finally:
        httpd.shutdown()
        httpd.server_close()


def draw_panel(bpy, panel: str = "AMD_PT_generate") -> dict:
    """What a sidebar panel's ``draw()`` shows, recorded headless (``Recorder.log``)."""
    class Drawn:
        layout = Recorder()
    getattr(bpy.types, panel).draw(Drawn(), bpy.context)
    return Drawn.layout.log


class Recorder:
    """Stands in for ``UILayout`` so ``draw()`` runs headless; keeps what it was asked to show
    as ``(text, alert)`` labels, prop names and operator ids."""

    def __init__(self, log=None, parent=None):
        self.log = log if log is not None else {"labels": [], "props": [], "operators": [],
                                                "lists": [], "progress": []}
        self.parent, self.alert, self.active = parent, False, True
        self.use_property_split = self.use_property_decorate = self.enabled = True

    def _child(self, *_args, **_kwargs):
        return Recorder(self.log, self)

    box = row = column = _child

    def _chain(self):
        node = self
        while node is not None:
            yield node
            node = node.parent

    def label(self, text="", **_kwargs):
        self.log["labels"].append((text, any(node.alert for node in self._chain())))

    def prop(self, data, name, **_kwargs):
        assert name in data.bl_rna.properties, f"{type(data).__name__} has no property {name!r}"
        self.log["props"].append((name, all(node.active for node in self._chain())))

    def prop_search(self, data, name, search_data, search_name, **_kwargs):
        assert name in data.bl_rna.properties and search_name in search_data.bl_rna.properties
        self.log["props"].append((name, True))

    def template_list(self, list_type, _list_id, data, name, active_data, active_name, **_kw):
        assert name in data.bl_rna.properties and active_name in active_data.bl_rna.properties
        self.log["lists"].append(list_type)

    def progress(self, factor=0.0, text="", **_kwargs):
        self.log["progress"].append((factor, text))

    def operator(self, idname, **_kwargs):
        import bpy
        module, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, module), name), f"no operator {idname}"
        self.log["operators"].append(idname)
        import types
        return types.SimpleNamespace()   # what the panel sets on it (operator properties)


def untrained_network(config, seed: int = 0):
    """An AMD network whose output depends on every input from the start.

    The network initialises adaLN-Zero style (DiT): gates and the output layer are zero,
    so an untrained model answers 0 whatever it is given. Tests that check what reaches a
    branch, or that sampling moves, fill those zeros with small random weights."""
    import torch
    from runtime.model.network import AMDNetwork
    torch.manual_seed(seed)
    model = AMDNetwork(config)
    with torch.no_grad():
        for parameter in model.parameters():
            if not parameter.any():
                parameter.normal_(0.0, 0.05)
    return model.eval()


# Results of the add-on's finished jobs, newest last (recorded by conftest's ``addon``).
finished_results: list = []


def last_result():
    """What the last finished Generate, edit, Extend or Variations job produced."""
    assert finished_results, "no add-on job has finished in this test"
    return finished_results[-1]


def spy_on_sampler(monkeypatch) -> list:
    """The conditionings the pipeline's sampling loop is called with, one per call, while
    the real loop still runs (the pipeline is where generation, editing and variations
    all call it)."""
    import runtime.pipeline
    seen = []
    original = runtime.pipeline.sample

    def spy(model, schedule, cond, *args, **kw):
        seen.append(cond)
        return original(model, schedule, cond, *args, **kw)

    monkeypatch.setattr(runtime.pipeline, "sample", spy)
    return seen


def load_benchmark(name: str):
    """``benchmarks/<name>.py`` as a module (the folder is scripts, not a package)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
