"""The README's set-up script says when the disk is too full, before pip runs out of it."""
from __future__ import annotations

import os
import subprocess

import pytest

from support import ROOT


def test_a_disk_without_room_for_the_environment_stops_with_a_clear_message(tmp_path):
    venv = tmp_path / "not" / "yet" / "venv"
    env = dict(os.environ, AMD_VENV=str(venv), AMD_BOOTSTRAP_NEED_MB=str(10 ** 12))
    done = subprocess.run(["bash", str(ROOT / "scripts" / "bootstrap.sh")], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert f"{tmp_path} has " in done.stderr and "MB free" in done.stderr
    assert "AMD_VENV" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "not").exists()          # nothing half-made to clean up


def test_an_installed_environment_is_not_checked_again(tmp_path):
    # The venv this suite runs in is stamped: a second run installs nothing, so it needs no
    # room and must pass even where the disk could not hold a new one.
    env = dict(os.environ, AMD_BOOTSTRAP_NEED_MB=str(10 ** 12))
    env.pop("AMD_VENV", None)
    if not (ROOT / ".venv" / ".amd-requirements.sha256").is_file():
        pytest.skip("the suite is not running in the README's .venv")
    done = subprocess.run(["bash", str(ROOT / "scripts" / "bootstrap.sh")], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""
