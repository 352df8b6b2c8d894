"""The Guo et al. text-motion evaluator: modules, official-checkpoint loading, training, files.

Everything runs on tiny data built here. The real official files (``finest.tar``, GloVe's
``our_vab_*``) cannot ship with the repository, so the loader is tested on same-shape fakes
whose parameter names are written out below from the reference ``networks/modules.py``.
"""
from __future__ import annotations

import json
import os
import pickle

import numpy as np
import pytest
import torch

from runtime.evaluation.evaluator import (EvaluatorConfig, EvaluatorNetworks,
                                           MotionEncoderBiGRUCo, MovementConvEncoder,
                                           TextEncoderBiGRUCo, contrastive_loss, format_sanity,
                                           load_evaluator, load_official_evaluator, sanity_check,
                                           train_evaluator)
from runtime.__main__ import main
from runtime.motion.features import Normalizer
from runtime.evaluation.word_vectors import (POS_INDEX, GloveVectors, MiniLMWordVectors,
                                             load_plain_pickle)

TINY = EvaluatorConfig(text_hidden=32, movement_hidden=32, movement_latent=32,
                       motion_hidden=32, embedding_dim=16)

# Four classes of clearly different motion, two paraphrases each.
CLASSES = (
    (("a person walks forward", "a/DET person/NOUN walk/VERB forward/ADV"),
     ("someone is walking ahead", "someone/PRON be/AUX walk/VERB ahead/ADV")),
    (("a man jumps up high", "a/DET man/NOUN jump/VERB up/ADP high/ADV"),
     ("the person hops in place", "the/DET person/NOUN hop/VERB in/ADP place/NOUN")),
    (("someone waves the left hand", "someone/PRON wave/VERB the/DET left/ADJ hand/NOUN"),
     ("a figure greets with an arm", "a/DET figure/NOUN greet/VERB with/ADP an/DET arm/NOUN")),
    (("a person sits down slowly", "a/DET person/NOUN sit/VERB down/ADP slowly/ADV"),
     ("the man takes a seat", "the/DET man/NOUN take/VERB a/DET seat/NOUN")),
)


def _class_motion(k: int, length: int, rng: np.random.Generator) -> np.ndarray:
    """Class k: its own fixed pattern over the channels, oscillating at its own rate."""
    pattern = np.random.default_rng(100 + k).normal(size=263)                      # (263,)
    t = np.arange(length)[:, None]                                                  # (T, 1)
    wave = np.sin(2 * np.pi * (k + 1) * t / 40 + rng.uniform(0, 2 * np.pi))         # (T, 1)
    return (pattern * (1 + wave) + 0.2 * rng.normal(size=(length, 263))).astype(np.float32)


def write_dataset(root):
    """A HumanML3D-layout folder: 64 train and 40 test motions of 4 classes, 40-80 frames;
    returns motion id -> class."""
    (root / "new_joint_vecs").mkdir()
    (root / "texts").mkdir()
    rng = np.random.default_rng(0)
    splits, motions, classes = {"train": [], "test": []}, [], {}
    for split, count in (("train", 64), ("test", 40)):
        for i in range(count):
            motion_id, k = f"{split}{i:03d}", i % len(CLASSES)
            motion = _class_motion(k, int(rng.integers(40, 81)), rng)
            np.save(root / "new_joint_vecs" / f"{motion_id}.npy", motion)
            (root / "texts" / f"{motion_id}.txt").write_text(
                "".join(f"{caption}#{tokens}#0.0#0.0\n" for caption, tokens in CLASSES[k]))
            splits[split].append(motion_id)
            motions.append(motion)
            classes[motion_id] = k
    for split, ids in splits.items():
        (root / f"{split}.txt").write_text("\n".join(ids) + "\n")
    Normalizer.fit(motions).save(root)
    return classes


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Tiny models run faster on one thread, and on a busy machine a second OpenMP thread
    that waits at every barrier made this file five times slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def synthetic_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("evaluator_data")
    return root, write_dataset(root)


@pytest.fixture(scope="module")
def trained(synthetic_dataset, tmp_path_factory):
    root, _ = synthetic_dataset
    out = tmp_path_factory.mktemp("evaluator")
    result = train_evaluator(root, out, TINY, steps=300, batch_size=16, seed=0,
                             progress=False, lr=1e-3)
    return out, result


