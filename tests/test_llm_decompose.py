"""The LLM backend against a scripted loopback server (127.0.0.1 only), and against a real
local OpenAI-compatible server when ``AMD_LLM_BASE_URL`` names one."""
from __future__ import annotations

import json
import os
import socket
import time
import urllib.request
import warnings
from http.server import BaseHTTPRequestHandler

import pytest

from support import loopback_server

from runtime.text.decompose import clear_cache, decompose, split_actions
from runtime.text.llm_decompose import (MAX_SCRIPT_CHARS, MAX_SCRIPTS, PROMPT, LLMConfig,
                                        LLMDecomposer, LLMError, LLMFallbackWarning, extract_json,
                                        validate_scripts)

CAPTION = "a person walks forward and then waves with the right hand"
OFFLINE = split_actions(CAPTION)


class _Handler(BaseHTTPRequestHandler):
    def do_POST(self):
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        self.server.seen.append({"path": self.path, "headers": dict(self.headers),
                                 "body": body})
        status, payload, delay = self.server.respond(body)
        time.sleep(delay)
        try:
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(payload)))
            self.end_headers()
            self.wfile.write(payload)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up (timeout, oversized reply): that is the point

    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def server():
    with loopback_server(_Handler) as httpd:
        yield httpd


@pytest.fixture
def llm(server):
    """(server, decomposer) with a fresh request log; tests set ``server.respond``."""
    server.seen = []
    clear_cache()
    config = LLMConfig(base_url=f"http://127.0.0.1:{server.server_port}/v1", model="tiny",
                       api_key="sk-test", timeout=0.3, max_reply_bytes=4096)
    yield server, LLMDecomposer(config)
    clear_cache()


def reply(content, status=200, delay=0.0):
    envelope = {"choices": [{"index": 0, "message": {"role": "assistant", "content": content}}]}
    return status, json.dumps(envelope).encode(), delay


def error(status, message="response_format not supported"):
    return status, json.dumps({"error": {"message": message}}).encode(), 0


def formats(server):
    return [request["body"].get("response_format", {}).get("type")
            for request in server.seen]


def test_json_schema_reply_is_used_and_the_request_is_well_formed(llm):
    server, decomposer = llm
    server.respond = lambda body: reply(json.dumps(
        {"scripts": ["Walks forward", "he waves with his right hand"]}))
    with warnings.catch_warnings():
        warnings.simplefilter("error", LLMFallbackWarning)
        assert decomposer(CAPTION) == ["walk forward", "wave with the right hand"]
    [request] = server.seen
    assert request["path"] == "/v1/chat/completions"
    assert request["headers"]["Authorization"] == "Bearer sk-test"
    body = request["body"]
    assert body["model"] == "tiny" and body["temperature"] == 0.0
    assert body["messages"][0]["role"] == "system" and "JSON" in body["messages"][0]["content"]
    assert body["messages"][-1] == {"role": "user", "content": PROMPT.format(sentence=CAPTION)}
    assert body["messages"][-1]["content"].startswith(
        "Please decompose the following action into simple actions: ")
    assert len(body["messages"]) > 3  # worked examples as earlier turns
    schema = body["response_format"]["json_schema"]["schema"]
    assert body["response_format"]["type"] == "json_schema"
    assert schema["properties"]["scripts"]["maxItems"] == MAX_SCRIPTS


def test_json_schema_rejected_then_json_object(llm):
    server, decomposer = llm
    server.respond = lambda body: (
        error(400) if body["response_format"]["type"] == "json_schema"
        else reply('{"scripts": ["walk forward", "wave the right hand"]}'))
    with warnings.catch_warnings():
        warnings.simplefilter("error", LLMFallbackWarning)
        assert decomposer(CAPTION) == ["walk forward", "wave the right hand"]
        assert decomposer("a person runs") == ["walk forward", "wave the right hand"]
    # the rejected format is not tried again for the next caption
    assert formats(server) == ["json_schema", "json_object", "json_object"]


def test_both_formats_rejected_then_json_in_free_text(llm):
    server, decomposer = llm
    server.respond = lambda body: (
        error(400) if body.get("response_format", {}).get("type") == "json_schema"
        else error(422) if "response_format" in body
        else reply('Sure! Here are the {simple} actions:\n```json\n'
                   '{"scripts": ["walk forward", "wave {the} right hand"]}\n```'))
    with warnings.catch_warnings():
        warnings.simplefilter("error", LLMFallbackWarning)
        assert decomposer(CAPTION) == ["walk forward", "wave the right hand"]
    assert formats(server) == ["json_schema", "json_object", None]
    assert "response_format" not in server.seen[-1]["body"]


def test_timeout_falls_back_quickly(llm):
    server, decomposer = llm
    server.respond = lambda body: reply('{"scripts": ["walk"]}', delay=1.0)
    start = time.monotonic()
    with pytest.warns(LLMFallbackWarning, match="timed out"):
        assert decomposer(CAPTION) == OFFLINE
    assert time.monotonic() - start < 0.9
    assert len(server.seen) == 1


