"""Install Dependencies beyond the happy path: PyTorch's CPU build on Linux, progress and
Cancel in the panels, and a failed or cancelled pip that leaves the dependency folder (and
the whole user folder) exactly as it was. pip installs real wheels from a local folder."""
from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from support import draw_panel
from test_preferences import PROBE, build_wheel, probe_cleanup  # noqa: F401 (fixture)


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` with a hash of its bytes (directories by name)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        key = str(path.relative_to(folder))
        out[key] = (hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file()
                    else "dir")
    return out


def user_folder(addon) -> Path:
    import bpy
    return Path(bpy.utils.extension_path_user(addon.preferences.ROOT_PACKAGE, create=True))


def test_linux_gets_pytorchs_cpu_build_and_other_systems_pypi(addon):
    deps = addon.dependencies
    packages, extra, note = deps.pip_arguments(["torch", "scipy"], system="Linux",
                                               machine="x86_64")
    assert packages == ["torch==2.13.0+cpu", "scipy==1.17.1"]
    assert extra == ("--index-url", "https://download.pytorch.org/whl/cpu",
                     "--extra-index-url", "https://pypi.org/simple")
    assert "CPU-only" in note and "190 MB" in note
    packages, extra, _ = deps.pip_arguments(["torch"], system="Linux", machine="aarch64")
    assert packages == ["torch==2.13.0"] and extra[1] == deps.CPU_INDEX
    for system in ("Windows", "Darwin"):
        assert deps.pip_arguments(["torch"], system=system, machine="x86_64") == (
            ["torch==2.13.0"], (), None)
    assert deps.pip_arguments(["scipy"], system="Linux", machine="x86_64") == (
        ["scipy==1.17.1"], (), None)                             # no torch: PyPI alone
    assert deps.pip_arguments(["torch"], wheelhouse="/w", system="Linux") == (
        ["torch==2.13.0"], ("--no-index", "--find-links", "/w"), None)


def test_a_failed_install_leaves_the_user_folder_as_it_was(addon, blender, tmp_path,
                                                           monkeypatch, probe_cleanup):
    deps = addon.dependencies
    blender.context.preferences.system.use_online_access = True
    build_wheel(tmp_path)
    monkeypatch.setitem(deps.REQUIREMENTS, PROBE, "amd-probe-pkg==1.0")
    assert blender.ops.amd.install_dependencies(wheelhouse=str(tmp_path)) == {"FINISHED"}
    before = snapshot(user_folder(addon))
    assert f"site-packages/{PROBE}/__init__.py" in before
    monkeypatch.setitem(deps.REQUIREMENTS, PROBE, "amd-probe-pkg==2.0")   # not in the folder
    monkeypatch.setattr(deps, "missing", lambda: [PROBE])
    with pytest.raises(RuntimeError) as refused:
        blender.ops.amd.install_dependencies(wheelhouse=str(tmp_path))
    message = str(refused.value).strip().splitlines()[-1]
    assert "Installing failed, nothing was changed: ERROR:" in message
    assert "amd-probe-pkg==2.0" in message
    assert snapshot(user_folder(addon)) == before                 # 1.0 intact, no leftovers
    assert deps.last_result[0] == "ERROR"
    labels = [(text, alert) for text, alert in draw_panel(blender)["labels"]]
    assert any(alert and "ERROR:" in text for text, alert in labels)  # the panel shows it


def test_an_upgrade_replaces_the_old_version_entirely(addon, blender, tmp_path, monkeypatch,
                                                      probe_cleanup):
    deps = addon.dependencies
    blender.context.preferences.system.use_online_access = True
    build_wheel(tmp_path, "1.0")
    build_wheel(tmp_path, "2.0")
    for version in ("1.0", "2.0"):
        monkeypatch.setitem(deps.REQUIREMENTS, PROBE, f"amd-probe-pkg=={version}")
        monkeypatch.setattr(deps, "missing", lambda: [PROBE])
        assert blender.ops.amd.install_dependencies(wheelhouse=str(tmp_path)) == {"FINISHED"}
    target = deps.target_dir()
    assert [p.name for p in target.glob(f"{PROBE}-*.dist-info")] == [f"{PROBE}-2.0.dist-info"]
    assert "2.0" in (target / PROBE / "__init__.py").read_text()
    assert not target.with_name(target.name + ".installing").exists()


def test_a_running_install_shows_progress_and_cancel_and_cancel_changes_nothing(
        addon, blender, tmp_path, monkeypatch, probe_cleanup):
    deps = addon.dependencies
    monkeypatch.setitem(deps.REQUIREMENTS, PROBE, "amd-probe-pkg==1.0")
    build_wheel(tmp_path)
    before = snapshot(user_folder(addon))
    job = deps.PipJob(["amd-probe-pkg==1.0"], ("--no-index", "--find-links", str(tmp_path)))
    monkeypatch.setattr(deps, "_running", job)
    assert deps.running() is job                    # pip takes a second to start
    log = draw_panel(blender)
    assert ("Needs " + PROBE, False) in log["labels"]
    assert log["progress"] and "amd.cancel_install" in log["operators"]
    assert "amd.generate" in log["operators"]       # greyed out: its poll says why
    with pytest.raises(RuntimeError, match=f"Needs {PROBE}: Install Dependencies"):
        blender.ops.amd.generate()
    assert blender.ops.amd.cancel_install() == {"FINISHED"}
    assert job.cancelled and job.poll() != 0 and deps.running() is None
    assert snapshot(user_folder(addon)) == before
    assert not blender.ops.amd.cancel_install.poll()


def test_progress_reads_pips_log(addon, tmp_path, probe_cleanup):
    deps = addon.dependencies
    build_wheel(tmp_path)
    job = deps.PipJob(["amd-probe-pkg==1.0"], ("--no-index", "--find-links", str(tmp_path)))
    assert job.wait(120) == 0, job.error()
    fraction, text = job.progress()
    assert fraction == 0.9 and text.startswith("Installing 1 packages")
    job.log.write_text("Collecting torch==2.13.0+cpu\n  Downloading torch-2.13.0+cpu.whl\n"
                       "Collecting sympy\n")
    fraction, text = job.progress()
    assert fraction == pytest.approx(0.05 + 0.8 / 2) and text.startswith("Collecting sympy")