# ---------------------------------------------------------------------- modules
def test_text_encoder_reads_each_sentence_up_to_its_length():
    torch.manual_seed(0)
    encoder = TextEncoderBiGRUCo(12, 15, 8, 6).eval()
    words, pos = torch.randn(3, 7, 12), torch.zeros(3, 7, 15)     # (B, L, Dw), (B, L, P)
    lengths = torch.tensor([7, 3, 5])
    out = encoder(words, pos, lengths)
    assert out.shape == (3, 6)
    changed = words.clone()
    changed[1, 3:] = 100.0                                         # padding of sentence 1
    again = encoder(changed, pos, lengths)
    torch.testing.assert_close(again, out)
    assert not torch.allclose(encoder(words, pos, torch.tensor([7, 4, 5]))[1], out[1])
    pos[0, 0, POS_INDEX["VERB"]] = 1.0
    assert not torch.allclose(encoder(words, pos, lengths)[0], out[0])


def test_movement_encoder_downsamples_time_by_four():
    encoder = MovementConvEncoder(20, 8, 6).eval()
    assert encoder(torch.randn(2, 16, 20)).shape == (2, 4, 6)
    assert encoder(torch.randn(1, 196, 20)).shape == (1, 49, 6)


def test_motion_encoder_reads_each_motion_up_to_its_length():
    torch.manual_seed(0)
    encoder = MotionEncoderBiGRUCo(6, 8, 5).eval()
    movements, lengths = torch.randn(2, 10, 6), torch.tensor([10, 4])
    out = encoder(movements, lengths)
    assert out.shape == (2, 5)
    changed = movements.clone()
    changed[1, 4:] = -50.0
    torch.testing.assert_close(encoder(changed, lengths), out)


def test_the_networks_drop_the_foot_contacts():
    torch.manual_seed(0)
    networks = EvaluatorNetworks(TINY).eval()
    motion, lengths = torch.randn(2, 48, 263), torch.tensor([48, 48])
    out = networks.encode_motions(motion, lengths)
    assert out.shape == (2, TINY.embedding_dim)
    changed = motion.clone()
    changed[..., -4:] = 7.0
    torch.testing.assert_close(networks.encode_motions(changed, lengths), out)
    changed[..., -5] = 7.0
    assert not torch.allclose(networks.encode_motions(changed, lengths), out)


def test_contrastive_loss_pulls_matches_and_pushes_mismatches_past_the_margin():
    text = torch.tensor([[0.0, 0.0], [3.0, 4.0], [30.0, 40.0]])
    motion = torch.tensor([[0.0, 0.0], [0.0, 0.0], [30.0, 40.0]])
    positive, negative = contrastive_loss(text, motion, torch.ones(3), 1, margin=10.0)
    # d_pos = (0, 5, 0); text i meets motion i + 1: d = (0, 50, 50).
    assert float(positive) == pytest.approx(25.0 / 3, rel=1e-4)
    assert float(negative) == pytest.approx(100.0 / 3, rel=1e-4)
    _, masked = contrastive_loss(text, motion, torch.tensor([0.0, 1.0, 1.0]), 1, margin=10.0)
    assert float(masked) == pytest.approx(0.0, abs=1e-6)


# ---------------------------------------------------------------------- words
def _fake_glove(folder, words=("unk", "sos", "eos", "a", "person", "walk", "forward",
                               "jump", "left", "hand")):
    folder.mkdir(parents=True, exist_ok=True)
    vectors = np.random.default_rng(1).normal(size=(len(words), 300)).astype(np.float32)
    np.save(folder / "our_vab_data.npy", vectors)
    with (folder / "our_vab_idx.pkl").open("wb") as f:
        pickle.dump({w: i for i, w in enumerate(words)}, f)
    return vectors, {w: i for i, w in enumerate(words)}