def test_server_error_falls_back_without_trying_other_formats(llm):
    server, decomposer = llm
    server.respond = lambda body: error(500, "out of memory")
    with pytest.warns(LLMFallbackWarning, match="HTTP 500"):
        assert decomposer(CAPTION) == OFFLINE
    assert formats(server) == ["json_schema"]


def test_server_error_naming_response_format_moves_on(llm):
    # llama-cpp-python's server answers json_schema with a 500 validation error like this one
    server, decomposer = llm
    server.respond = lambda body: (
        error(500, "('body', 'response_format', 'type'): Input should be 'text' or "
                   "'json_object'") if body["response_format"]["type"] == "json_schema"
        else reply('{"scripts": ["walk forward"]}'))
    with warnings.catch_warnings():
        warnings.simplefilter("error", LLMFallbackWarning)
        assert decomposer(CAPTION) == ["walk forward"]
    assert formats(server) == ["json_schema", "json_object"]


def test_connection_refused_falls_back():
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    decomposer = LLMDecomposer(LLMConfig(f"http://127.0.0.1:{port}/v1", "tiny", timeout=0.3))
    with pytest.warns(LLMFallbackWarning, match="cannot reach"):
        assert decomposer(CAPTION) == OFFLINE


@pytest.mark.parametrize("content, why", [
    ('{"scripts": ["walk forward", ', "no JSON"),                 # malformed JSON
    ('{"scripts": []}', "1 to 16 scripts"),                       # empty list
    ('{"scripts": "walk forward"}', "list of scripts"),           # wrong types
    ('{"scripts": [1, 2]}', "non-empty text"),
    ('{"scripts": ["walk", "  "]}', "non-empty text"),
    (json.dumps({"scripts": ["walk"] * (MAX_SCRIPTS + 1)}), "1 to 16 scripts"),
    (json.dumps({"scripts": ["w" * (MAX_SCRIPT_CHARS + 1)]}), "over 120 characters"),
    ('{"actions": ["walk"]}', "list of scripts"),
    (None, "not text"),
])
def test_bad_replies_fall_back_to_the_offline_splitter(llm, content, why):
    server, decomposer = llm
    server.respond = lambda body: reply(content)
    with pytest.warns(LLMFallbackWarning, match=why):
        assert decomposer(CAPTION) == OFFLINE
    assert len(server.seen) == 1


def test_reply_that_is_not_chat_completions_falls_back(llm):
    server, decomposer = llm
    server.respond = lambda body: (200, b"<html>gateway</html>", 0)
    with pytest.warns(LLMFallbackWarning, match="not a chat-completions reply"):
        assert decomposer(CAPTION) == OFFLINE


def test_huge_reply_is_refused(llm):
    server, decomposer = llm
    server.respond = lambda body: reply(json.dumps({"scripts": ["walk " * 20] * 200}))
    with pytest.warns(LLMFallbackWarning, match="over 4096 bytes"):
        assert decomposer(CAPTION) == OFFLINE


def test_decompose_caches_llm_results(llm):
    server, decomposer = llm
    server.respond = lambda body: reply('{"scripts": ["walk forward", "wave"]}')
    assert decompose(CAPTION, decomposer) == ["walk forward", "wave"]
    assert decompose(CAPTION, decomposer) == ["walk forward", "wave"]
    assert len(server.seen) == 1
    assert decompose(CAPTION) == OFFLINE  # the offline backend has its own entry


def test_extract_json_and_validation_units():
    assert extract_json('noise [1, {"a": "}"}] tail {"b": 2}') == [1, {"a": "}"}]
    assert extract_json(' {"scripts": ["x"]} ') == {"scripts": ["x"]}
    with pytest.raises(LLMError):
        extract_json("{ not json } [ nor this")
    with pytest.raises(LLMError):
        extract_json("[" * 5000 + "]" * 5000)   # deeper than the decoder recurses
    assert validate_scripts(["Someone jogs + waves"]) == ["jog + wave"]


def test_config_is_checked():
    with pytest.raises(ValueError, match="http"):
        LLMConfig("127.0.0.1:8080", "m")
    with pytest.raises(ValueError, match="positive"):
        LLMConfig("http://127.0.0.1:8080/v1", "m", timeout=0)


def _reachable(base_url: str) -> bool:
    try:
        with urllib.request.urlopen(base_url.rstrip("/") + "/models", timeout=3):
            return True
    except OSError:
        return False


def test_real_local_server():
    base_url = os.environ.get("AMD_LLM_BASE_URL")
    if not base_url:
        pytest.skip("set AMD_LLM_BASE_URL (and AMD_LLM_MODEL) to an OpenAI-compatible server; "
                    "runtime/text/llm_decompose.py says how to run one locally")
    if not _reachable(base_url):
        pytest.skip(f"no OpenAI-compatible server answers at {base_url}")
    decomposer = LLMDecomposer(LLMConfig(base_url, os.environ.get("AMD_LLM_MODEL", "local"),
                                         api_key=os.environ.get("AMD_LLM_API_KEY"),
                                         timeout=120))
    scripts = decomposer.request(CAPTION)  # raises instead of falling back
    assert 1 <= len(scripts) <= MAX_SCRIPTS
    assert all(isinstance(s, str) and s == s.lower() and s.strip() for s in scripts)
