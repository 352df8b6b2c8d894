"""Every ``python -m runtime …`` command the README prints runs as written, in a copy of the
repository without ``build/`` (what a new user has after cloning).

The README's command-line section has three blocks: the shipped model and database (run
here always), a smoke run of the own-dataset pipeline (needs ../shared; run when it is
there), and the full run (hours on 2 cores: each line is parsed by the real argument
parser here, and run with ``AMD_README_FULL=1``)."""
from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import requires_shared
from support import ROOT, SHARED

README = ROOT / "README.md"
NEEDS_SHARED = ("benchmark-decompose", "build-dataset")


def _blocks(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)```", text, flags=re.S)


def _commands(block: str) -> list[list[str]]:
    """The block's ``$P -m runtime …`` commands as argument lists: continuations joined,
    comments dropped, ``&&`` chains split, ``$P`` this interpreter."""
    commands = []
    for line in block.replace("\\\n", " ").splitlines():
        words = shlex.split(line, comments=True)
        if not words or words[0] != "$P":
            continue
        while words:
            cut = words.index("&&") if "&&" in words else len(words)
            head, words = words[:cut], words[cut + 1:]
            commands.append([sys.executable if w == "$P" else w for w in head])
    return commands


def section_blocks() -> list[list[list[str]]]:
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## The command line"):text.index("## Design notes")]
    return [_commands(block) for block in _blocks(section)]


def test_the_readme_prints_runtime_commands_only_where_this_test_runs_them():
    """Three blocks in the command-line section, no runnable command elsewhere, and every
    command named in the prose is one of them (so none escapes this test)."""
    text = README.read_text(encoding="utf-8")
    blocks = section_blocks()
    assert [len(b) for b in blocks] == [12, 5, 7, 2]
    every = [c for block in blocks for c in block]
    outside = [c for block in _blocks(text) for c in _commands(block)]
    assert len(outside) == len(every)
    run = [" ".join(["python", *c[1:]]) for c in every]
    for span in re.findall(r"`(python -m runtime[^`]*)`", text):
        assert any(command.startswith(span) for command in run), span


def _clone(tmp_path: Path) -> Path:
    """The git-tracked files (with this working tree's edits) beside a ``shared`` link."""
    clone = tmp_path / "clone"
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split("\0")
    for name in filter(None, files):
        source = ROOT / name
        if source.is_file() and not name.startswith("build"):
            (clone / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, clone / name)
    assert not (clone / "build").exists()
    if SHARED.is_dir():
        (tmp_path / "shared").symlink_to(SHARED.resolve())
    return clone


def _run(clone: Path, command: list[str], timeout: float = 600) -> str:
    env = {k: v for k, v in os.environ.items() if k != "AMD_SHARED"}
    env["OMP_NUM_THREADS"] = "1"
    result = subprocess.run(command, cwd=clone, capture_output=True, text=True, env=env,
                            timeout=timeout)
    shown = " ".join(command[1:])
    assert result.returncode == 0, f"{shown}\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}"
    assert "Traceback" not in result.stderr, shown
    return result.stdout


def test_commands_with_the_shipped_model_run_in_a_fresh_clone(tmp_path):
    clone = _clone(tmp_path)
    printed = {}
    for command in section_blocks()[0]:
        if command[3] in NEEDS_SHARED:
            continue  # test_benchmark_command
        printed[" ".join(command[3:])] = _run(clone, command)
    generated = json.loads((clone / "build/generated/generation.json").read_text())
    assert generated["checkpoint"].endswith("assets/default_model")
    assert generated["database"].endswith("assets/default_database")
    assert len(generated["references"]) == len(generated["scripts"]) >= 2
    timed = json.loads((clone / "build/timed/generation.json").read_text())
    assert timed["frames"] == 100 and [t["frames"] for t in timed["timing"]] == [[0, 60],
                                                                                [60, 100]]
    for name in ("inbetween", "edit", "edit_arm", "extend", "no_prompt", "timed",
                 "variations/variation_1", "variations/variation_3"):
        assert (clone / "build" / name / "features.npy").is_file()
    plain = json.loads((clone / "build/plain/generation.json").read_text())
    assert plain["references"] == [] and plain["database"] is None
    assert "walk forward" in printed[
        'decompose a person walks forward, then waves with the right hand']
    assert "wave goodbye with one hand" in printed["vocabulary"]


@requires_shared
def test_benchmark_command(tmp_path):
    clone = _clone(tmp_path)
    (command,) = [c for c in section_blocks()[0] if c[3] == "benchmark-decompose"]
    assert "F1" in _run(clone, command)


@requires_shared
def test_the_smoke_run_of_the_own_pipeline_runs_in_a_fresh_clone(tmp_path):
    clone = _clone(tmp_path)
    for command in section_blocks()[1]:
        _run(clone, command)
    build = clone / "build"
    assert (build / "dataset" / "train.txt").is_file()
    assert (build / "database" / "database.json").is_file()
    assert (build / "train" / "model" / "config.json").is_file()
    mine = json.loads((build / "mine" / "generation.json").read_text())
    assert Path(mine["checkpoint"]) == Path("build/train/model")
    assert Path(mine["database"]) == Path("build/database") and mine["references"]
    assert (build / "evaluator" / "config.json").is_file()


def test_the_full_run_parses(monkeypatch):
    """Each line of the hours-long block is accepted by the real parser of its command
    (nothing runs: ``run_command`` is where the work would start)."""
    import runtime.__main__
    parsed = []
    monkeypatch.setattr(runtime.__main__, "run_command", lambda args: parsed.append(args) or 0)
    blocks = section_blocks()
    for command in blocks[2]:
        assert command[1] == "-m"
        assert command[2] == "runtime", command
        assert runtime.__main__.main(command[3:]) == 0, command
    assert len(parsed) == len(blocks[2])
    train = parsed[2]
    assert train.init == "assets/default_model" and train.steps == 200000 and train.bf16
    assert parsed[-2].checkpoint == "build/train/model" and parsed[-1].texts == 32


def test_the_device_packs_parse(monkeypatch):
    """The two pack commands for a GPU machine (the block after the full run) parse; their
    work is tested in test_take_pack, test_embedding_table and test_device_train."""
    import runtime.__main__
    parsed = []
    monkeypatch.setattr(runtime.__main__, "run_command", lambda args: parsed.append(args) or 0)
    for command in section_blocks()[3]:
        assert runtime.__main__.main(command[3:]) == 0, command
    assert [p.command for p in parsed] == ["pack-takes", "pack-texts"]
    assert {p.out for p in parsed} == {"build/device/takes.pack", "build/device/texts.pack"}


@requires_shared
@pytest.mark.skipif(os.environ.get("AMD_README_FULL") != "1",
                    reason="the full run takes hours on 2 cores (AMD_README_FULL=1 runs it)")
def test_the_full_run_runs(tmp_path):
    clone = _clone(tmp_path)
    for command in section_blocks()[2]:
        _run(clone, command, timeout=24 * 3600)
    assert (clone / "build" / "evaluation" / "report.md").is_file()