def test_glove_vectorizer_pos_vip_unknown_and_padding(tmp_path):
    vectors, index = _fake_glove(tmp_path / "glove")
    glove = GloveVectors.from_dir(tmp_path / "glove")
    word, pos = glove["walk/NOUN"]
    np.testing.assert_array_equal(word, vectors[index["walk"]])
    assert pos.argmax() == POS_INDEX["Act_VIP"] and pos.sum() == 1    # VIP beats the tag
    assert glove["person/NOUN"][1].argmax() == POS_INDEX["NOUN"]
    assert glove["a/XYZ"][1].argmax() == POS_INDEX["OTHER"]
    word, pos = glove["zebra/NOUN"]                                   # not in the vocabulary
    np.testing.assert_array_equal(word, vectors[index["unk"]])
    assert pos.argmax() == POS_INDEX["OTHER"]

    words, pos, length = glove.sentence(["a/DET", "person/NOUN", "walk/VERB"], 20)
    assert words.shape == (22, 300) and pos.shape == (22, 15) and length == 5
    np.testing.assert_array_equal(words[0], vectors[index["sos"]])
    np.testing.assert_array_equal(words[4], vectors[index["eos"]])
    np.testing.assert_array_equal(words[5:], np.repeat(vectors[[index["unk"]]], 17, 0))
    _, _, long = glove.sentence(["walk/VERB"] * 30, 20)
    assert long == 22


def test_minilm_word_is_the_mean_of_its_wordpieces():
    minilm = MiniLMWordVectors()
    ids = minilm.tokenizer.encode("counterclockwise", add_special_tokens=False).ids
    assert len(ids) > 1
    np.testing.assert_allclose(minilm.vector("counterclockwise"), minilm.table[ids].mean(0),
                               rtol=1e-6)
    walk = minilm.tokenizer.encode("walk", add_special_tokens=False).ids
    np.testing.assert_array_equal(minilm.vector("walk"), minilm.table[walk[0]])
    assert minilm.dim == 384 and minilm["walk/VERB"][1].argmax() == POS_INDEX["Act_VIP"]


class _Exploit:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_restricted_unpickler_refuses_code(tmp_path):
    marker = tmp_path / "pwned"
    evil = tmp_path / "our_vab_idx.pkl"
    evil.write_bytes(pickle.dumps({"walk": _Exploit(marker)}))
    with pytest.raises(ValueError, match="refusing"):
        load_plain_pickle(evil)
    np.save(tmp_path / "our_vab_data.npy", np.zeros((1, 300), np.float32))
    with pytest.raises(ValueError, match="refusing"):
        GloveVectors.from_dir(tmp_path)
    assert not marker.exists()
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps({"walk": 0, "run": [1, 2.5, "x"]}))
    assert load_plain_pickle(plain) == {"walk": 0, "run": [1, 2.5, "x"]}


# ---------------------------------------------------------------------- official files
def _gru_shapes(prefix, inputs, hidden):
    shapes = {}
    for suffix in ("", "_reverse"):
        shapes.update({f"{prefix}weight_ih_l0{suffix}": (3 * hidden, inputs),
                       f"{prefix}weight_hh_l0{suffix}": (3 * hidden, hidden),
                       f"{prefix}bias_ih_l0{suffix}": (3 * hidden,),
                       f"{prefix}bias_hh_l0{suffix}": (3 * hidden,)})
    return shapes


def _head_shapes(hidden, output):
    return {"output_net.0.weight": (hidden, 2 * hidden), "output_net.0.bias": (hidden,),
            "output_net.1.weight": (hidden,), "output_net.1.bias": (hidden,),
            "output_net.3.weight": (output, hidden), "output_net.3.bias": (output,)}


# The released T2M evaluator's state dicts, names and shapes from the reference modules.
OFFICIAL_T2M = {
    "text_encoder": {"pos_emb.weight": (300, 15), "pos_emb.bias": (300,),
                     "input_emb.weight": (512, 300), "input_emb.bias": (512,),
                     **_gru_shapes("gru.", 512, 512), **_head_shapes(512, 512),
                     "hidden": (2, 1, 512)},
    "movement_encoder": {"main.0.weight": (512, 259, 4), "main.0.bias": (512,),
                         "main.3.weight": (512, 512, 4), "main.3.bias": (512,),
                         "out_net.weight": (512, 512), "out_net.bias": (512,)},
    "motion_encoder": {"input_emb.weight": (1024, 512), "input_emb.bias": (1024,),
                       **_gru_shapes("gru.", 1024, 1024), **_head_shapes(1024, 512),
                       "hidden": (2, 1, 1024)},
}


def _official_state(seed=0):
    generator = torch.Generator().manual_seed(seed)
    return {part: {name: 0.02 * torch.randn(shape, generator=generator)
                   for name, shape in shapes.items()}
            for part, shapes in OFFICIAL_T2M.items()}


