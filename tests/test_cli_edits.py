"""The newer commands end to end on a tiny random checkpoint: edit --joints, extend,
generate --variations (one window and longer) and --no-prompt; bad input is one line and
exit 2."""
import json

import numpy as np
import pytest
import torch

from runtime.__main__ import main
from runtime.model.checkpoint import save_checkpoint
from runtime.motion.features import HUMANML3D_LAYOUT, Normalizer
from runtime.model.joint_groups import columns_of, parse_joints
from runtime.model.network import AMDConfig
from runtime.model.schedule import ScheduleConfig
from support import untrained_network

TINY = AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1, encoder_layers=1,
                 dropout=0.0, max_frames=60, max_scripts=4)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, reference):
    folder = tmp_path_factory.mktemp("cli") / "ckpt"
    torch.manual_seed(0)
    save_checkpoint(folder, untrained_network(TINY), Normalizer.fit([reference[0]]),
                    ScheduleConfig())
    return folder


def _args(checkpoint, out, *extra):
    return ["--checkpoint", str(checkpoint), "--no-references", "--out", str(out),
            "--steps", "3", "--no-preview", *extra]


@pytest.fixture(scope="module")
def motion(checkpoint, tmp_path_factory):
    out = tmp_path_factory.mktemp("walk")
    assert main(["generate", "walk", "--seconds", "2", *_args(checkpoint, out)]) == 0
    return out / "features.npy"


def test_edit_joints_keeps_the_other_joints(checkpoint, motion, tmp_path):
    out = tmp_path / "arm"
    assert main(["edit", str(motion), "wave", "--start", "10", "--end", "30",
                 "--joints", "left_arm, head", *_args(checkpoint, out)]) == 0
    edited, original = np.load(out / "features.npy"), np.load(motion)
    assert json.loads((out / "generation.json").read_text())["edit"] == {
        "source": str(motion), "start": 10, "end": 30, "joints": "left_arm, head"}
    kept = np.setdiff1d(np.arange(263), columns_of(parse_joints("left_arm,head"),
                                                   HUMANML3D_LAYOUT))
    np.testing.assert_array_equal(edited[:, kept], original[:, kept])
    assert not np.array_equal(edited, original)


@pytest.mark.parametrize("before", [False, True])
def test_extend_command(checkpoint, motion, tmp_path, before):
    out = tmp_path / "ext"
    assert main(["extend", str(motion), "jump", "--seconds", "1",
                 *(["--before"] if before else []), *_args(checkpoint, out)]) == 0
    extended, original = np.load(out / "features.npy"), np.load(motion)
    assert extended.shape == (len(original) + 20, 263)
    np.testing.assert_array_equal(extended[20:] if before else extended[:len(original)],
                                  original)


def test_variations_in_one_run(checkpoint, tmp_path, capsys):
    out = tmp_path / "var"
    assert main(["generate", "jump", "--seconds", "1", "--variations", "3",
                 *_args(checkpoint, out)]) == 0
    features = [np.load(out / f"variation_{i}" / "features.npy") for i in (1, 2, 3)]
    assert all(f.shape == (20, 263) for f in features)
    assert not np.array_equal(features[0], features[1])
    assert json.loads((out / "variation_2" / "generation.json").read_text())["variation"] == 2
    again = tmp_path / "again"
    assert main(["generate", "jump", "--seconds", "1", "--variations", "3",
                 *_args(checkpoint, again)]) == 0
    np.testing.assert_array_equal(np.load(again / "variation_3" / "features.npy"), features[2])


def test_variations_longer_than_the_window(checkpoint, tmp_path):
    """5 s on a 3-s model window: the long-motion path, batched over the candidates."""
    out = tmp_path / "long"
    assert main(["generate", "walk then jump", "--seconds", "5", "--variations", "2",
                 *_args(checkpoint, out)]) == 0
    features = [np.load(out / f"variation_{i}" / "features.npy") for i in (1, 2)]
    assert all(f.shape == (100, 263) and np.isfinite(f).all() for f in features)
    assert not np.array_equal(features[0], features[1])


def test_no_prompt(checkpoint, tmp_path):
    out = tmp_path / "free"
    assert main(["generate", "--no-prompt", "--seconds", "1", *_args(checkpoint, out)]) == 0
    summary = json.loads((out / "generation.json").read_text())
    assert summary["no_prompt"] and summary["scripts"] == []
    assert summary["lambda"] == 0.0                       # the canonical branch alone ran


@pytest.mark.parametrize("argv, message", [
    (["generate", "--seconds", "1"], "the prompt is empty (--no-prompt"),
    (["generate", "walk", "--no-prompt"], "contradict"),
    (["generate", "walk", "--variations", "20"], "1 to 8 variations"),
    (["edit", "MOTION", "wave", "--start", "5", "--end", "9", "--joints", "tail"],
     "neither a joint"),
    (["extend", "MOTION", "wave", "--seconds", "5"], "at most 58 new frames"),
    (["extend", "missing.npy", "wave"], "not found"),
])
def test_bad_inputs_are_one_line(checkpoint, motion, tmp_path, capsys, argv, message):
    argv = [str(motion) if a == "MOTION" else a for a in argv]
    assert main(argv + _args(checkpoint, tmp_path / "x")) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and message in err and "\n" not in err
