"""Decompose in the real add-on: it runs on the worker like Generate (progress, Cancel, the
main thread free), contacts the LLM only with Blender's Allow Online Access on, and says in
the panel (and the console) when the LLM was not used or failed, and when nothing in the
database is close to a script.

The LLM is a scripted loopback HTTP server (127.0.0.1): no real LLM runs here, and the
server stands in only for the remote end of the wire; the add-on's own code, the real
decomposer and the real HTTP client all run."""
from __future__ import annotations

import json
import socket
import time
from http.server import BaseHTTPRequestHandler

import pytest

from support import draw_panel, loopback_server

PROMPT = "a person walks forward, then waves with the right hand"
OFFLINE = ["walk forward", "wave with the right hand"]


class _Handler(BaseHTTPRequestHandler):
    def do_POST(self):
        self.rfile.read(int(self.headers["Content-Length"]))
        self.server.seen += 1
        content, delay = self.server.answer
        time.sleep(delay)
        payload = json.dumps({"choices": [{"message": {"role": "assistant",
                                                       "content": content}}]}).encode()
        try:
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(payload)))
            self.end_headers()
            self.wfile.write(payload)
        except (BrokenPipeError, ConnectionResetError):
            pass

    def log_message(self, *args):
        pass


@pytest.fixture
def server():
    with loopback_server(_Handler) as httpd:
        httpd.seen, httpd.answer = 0, ('{"scripts": ["jump"]}', 0.0)
        yield httpd


@pytest.fixture
def llm_on(addon, server):
    import bpy
    from runtime.text.decompose import clear_cache
    prefs = addon.preferences.addon_preferences(bpy.context)
    prefs.use_llm, prefs.llm_model = True, "tiny"
    prefs.llm_base_url = f"http://127.0.0.1:{server.server_port}/v1"
    bpy.context.scene.amd.prompt = PROMPT
    clear_cache()
    yield prefs
    bpy.context.preferences.system.use_online_access = False
    prefs.use_llm = False


def _notices(addon):
    return [line for _level, line in addon.jobs.last_notices]


def test_without_online_access_the_llm_is_not_contacted_and_the_panel_says_so(addon, llm_on,
                                                                              server):
    import bpy
    assert bpy.app.online_access is False
    assert bpy.ops.amd.decompose() == {"FINISHED"}
    assert server.seen == 0
    assert [s.text for s in bpy.context.scene.amd.scripts] == OFFLINE
    assert any("Online access is off" in line and "offline splitter" in line
               for line in _notices(addon))
    labels = " ".join(text for text, _ in draw_panel(bpy)["labels"])
    assert "Online access is off" in labels


def test_with_online_access_the_llms_scripts_are_used(addon, llm_on, server):
    import bpy
    bpy.context.preferences.system.use_online_access = True
    assert bpy.ops.amd.decompose() == {"FINISHED"}
    assert server.seen >= 1
    assert [s.text for s in bpy.context.scene.amd.scripts] == ["jump"]
    assert not any("LLM" in line for line in _notices(addon))


@pytest.mark.parametrize("failure", ["garbage", "down"])
def test_an_llm_that_fails_falls_back_with_a_notice_in_the_panel_and_console(
        addon, llm_on, server, failure, capsys):
    import bpy
    bpy.context.preferences.system.use_online_access = True
    if failure == "garbage":
        server.answer = ("I am a teapot, not JSON", 0.0)
    else:
        with socket.socket() as probe:        # a port nothing listens on
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        llm_on.llm_base_url = f"http://127.0.0.1:{port}/v1"
    assert bpy.ops.amd.decompose() == {"FINISHED"}
    assert [s.text for s in bpy.context.scene.amd.scripts] == OFFLINE
    notices = [line for line in _notices(addon) if "LLM gave no usable scripts" in line]
    assert len(notices) == 1 and "offline splitter" in notices[0]
    assert ("no JSON" if failure == "garbage" else "cannot reach") in notices[0]
    assert "LLM gave no usable scripts" in capsys.readouterr().out
    labels = " ".join(text for text, _ in draw_panel(bpy)["labels"])
    assert "LLM gave no usable" in labels


def test_a_slow_llm_runs_off_the_main_thread_and_cancel_changes_nothing(addon, llm_on, server):
    import bpy
    bpy.context.preferences.system.use_online_access = True
    server.answer = ('{"scripts": ["jump"]}', 2.0)
    settings = bpy.context.scene.amd
    settings.scripts.add().text = "the animator's own script"
    plan = addon.operators.AMD_OT_decompose.plan(None, bpy.context)
    started = time.monotonic()
    job = addon.jobs.Job(plan.label, plan.work).start()
    assert time.monotonic() - started < 0.5                     # returned at once
    time.sleep(0.5)
    assert addon.jobs.current() is job and not job.done
    assert "asking the LLM" in job.message
    log = draw_panel(bpy)
    assert "amd.cancel" in log["operators"] and log["progress"]
    assert bpy.ops.amd.cancel() == {"FINISHED"}
    job.wait(30)
    import importlib
    sampling = importlib.import_module(addon.__name__.rpartition(".")[0] + ".runtime.model.sampling")
    assert isinstance(job.error, sampling.Cancelled)         # the add-on's own runtime
    assert [s.text for s in settings.scripts] == ["the animator's own script"]


def test_unknown_actions_get_a_notice_and_the_known_actions_one_click_away(addon):
    import bpy
    settings = bpy.context.scene.amd
    settings.prompt = "a person does a cartwheel and plays the guitar"
    assert bpy.ops.amd.decompose() == {"FINISHED"}
    rows = {r.script: r for r in settings.references}
    assert set(rows) == {"cartwheel", "play the guitar"}
    assert not any(r.close for r in rows.values())
    assert all(r.similarity < 0.64 for r in rows.values())
    warning = [line for line in _notices(addon) if "database is close" in line]
    assert len(warning) == 1 and "'cartwheel'" in warning[0]
    generate = draw_panel(bpy)
    assert "amd.known_actions" in generate["operators"]
    scripts = draw_panel(bpy, "AMD_PT_scripts")
    assert any(text.startswith("cartwheel → ") and "not close" in text and alert
               for text, alert in scripts["labels"])
    assert bpy.ops.amd.known_actions() == {"FINISHED"}

    settings.prompt = PROMPT                                     # known: no notice
    assert bpy.ops.amd.decompose() == {"FINISHED"}
    assert all(r.close for r in settings.references)
    assert not any("database is close" in line for line in _notices(addon))
    assert "amd.known_actions" not in draw_panel(bpy)["operators"]


def test_a_bad_llm_setting_is_one_line_and_changes_nothing(addon, llm_on):
    import bpy
    bpy.context.preferences.system.use_online_access = True
    llm_on.llm_base_url = "not a url"
    settings = bpy.context.scene.amd
    settings.scripts.add().text = "kept"
    with pytest.raises(RuntimeError, match="LLM base URL must be"):
        bpy.ops.amd.decompose()
    assert [s.text for s in settings.scripts] == ["kept"] and not settings.use_scripts
    assert len(addon.jobs.last_notices) == 1
    assert addon.jobs.last_notices[0][0] == "ERROR"
    assert any(alert and "LLM base URL" in text for text, alert in draw_panel(bpy)["labels"])