@pytest.fixture(scope="module")
def official_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("official")
    state = _official_state()
    torch.save({**state, "epoch": 12, "total_it": 3400}, root / "finest.tar")
    _fake_glove(root / "glove")
    meta = root / "meta"
    meta.mkdir()
    np.save(meta / "mean.npy", np.full(263, 0.5, np.float32))
    np.save(meta / "std.npy", np.full(263, 2.0, np.float32))
    return root, state


def test_official_checkpoint_loads_strictly_and_embeds(official_files):
    root, state = official_files
    evaluator = load_official_evaluator(root / "finest.tar", root / "glove", root / "meta")
    assert evaluator.config.word_dim == 300 and evaluator.config.movement_input == 259
    loaded = evaluator.networks.state_dict()
    for part, tensors in state.items():
        for name, value in tensors.items():
            torch.testing.assert_close(loaded[f"{part}.{name}"], value, rtol=0, atol=0)
    np.testing.assert_array_equal(evaluator.normalizer.std, np.full(263, 2.0, np.float32))
    texts = evaluator.embed_texts([("a person walks", ("a/DET", "person/NOUN", "walk/VERB")),
                                   ("jump left", ("jump/VERB", "left/ADV"))])
    rng = np.random.default_rng(0)
    motions = evaluator.embed_motions([rng.normal(size=(60, 263)), rng.normal(size=(197, 263))])
    assert texts.shape == (2, 512) and motions.shape == (2, 512)
    assert np.isfinite(texts).all() and np.isfinite(motions).all()


@pytest.mark.parametrize("damage", ["missing", "extra", "shape", "no_part"])
def test_official_checkpoint_mismatch_is_a_clear_error(official_files, tmp_path, damage):
    root, _ = official_files
    state = _official_state()
    if damage == "missing":
        del state["motion_encoder"]["hidden"]
    elif damage == "extra":
        state["text_encoder"]["gru.weight_ih_l1"] = torch.zeros(1536, 1024)
    elif damage == "shape":
        state["movement_encoder"]["main.0.weight"] = torch.zeros(512, 263, 4)
    else:
        del state["text_encoder"]
    torch.save(state, tmp_path / "finest.tar")
    expected = {"missing": "motion_encoder.hidden", "extra": "text_encoder.gru.weight_ih_l1",
                "shape": "movement_encoder.main.0.weight", "no_part": "text_encoder"}[damage]
    with pytest.raises(ValueError, match=expected.replace(".", r"\.")):
        load_official_evaluator(tmp_path / "finest.tar", root / "glove", root / "meta")


def test_official_loader_refuses_code_and_wrong_dataset(official_files, tmp_path):
    root, _ = official_files
    marker = tmp_path / "pwned"
    torch.save({"text_encoder": _Exploit(marker)}, tmp_path / "evil.tar")
    with pytest.raises(ValueError, match="not a plain torch checkpoint"):
        load_official_evaluator(tmp_path / "evil.tar", root / "glove", root / "meta")
    assert not marker.exists()
    with pytest.raises(ValueError, match="main.0.weight"):     # a T2M checkpoint is not KIT
        load_official_evaluator(root / "finest.tar", root / "glove", root / "meta", "kit")
    with pytest.raises(FileNotFoundError, match="mean.npy"):
        load_official_evaluator(root / "finest.tar", root / "glove", tmp_path)
    with pytest.raises(FileNotFoundError, match="our_vab_data.npy"):
        load_official_evaluator(root / "finest.tar", tmp_path, root / "meta")


def test_an_official_evaluator_saves_and_reloads_without_pickles(official_files, tmp_path):
    root, _ = official_files
    official = load_official_evaluator(root / "finest.tar", root / "glove", root / "meta")
    official.save(tmp_path / "copy")
    copy = load_evaluator(tmp_path / "copy")
    records = [("walk forward", ("walk/VERB", "forward/ADV", "zebra/NOUN"))]
    np.testing.assert_array_equal(copy.embed_texts(records), official.embed_texts(records))
    assert not list((tmp_path / "copy").glob("*.pkl"))


