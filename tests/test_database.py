"""The retrieval database on a tiny HumanML3D-layout folder written here: rows, caps, query,
tie-break, reference motion, strict storage and the command line."""
import json
import shutil
import warnings

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from runtime.data.captions import SCRIPT_SEPARATOR
from runtime.retrieval.database import (FORMAT_VERSION, META_FILE, TENSORS_FILE, MotionDatabase,
                                        build_database, fit_window)
from runtime.__main__ import main

DIM = 263
# motion id -> (frames, captions, scripts line or None, script spans or None)
TRAIN = {
    "walk_a": (40, ["a person walks forward.", "someone walks ahead.", "a figure strolls on."],
               "walk forward", [[0, 40]]),
    "raise_kick": (60, ["a person raises the left hand, then kicks."] * 2,
                   "raise left hand | kick", [[0, 25], [25, 60]]),
    "walk_c": (80, ["a person walks forward and turns left."], "walk forward | turn left",
               [[0, 50], [50, 80]]),
    "walk_d": (30, ["someone walks forward."], "walk forward", [[0, 30]]),
    "walk_e": (45, ["the person walks forward."], "walk forward", [[0, 45]]),
    "long_run": (250, ["a person runs forward for a long time."], "run forward", [[0, 250]]),
}
TEST = {"wave_t": (50, ["a person waves the right hand."], "wave with the right hand",
                   [[0, 50]])}


def features_of(motion_id: str, frames: int) -> np.ndarray:
    seed = sum(map(ord, motion_id))
    return np.random.default_rng(seed).normal(size=(frames, DIM)).astype(np.float32)


def half(array: np.ndarray) -> np.ndarray:
    """What a float16 window reads back as."""
    return array.astype(np.float16).astype(np.float32)


def write_dataset(root, train, test=None, *, scripts=True, spans=True, missing=("missing",)):
    for sub in ("new_joint_vecs", "texts") + (("scripts",) if scripts else ()):
        (root / sub).mkdir(parents=True, exist_ok=True)
    everything = {**train, **(test or {})}
    for motion_id, (frames, captions, script_line, _) in everything.items():
        np.save(root / "new_joint_vecs" / f"{motion_id}.npy", features_of(motion_id, frames))
        lines = [c if "#" in c else f"{c}#x/NOUN#0.0#0.0" for c in captions]
        (root / "texts" / f"{motion_id}.txt").write_text("\n".join(lines) + "\n")
        if scripts:
            (root / "scripts" / f"{motion_id}.txt").write_text(
                "\n".join([script_line] * len(captions)) + "\n")
    if spans:
        (root / "script_spans.json").write_text(
            json.dumps({m: v[3] for m, v in everything.items()}))
    (root / "train.txt").write_text("\n".join(list(train) + list(missing)) + "\n")
    (root / "test.txt").write_text("\n".join(test or {}) + "\n")
    np.save(root / "Mean.npy", np.linspace(-1, 1, DIM).astype(np.float32))
    np.save(root / "Std.npy", np.linspace(0.5, 2, DIM).astype(np.float32))
    return root


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("dataset"), TRAIN, TEST)


@pytest.fixture(scope="module")
def database(dataset, tmp_path_factory):
    return build_database(dataset, tmp_path_factory.mktemp("db") / "db", progress=False)


def rows_by(database, motion_id, script):
    return [i for i, r in enumerate(database.rows)
            if r.motion_id == motion_id and r.script == script]


def test_rows_come_from_train_once_per_motion_script(database):
    got = sorted((r.motion_id, r.script) for r in database.rows)
    assert got == sorted([("walk_a", "walk forward"), ("raise_kick", "raise left hand"),
                          ("raise_kick", "kick"), ("walk_c", "walk forward"),
                          ("walk_c", "turn left"), ("walk_d", "walk forward"),
                          ("walk_e", "walk forward"), ("long_run", "run forward")])
    assert len(database) == 8 and database.unique_scripts() == 5
    # Three captions share walk_a's one script: one row, with the first caption.
    (row,) = rows_by(database, "walk_a", "walk forward")
    assert database.rows[row].caption == "a person walks forward."


def test_windows_are_the_script_spans_of_the_raw_features(database, dataset):
    for i, row in enumerate(database.rows):
        frames, _, scripts, spans = TRAIN[row.motion_id]
        source = features_of(row.motion_id, frames)
        span = spans[scripts.split(SCRIPT_SEPARATOR).index(row.script)]
        if row.motion_id == "long_run":  # 250 frames > max_window 196: the centred 196
            span = [27, 223]
        assert [row.start, row.end] == span, row
        window = database.window(i)
        assert window.shape == (span[1] - span[0], DIM) == (database.lengths[i], DIM)
        np.testing.assert_array_equal(window, half(source[row.start:row.end]))
        np.testing.assert_allclose(window, source[row.start:row.end], rtol=1e-3, atol=1e-3)
    np.testing.assert_array_equal(database.mean, np.load(dataset / "Mean.npy"))
    np.testing.assert_array_equal(database.std, np.load(dataset / "Std.npy"))