# ---------------------------------------------------------------------- training
def test_trained_evaluator_separates_matched_from_mismatched(trained, synthetic_dataset):
    out, result = trained
    root, classes = synthetic_dataset
    assert len(result["loss"]) == 300
    assert np.mean(result["loss"][-30:]) < 0.5 * np.mean(result["loss"][:30])
    evaluator = load_evaluator(out)
    # Held-out motions, arranged so each block of 4 has one motion of every class.
    ids = sorted((i for i in classes if i.startswith("test")), key=lambda i: (int(i[4:]) // 4,
                                                                            classes[i]))[:32]
    motions = [np.load(root / "new_joint_vecs" / f"{i}.npy") for i in ids]
    texts = evaluator.embed_texts([CLASSES[classes[i]][int(i[4:]) % 2] for i in ids])
    emb = evaluator.embed_motions(motions)
    distance = np.linalg.norm(texts[:, None] - emb[None], axis=-1)        # (N, N)
    same = np.array([[classes[a] == classes[b] for b in ids] for a in ids])
    assert distance[same].mean() < 0.5 * distance[~same].mean()
    from runtime.evaluation import metrics
    top = metrics.r_precision(texts, emb, batch_size=4, top_k=3)
    assert top[0] > 0.8                                                  # chance: 0.25


def test_embeddings_are_deterministic_and_independent_of_the_batch(trained, synthetic_dataset):
    out, _ = trained
    root, _ = synthetic_dataset
    evaluator = load_evaluator(out)
    short, long = (np.load(root / "new_joint_vecs" / f"train00{i}.npy") for i in (0, 1))
    long = np.concatenate([long, long, long])[:190]
    alone = evaluator.embed_motions([short])
    together = evaluator.embed_motions([long, short])
    np.testing.assert_allclose(together[1], alone[0], rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(evaluator.embed_motions([short]), alone)
    # The reference pads every motion to 196 frames: same embedding.
    prepared = evaluator.prepare_motion(short)
    padded = np.zeros((1, 196, 263), np.float32)
    padded[0, :len(prepared)] = prepared
    with torch.inference_mode():
        reference = evaluator.networks.encode_motions(torch.from_numpy(padded),
                                                      torch.tensor([len(prepared)]))
    np.testing.assert_allclose(reference.numpy()[0], alone[0], rtol=1e-4, atol=1e-5)
    assert len(prepared) % 4 == 0 and len(prepared) > len(short) - 4


def test_save_load_round_trip_gives_identical_embeddings(trained, synthetic_dataset, tmp_path):
    out, _ = trained
    root, _ = synthetic_dataset
    first = load_evaluator(out)
    first.save(tmp_path / "again")
    second = load_evaluator(tmp_path / "again")
    assert second.config == first.config and second.config.text_hidden == TINY.text_hidden
    records = [CLASSES[k][0] for k in range(4)]
    motions = [np.load(root / "new_joint_vecs" / f"test00{i}.npy") for i in range(4)]
    np.testing.assert_array_equal(second.embed_texts(records), first.embed_texts(records))
    np.testing.assert_array_equal(second.embed_motions(motions), first.embed_motions(motions))
    saved = json.loads((out / "config.json").read_text())
    assert saved["format_version"] == 1 and saved["info"]["steps"] == 300


def test_a_float16_evaluator_loads_as_float32_and_embeds_alike(trained, synthetic_dataset,
                                                                tmp_path):
    from safetensors import safe_open
    out, _ = trained
    root, _ = synthetic_dataset
    first = load_evaluator(out)
    first.save(tmp_path / "half", half=True)
    with safe_open(str(tmp_path / "half" / "evaluator.safetensors"), "pt") as stored:
        assert {stored.get_tensor(k).dtype for k in stored.keys()} == {torch.float16}
    size = (tmp_path / "half" / "evaluator.safetensors").stat().st_size
    assert size < 0.55 * (out / "evaluator.safetensors").stat().st_size
    second = load_evaluator(tmp_path / "half")
    assert {p.dtype for p in second.networks.parameters()} == {torch.float32}
    records = [CLASSES[k][0] for k in range(4)]
    motions = [np.load(root / "new_joint_vecs" / f"test00{i}.npy") for i in range(4)]
    for embed in (lambda e: e.embed_texts(records), lambda e: e.embed_motions(motions)):
        full, half = embed(first), embed(second)
        assert half.dtype == np.float32 and not np.array_equal(half, full)  # rounded...
        scale = np.abs(full).max()
        np.testing.assert_allclose(half, full, atol=5e-3 * scale)          # ...but close


def _copy(folder, target):
    target.mkdir()
    for path in folder.iterdir():
        (target / path.name).write_bytes(path.read_bytes())
    return target


@pytest.mark.parametrize("damage, error, message", [
    ("no_weights", FileNotFoundError, "evaluator.safetensors"),
    ("no_normalizer", FileNotFoundError, "normalizer.safetensors"),
    ("corrupt_weights", ValueError, "corrupt"),
    ("bad_json", ValueError, "not valid JSON"),
    ("old_format", ValueError, "format 0"),
    ("unknown_key", ValueError, "unknown evaluator config keys"),
    ("other_size", ValueError, "does not match the evaluator config"),
    ("short_normalizer", ValueError, "Mean/Std of 263"),
])
def test_damaged_evaluator_files_give_clear_errors(trained, tmp_path, damage, error, message):
    folder = _copy(trained[0], tmp_path / "damaged")
    config = json.loads((folder / "config.json").read_text())
    if damage == "no_weights":
        (folder / "evaluator.safetensors").unlink()
    elif damage == "no_normalizer":
        (folder / "normalizer.safetensors").unlink()
    elif damage == "corrupt_weights":
        (folder / "evaluator.safetensors").write_bytes(b"\x00garbage" * 10)
    elif damage == "bad_json":
        (folder / "config.json").write_text("{not json")
    elif damage == "old_format":
        config["format_version"] = 0
    elif damage == "unknown_key":
        config["evaluator"]["dropout"] = 0.1
    elif damage == "other_size":
        config["evaluator"]["motion_hidden"] = 48
    else:
        from safetensors.numpy import save_file
        save_file({"mean": np.zeros(10, np.float32), "std": np.ones(10, np.float32)},
                  str(folder / "normalizer.safetensors"))
    if damage in ("old_format", "unknown_key", "other_size"):
        (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(error, match=message):
        load_evaluator(folder)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_evaluator(tmp_path / "nowhere")


def test_sanity_check_is_above_chance_and_shuffling_destroys_it(trained, synthetic_dataset,
                                                                 capsys):
    out, _ = trained
    root, _ = synthetic_dataset
    result = sanity_check(load_evaluator(out), root, "test")
    assert result["motions"] == 40 and result["chance"] == pytest.approx([1 / 32, 2 / 32, 3 / 32])
    # 4 classes: about 8 same-class motions per batch of 32 cap top-3 near 3 / 8.
    assert result["r_precision"][2] > 2.5 * result["chance"][2]
    assert result["r_precision_shuffled"][2] < result["r_precision"][2] - 0.1
    assert result["matching_score"] < result["matching_score_shuffled"]
    assert main(["evaluator", "sanity", "--evaluator", str(out), "--dataset", str(root)]) == 0
    printed = capsys.readouterr().out
    assert printed.strip() == format_sanity(result)
    assert "real captions" in printed and "shuffled captions" in printed and "chance" in printed


def test_cli_trains_and_reports_errors(synthetic_dataset, tmp_path, capsys):
    root, _ = synthetic_dataset
    out = tmp_path / "cli"
    assert main(["evaluator", "train", "--dataset", str(root), "--out", str(out), "--steps", "3",
                 "--batch-size", "4", "--text-hidden", "8", "--movement-hidden", "8",
                 "--motion-hidden", "8", "--quiet"]) == 0
    evaluator = load_evaluator(out)
    assert (evaluator.config.text_hidden, evaluator.config.motion_hidden) == (8, 8)
    assert evaluator.info["steps"] == 3 and "evaluator in" in capsys.readouterr().out
    assert main(["evaluator", "sanity", "--evaluator", str(tmp_path / "none"), "--dataset", str(root)]) == 2
    assert "error:" in capsys.readouterr().err


def test_training_needs_motions(tmp_path, synthetic_dataset):
    root, _ = synthetic_dataset
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "train.txt").write_text("")
    for name in ("Mean.npy", "Std.npy"):
        (empty / name).write_bytes((root / name).read_bytes())
    with pytest.raises(ValueError, match="at least 2 motions"):
        train_evaluator(empty, tmp_path / "out", TINY, steps=1, progress=False)