def test_cap_per_script_is_seeded_and_windows_crop_centred(dataset, tmp_path):
    first = build_database(dataset, tmp_path / "a", max_rows_per_script=2, max_window=20,
                           progress=False)
    again = build_database(dataset, tmp_path / "b", max_rows_per_script=2, max_window=20,
                           progress=False)
    assert first.rows == again.rows
    walks = [r for r in first.rows if r.script == "walk forward"]
    assert len(walks) == 2 and len({r.motion_id for r in walks}) == 2
    assert sorted(r.script for r in first.rows if r.script != "walk forward") == \
        ["kick", "raise left hand", "run forward", "turn left"]
    assert first.lengths.max() <= 20
    (raise_row,) = rows_by(first, "raise_kick", "raise left hand")
    assert (first.rows[raise_row].start, first.rows[raise_row].end) == (2, 22)  # of [0, 25)
    np.testing.assert_array_equal(first.window(raise_row),
                                  half(features_of("raise_kick", 60)[2:22]))


def test_query_finds_the_meaning_and_orders_by_similarity(database):
    walk, arm = database.query(["walk forwards", "raise the left arm"], k=len(database))
    assert walk[0].script == "walk forward" and walk[0].similarity > 0.9
    assert arm[0].script == "raise left hand"
    assert arm[0].similarity > next(h.similarity for h in arm if h.script == "kick")
    for hits in (walk, arm):
        similarities = [h.similarity for h in hits]
        assert similarities == sorted(similarities, reverse=True)
        assert sorted(h.row for h in hits) == list(range(len(database)))
    (top3,) = database.query(["walk forwards"], k=3)
    assert [h.row for h in top3] == [h.row for h in walk[:3]]
    assert all(h.motion_id != "wave_t" for h in walk)  # the test split never answers


def test_identical_scripts_tie_break_on_length_then_row_index(database):
    lengths = {r.motion_id: int(database.lengths[i]) for i, r in enumerate(database.rows)
               if r.script == "walk forward"}
    assert lengths == {"walk_a": 40, "walk_c": 50, "walk_d": 30, "walk_e": 45}
    for target, winner in ((31, "walk_d"), (49, "walk_c"), (42, "walk_a"), (46, "walk_e")):
        (hits,) = database.query(["walk forward"], k=4, target_lengths=[target])
        assert hits[0].motion_id == winner, target
        gaps = [abs(h.length - target) for h in hits]
        assert gaps == sorted(gaps)
    (hits,) = database.query(["walk forward"], k=4)
    assert [h.row for h in hits] == sorted(h.row for h in hits)


def test_reference_motion_lays_windows_out_in_script_order(database):
    motion, hits = database.reference_motion(["raise left hand", "walk forward"], 60)
    assert motion.shape == (60, DIM) and motion.dtype == np.float32
    assert [h.script for h in hits] == ["raise left hand", "walk forward"]
    # 25 frames of raise looped into a 30-frame share; walk_d is exactly 30 frames long.
    raise_window = half(features_of("raise_kick", 60)[0:25])
    np.testing.assert_array_equal(motion[:30], raise_window[np.arange(30) % 25])
    assert hits[1].motion_id == "walk_d"
    np.testing.assert_array_equal(motion[30:], half(features_of("walk_d", 30)))
    swapped, hits = database.reference_motion(["walk forward", "raise left hand"], 60)
    np.testing.assert_array_equal(swapped[:30], motion[30:])
    # " + " joins simultaneous actions into one script: two shares, not three.
    motion, hits = database.reference_motion(["walk forward + turn left", "kick"], 41)
    assert motion.shape == (41, DIM) and len(hits) == 2 and hits[1].script == "kick"


def test_reference_motion_with_rng_draws_among_top_k(database):
    (top,) = database.query(["walk forward"], k=3, target_lengths=[40])
    rng = np.random.default_rng(0)
    drawn = {database.reference_motion(["walk forward"], 40, k=3, rng=rng)[1][0].row
             for _ in range(20)}
    assert drawn <= {h.row for h in top} and len(drawn) > 1
    assert database.reference_motion(["walk forward"], 40, k=3)[1][0].row == top[0].row


def test_fit_window_crops_centred_and_loops():
    window = np.arange(10, dtype=np.float32)[:, None]
    assert fit_window(window, 4)[:, 0].tolist() == [3, 4, 5, 6]
    assert fit_window(window, 13)[:, 0].tolist() == list(range(10)) + [0, 1, 2]
    assert fit_window(window, 10)[:, 0].tolist() == list(range(10))


def test_save_load_round_trip(database, tmp_path):
    database.save(tmp_path / "copy")
    loaded = MotionDatabase.load(tmp_path / "copy")
    assert loaded.rows == database.rows and loaded.settings == database.settings
    for name in ("script_embeddings", "caption_embeddings", "motions", "offsets", "lengths",
                 "mean", "std"):
        a, b = getattr(loaded, name), getattr(database, name)
        assert a.dtype == b.dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert loaded.query(["kick"], k=3) == database.query(["kick"], k=3)


def corrupt_truncated(folder):
    data = (folder / TENSORS_FILE).read_bytes()
    (folder / TENSORS_FILE).write_bytes(data[:len(data) // 2])


def corrupt_version(folder):
    meta = json.loads((folder / META_FILE).read_text())
    meta["format_version"] = FORMAT_VERSION + 98
    (folder / META_FILE).write_text(json.dumps(meta))


def corrupt_meta_key(folder):
    meta = json.loads((folder / META_FILE).read_text())
    del meta["rows"]
    (folder / META_FILE).write_text(json.dumps(meta))


def corrupt_tensor_key(folder):
    tensors = load_file(str(folder / TENSORS_FILE))
    del tensors["lengths"]
    save_file(tensors, str(folder / TENSORS_FILE))


def corrupt_lengths(folder):
    tensors = load_file(str(folder / TENSORS_FILE))
    tensors["lengths"] = tensors["lengths"] + 1
    save_file(tensors, str(folder / TENSORS_FILE))


def corrupt_json(folder):
    (folder / META_FILE).write_text("{")


@pytest.mark.parametrize("corrupt, message", [
    (corrupt_truncated, "database.safetensors is corrupt"),
    (corrupt_version, f"format version {FORMAT_VERSION + 98}"),
    (corrupt_meta_key, r"missing keys \['rows'\]"),
    (corrupt_tensor_key, "expected .*'lengths'"),
    (corrupt_lengths, "lengths disagree"),
    (corrupt_json, "not valid JSON"),
])
def test_corrupt_databases_fail_clearly(database, tmp_path, corrupt, message):
    database.save(tmp_path / "db")
    MotionDatabase.load(tmp_path / "db")
    corrupt(tmp_path / "db")
    with pytest.raises(ValueError, match=message):
        MotionDatabase.load(tmp_path / "db")


def test_missing_folder_and_files_name_the_path(database, tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "nowhere")):
        MotionDatabase.load(tmp_path / "nowhere")
    database.save(tmp_path / "db")
    (tmp_path / "db" / META_FILE).unlink()
    with pytest.raises(FileNotFoundError, match=META_FILE):
        MotionDatabase.load(tmp_path / "db")


def test_dataset_without_scripts_uses_captions(tmp_path):
    train = {"x1": (40, ["a man walks forward.", "a man walks forward.", "a person waves."],
                    None, None),
             "x2": (100, ["a person jumps up.#x/NOUN#1.0#3.0"], None, None),
             "x3": (40, ["a person walks then turns around."], None, None)}
    root = write_dataset(tmp_path / "hml", train, scripts=False, spans=False, missing=())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no scripts/, so no missing-spans warning either
        plain = build_database(root, tmp_path / "a", progress=False)
    assert [(r.motion_id, r.script, r.start, r.end) for r in plain.rows] == [
        ("x1", "a man walks forward.", 0, 40), ("x1", "a person waves.", 0, 40),
        ("x2", "a person jumps up.", 20, 60),  # its caption covers seconds 1-3 at 20 fps
        ("x3", "a person walks then turns around.", 0, 40)]
    assert all(r.caption == r.script for r in plain.rows)
    split = build_database(root, tmp_path / "b", progress=False,
                           decompose=lambda caption: caption.rstrip(".").split(" then "))
    assert [(r.script, r.start, r.end) for r in split.rows if r.motion_id == "x3"] == [
        ("a person walks", 0, 20), ("turns around", 20, 40)]
    assert split.settings["decompose"] is True


def test_scripts_without_spans_file_split_evenly_with_a_warning(tmp_path):
    root = write_dataset(tmp_path / "ds", {"raise_kick": TRAIN["raise_kick"]}, spans=False)
    with pytest.warns(UserWarning, match="script_spans.json missing"):
        database = build_database(root, tmp_path / "db", progress=False)
    assert [(r.script, r.start, r.end) for r in database.rows] == [
        ("raise left hand", 0, 30), ("kick", 30, 60)]
    assert database.settings["spans"] == "even"


def test_span_count_must_match_scripts(tmp_path):
    frames, captions, scripts, _ = TRAIN["raise_kick"]
    root = write_dataset(tmp_path / "ds", {"raise_kick": (frames, captions, scripts, [[0, 60]])})
    with pytest.raises(ValueError, match="1 script spans for 2 scripts"):
        build_database(root, tmp_path / "db", progress=False)


def test_command_line_build_query_and_errors(dataset, tmp_path, capsys):
    out = tmp_path / "db"
    assert main(["build-db", "--dataset", str(dataset), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    for line in ("rows            8", "unique scripts  5", "size on disk", "build time",
                 "load time"):
        assert line in printed, line
    assert main(["query-db", "--database", str(out), "walk forwards", "raise the left arm"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0] == '"walk forwards"' and "'walk forward'" in printed[1]
    assert printed[4] == '"raise the left arm"' and "'raise left hand'" in printed[5]
    assert main(["query-db", "--database", str(tmp_path / "nowhere"), "kick"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and error[0].startswith("error:") and "nowhere" in error[0]
    assert main(["build-db", "--dataset", str(tmp_path / "none"), "--out", str(out)]) == 2
    assert "train.txt not found" in capsys.readouterr().err
