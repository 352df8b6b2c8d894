"""The text-motion evaluator of Guo et al. 2022 (HumanML3D), for R-Precision, FID, MM-Dist.

Architecture, parameter names and shapes follow the reference ``networks/modules.py`` so
the official checkpoints load strictly (``load_official_evaluator``):

* ``TextEncoderBiGRUCo``: per token, word vector + Linear(POS one-hot), a bidirectional
  GRU over the packed sentence, both final hidden states -> the co-embedding (512-d).
* ``MovementConvEncoder``: two stride-2 convolutions over the features without the four
  foot-contact channels, one "movement" vector per ``unit_length`` = 4 frames.
* ``MotionEncoderBiGRUCo``: a bidirectional GRU over the movements (length // 4) -> the
  co-embedding.

Training (``train_evaluator``) is the reference's contrastive objective
(``train_tex_mot_match.py``): on the Euclidean distance d between text and motion
embeddings, L = mean(d_pos^2) + mean(max(0, margin - d_neg)^2) with margin 10, the negative
of each text being the motion of another pair of the batch (a random cyclic shift). Three
deliberate differences from the reference, each simpler or safer here:

* the movement encoder is trained jointly, end to end; Guo et al. pre-train it as a
  convolutional autoencoder and freeze it (``.detach()``) while the GRUs train;
* a shifted pair whose caption or motion equals the positive's is not used as a negative,
  and the shift is never 0 (the reference draws it from [0, B - 1), so now and then every
  "negative" of a batch is its positive);
* our word vectors are MiniLM's wordpiece embeddings, not GloVe (``runtime.evaluation.word_vectors``),
  so figures from our evaluator are comparable with each other, not with published ones.

Files of an evaluator folder: ``config.json`` (format version, ``EvaluatorConfig``,
training info), ``evaluator.safetensors`` (the three networks, float32 or float16: the
shipped ``assets/evaluator`` is float16 to keep the repository small, and loading upcasts
to float32), ``normalizer.safetensors``
(the Mean/Std its inputs are normalised with, which need not be the generator's), and for a
GloVe evaluator ``word_vectors.safetensors`` + ``words.json``.
"""
from __future__ import annotations

import json
import random
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

from ..data.dataset import MAX_MOTION_FRAMES
from ..motion.features import Normalizer
from .word_vectors import POS_DIM, GloveVectors, MiniLMWordVectors, WordVectorizer

FORMAT_VERSION = 1
WEIGHTS, NORMALIZER, CONFIG = "evaluator.safetensors", "normalizer.safetensors", "config.json"
WORD_VECTORS, WORDS = "word_vectors.safetensors", "words.json"
OFFICIAL_PARTS = ("text_encoder", "movement_encoder", "motion_encoder")


@dataclass(frozen=True)
class EvaluatorConfig:
    """Sizes default to the official T2M evaluator's, except the 384-d MiniLM words."""
    feature_dim: int = 263          # motion features per frame (251 for KIT-ML)
    foot_contact_dim: int = 4       # trailing channels the movement encoder does not see
    word_embedding: str = "minilm"  # "minilm" (ours) or "glove" (official checkpoints)
    word_dim: int = 384             # 300 for GloVe
    pos_dim: int = POS_DIM          # the official 15 POS categories
    text_hidden: int = 512          # dim_text_hidden
    movement_hidden: int = 512      # dim_movement_enc_hidden
    movement_latent: int = 512      # dim_movement_latent
    motion_hidden: int = 1024       # dim_motion_hidden
    embedding_dim: int = 512        # dim_coemb_hidden: the shared text-motion space
    max_text_len: int = 20          # words kept per caption, before sos/eos
    unit_length: int = 4            # frames per movement: the conv stack's down-sampling
    max_motion_length: int = MAX_MOTION_FRAMES  # longer motions are cropped
    min_motion_length: int = 40     # shorter motions are not used for training or sanity

    @property
    def movement_input(self) -> int:
        return self.feature_dim - self.foot_contact_dim

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "EvaluatorConfig":
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown evaluator config keys {sorted(unknown)}")
        return cls(**data)

    @classmethod
    def official(cls, dataset: str = "t2m") -> "EvaluatorConfig":
        """The released evaluators: ``t2m`` (HumanML3D, 263 features) or ``kit`` (251)."""
        dims = {"t2m": 263, "kit": 251}
        if dataset not in dims:
            raise ValueError(f"dataset must be 't2m' or 'kit', got {dataset!r}")
        # KIT-ML's shortest training motions are 24 frames (the reference's min_motion_len).
        return cls(feature_dim=dims[dataset], word_embedding="glove", word_dim=300,
                   min_motion_length=40 if dataset == "t2m" else 24)


def _init_weight(module: nn.Module) -> None:
    # The reference's init_weight: Xavier-normal weights, zero biases.
    if isinstance(module, (nn.Conv1d, nn.Linear, nn.ConvTranspose1d)):
        nn.init.xavier_normal_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)


def _head(hidden: int, output: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(hidden * 2, hidden), nn.LayerNorm(hidden),
                         nn.LeakyReLU(0.2, inplace=True), nn.Linear(hidden, output))


def _last_hidden(gru: nn.GRU, inputs: torch.Tensor, lengths: torch.Tensor,
                 hidden: torch.Tensor) -> torch.Tensor:
    """Both directions' final states of a packed bidirectional GRU -> (B, 2H)."""
    packed = pack_padded_sequence(inputs, lengths.cpu(), batch_first=True,
                                  enforce_sorted=False)
    _, last = gru(packed, hidden.repeat(1, inputs.shape[0], 1))        # (2, B, H)
    return torch.cat([last[0], last[1]], dim=-1)                       # (B, 2H)


class TextEncoderBiGRUCo(nn.Module):
    def __init__(self, word_size: int, pos_size: int, hidden_size: int, output_size: int):
        super().__init__()
        self.pos_emb = nn.Linear(pos_size, word_size)
        self.input_emb = nn.Linear(word_size, hidden_size)
        self.gru = nn.GRU(hidden_size, hidden_size, batch_first=True, bidirectional=True)
        self.output_net = _head(hidden_size, output_size)
        for part in (self.pos_emb, self.input_emb, self.output_net):
            part.apply(_init_weight)
        self.hidden = nn.Parameter(torch.randn(2, 1, hidden_size))

    def forward(self, word_embs: torch.Tensor, pos_onehot: torch.Tensor,
                cap_lens: torch.Tensor) -> torch.Tensor:
        # word_embs (B, L, Dw), pos_onehot (B, L, P), cap_lens (B,) -> (B, output_size)
        inputs = self.input_emb(word_embs + self.pos_emb(pos_onehot))  # (B, L, H)
        return self.output_net(_last_hidden(self.gru, inputs, cap_lens, self.hidden))


class MovementConvEncoder(nn.Module):
    def __init__(self, input_size: int, hidden_size: int, output_size: int):
        super().__init__()
        self.main = nn.Sequential(
            nn.Conv1d(input_size, hidden_size, 4, 2, 1), nn.Dropout(0.2, inplace=True),
            nn.LeakyReLU(0.2, inplace=True),
            nn.Conv1d(hidden_size, output_size, 4, 2, 1), nn.Dropout(0.2, inplace=True),
            nn.LeakyReLU(0.2, inplace=True))
        self.out_net = nn.Linear(output_size, output_size)
        self.main.apply(_init_weight)
        self.out_net.apply(_init_weight)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        # inputs (B, T, D) -> movements (B, T // 4, output_size)
        outputs = self.main(inputs.permute(0, 2, 1)).permute(0, 2, 1)  # (B, T // 4, O)
        return self.out_net(outputs)


class MotionEncoderBiGRUCo(nn.Module):
    def __init__(self, input_size: int, hidden_size: int, output_size: int):
        super().__init__()
        self.input_emb = nn.Linear(input_size, hidden_size)
        self.gru = nn.GRU(hidden_size, hidden_size, batch_first=True, bidirectional=True)
        self.output_net = _head(hidden_size, output_size)
        self.input_emb.apply(_init_weight)
        self.output_net.apply(_init_weight)
        self.hidden = nn.Parameter(torch.randn(2, 1, hidden_size))

    def forward(self, inputs: torch.Tensor, m_lens: torch.Tensor) -> torch.Tensor:
        # inputs (B, T', D) movements, m_lens (B,) in movements -> (B, output_size)
        embedded = self.input_emb(inputs)                              # (B, T', H)
        return self.output_net(_last_hidden(self.gru, embedded, m_lens, self.hidden))


class EvaluatorNetworks(nn.Module):
    """The three encoders; their state dict is the official one with a part prefix."""

    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        self.config = config
        self.text_encoder = TextEncoderBiGRUCo(config.word_dim, config.pos_dim,
                                               config.text_hidden, config.embedding_dim)
        self.movement_encoder = MovementConvEncoder(config.movement_input, config.movement_hidden,
                                                    config.movement_latent)
        self.motion_encoder = MotionEncoderBiGRUCo(config.movement_latent, config.motion_hidden,
                                                   config.embedding_dim)

    def encode_texts(self, words: torch.Tensor, pos: torch.Tensor,
                     lengths: torch.Tensor) -> torch.Tensor:
        return self.text_encoder(words, pos, lengths)                  # (B, E)

    def encode_motions(self, motion: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """Normalised motion (B, T, F) with every channel, lengths (B,) multiples of 4."""
        movements = self.movement_encoder(motion[..., :self.config.movement_input])  # (B, T/4, M)
        return self.motion_encoder(movements, lengths // self.config.unit_length)   # (B, E)


def _motion_batch(motions: list[np.ndarray], config: EvaluatorConfig
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised, cropped motions -> zero-padded (B, N, F) and lengths (B,).

    The reference pads every motion with zeros to 196 frames. The convolutions read at most
    two frames past a motion's last unit, so padding to the longest + 4 (capped at 196)
    gives the same embedding for each motion whatever else is in the batch.
    """
    lengths = [len(m) for m in motions]
    frames = min(max(lengths) + config.unit_length, config.max_motion_length)
    batch = np.zeros((len(motions), frames, config.feature_dim), np.float32)  # (B, N, F)
    for row, motion in zip(batch, motions):
        row[:len(motion)] = motion
    return torch.from_numpy(batch), torch.tensor(lengths, dtype=torch.long)


class Evaluator:
    """The trained encoders with their word vectors and normaliser; eval mode, CPU or GPU."""

    def __init__(self, config: EvaluatorConfig, networks: EvaluatorNetworks,
                 vectorizer: WordVectorizer, normalizer: Normalizer, info: dict | None = None,
                 device: str = "cpu"):
        if vectorizer.dim != config.word_dim:
            raise ValueError(f"the word vectors are {vectorizer.dim}-d, the evaluator expects "
                             f"{config.word_dim}")
        if np.shape(normalizer.mean) != (config.feature_dim,):
            raise ValueError(f"the normaliser has {np.shape(normalizer.mean)} features, the "
                             f"evaluator expects ({config.feature_dim},)")
        self.config, self.vectorizer, self.normalizer = config, vectorizer, normalizer
        self.info = info or {}
        self.device = torch.device(device)
        self.networks = networks.to(self.device).eval()

    # ------------------------------------------------------------------ inputs
    def text_tensors(self, records) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(caption, tokens) pairs or TextRecords -> words (B, L, Dw), POS (B, L, 15),
        lengths (B,) with L = max_text_len + 2."""
        sentences = [self.vectorizer.sentence(_tokens(r), self.config.max_text_len)
                     for r in records]
        words = torch.from_numpy(np.stack([s[0] for s in sentences]))  # (B, L, Dw)
        pos = torch.from_numpy(np.stack([s[1] for s in sentences]))    # (B, L, 15)
        lengths = torch.tensor([s[2] for s in sentences], dtype=torch.long)
        return words, pos, lengths

    def prepare_motion(self, features: np.ndarray) -> np.ndarray:
        """Raw features (T, F) -> normalised, the first max_motion_length frames, cut down
        to a multiple of unit_length (the reference crops at a random start; we keep the
        start so the embedding is deterministic)."""
        features = np.asarray(features, np.float32)
        if features.ndim != 2 or features.shape[1] != self.config.feature_dim:
            raise ValueError(f"expected motion features (T, {self.config.feature_dim}), "
                             f"got {features.shape}")
        unit = self.config.unit_length
        frames = min(len(features), self.config.max_motion_length) // unit * unit
        if frames == 0:
            raise ValueError(f"a motion needs at least {unit} frames, got {len(features)}")
        return self.normalizer.normalize(features[:frames]).astype(np.float32)

    # ------------------------------------------------------------------ embeddings
    @torch.inference_mode()
    def embed_texts(self, records, batch_size: int = 256) -> np.ndarray:
        """(caption, tokens) pairs or TextRecords -> (N, E). The tokens (``walk/VERB``, a
        tuple or the text file's space-separated field) are what counts, as in the reference."""
        out = [np.zeros((0, self.config.embedding_dim), np.float32)]
        records = list(records)
        for start in range(0, len(records), batch_size):
            words, pos, lengths = self.text_tensors(records[start:start + batch_size])
            emb = self.networks.encode_texts(words.to(self.device), pos.to(self.device), lengths)
            out.append(emb.float().cpu().numpy())                      # (b, E)
        return np.concatenate(out)

    @torch.inference_mode()
    def embed_motions(self, motions, batch_size: int = 64) -> np.ndarray:
        """Raw (unnormalised) features, a list of (T, F) -> (N, E), batched by length."""
        prepared = [self.prepare_motion(m) for m in motions]
        out = np.zeros((len(prepared), self.config.embedding_dim), np.float32)  # (N, E)
        order = sorted(range(len(prepared)), key=lambda i: len(prepared[i]))
        for start in range(0, len(order), batch_size):
            rows = order[start:start + batch_size]
            motion, lengths = _motion_batch([prepared[i] for i in rows], self.config)  # (b, N, F)
            emb = self.networks.encode_motions(motion.to(self.device), lengths)
            out[rows] = emb.float().cpu().numpy()
        return out

    # ------------------------------------------------------------------ files
    def save(self, folder: str | Path, *, half: bool = False) -> None:
        """Write the folder ``load_evaluator`` reads; ``half`` stores the weights as float16
        (half the size; the embeddings move by about 1e-3 of their scale)."""
        from safetensors.numpy import save_file as save_numpy
        from safetensors.torch import save_file
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        dtype = torch.float16 if half else torch.float32
        state = {k: v.detach().cpu().to(dtype).contiguous()
                 for k, v in self.networks.state_dict().items()}
        save_file(state, str(folder / WEIGHTS), metadata={"format": "amd-evaluator"})
        save_numpy({"mean": np.ascontiguousarray(self.normalizer.mean, np.float32),
                    "std": np.ascontiguousarray(self.normalizer.std, np.float32)},
                   str(folder / NORMALIZER))
        if isinstance(self.vectorizer, GloveVectors):
            save_numpy({"vectors": self.vectorizer.vectors}, str(folder / WORD_VECTORS))
            (folder / WORDS).write_text(json.dumps(
                {w: int(i) for w, i in self.vectorizer.word_to_index.items()}))
        elif not isinstance(self.vectorizer, MiniLMWordVectors):
            raise ValueError(f"cannot save word vectors of kind {self.vectorizer.kind!r}")
        (folder / CONFIG).write_text(json.dumps(
            {"format_version": FORMAT_VERSION, "evaluator": self.config.to_dict(),
             "info": self.info}, indent=2))


def _tokens(record) -> tuple[str, ...]:
    tokens = record.tokens if hasattr(record, "tokens") else record[1]
    # A string is the text file's token field ("a/DET man/NOUN"), not a list of characters.
    return tuple(tokens.split() if isinstance(tokens, str) else tokens)


def _require(path: Path) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"evaluator file missing: {path}")
    return path


def _read_safetensors(path: Path) -> dict:
    from safetensors import SafetensorError
    from safetensors.numpy import load_file
    _require(path)
    try:
        return load_file(str(path))
    except (SafetensorError, OSError) as error:
        raise ValueError(f"{path} is corrupt ({error})") from None


def _load_state(networks: EvaluatorNetworks, state: dict, source: str) -> None:
    try:
        networks.load_state_dict(state, strict=True)
    except RuntimeError as error:
        summary = " ".join(str(error).split())
        raise ValueError(f"{source} does not match the evaluator config: {summary}") from None


def load_evaluator(folder: str | Path, device: str = "cpu") -> Evaluator:
    """Strict load of a folder written by ``Evaluator.save`` / ``train_evaluator``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"evaluator folder not found: {folder}")
    config_path = _require(folder / CONFIG)
    try:
        saved = json.loads(config_path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{config_path} is not valid JSON ({error.msg})") from None
    if not isinstance(saved, dict) or saved.get("format_version") != FORMAT_VERSION:
        version = saved.get("format_version") if isinstance(saved, dict) else None
        raise ValueError(f"{config_path}: evaluator format {version!r}, this code reads "
                         f"format {FORMAT_VERSION}")
    try:
        config = EvaluatorConfig.from_dict(saved.get("evaluator", {}))
    except TypeError as error:
        raise ValueError(f"{config_path}: bad evaluator config ({error})") from None
    networks = EvaluatorNetworks(config)
    # float16 files (the shipped evaluator) run in float32: same code path, CPU-friendly.
    weights = {k: torch.from_numpy(v).float()
               for k, v in _read_safetensors(folder / WEIGHTS).items()}
    _load_state(networks, weights, str(folder / WEIGHTS))
    stats = _read_safetensors(folder / NORMALIZER)
    if set(stats) != {"mean", "std"} or stats["mean"].shape != (config.feature_dim,) \
            or stats["std"].shape != (config.feature_dim,):
        raise ValueError(f"{folder / NORMALIZER} does not hold Mean/Std of "
                         f"{config.feature_dim} features")
    if config.word_embedding == "minilm":
        vectorizer: WordVectorizer = MiniLMWordVectors()
    elif config.word_embedding == "glove":
        table = _read_safetensors(folder / WORD_VECTORS)
        try:
            words = json.loads(_require(folder / WORDS).read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{folder / WORDS} is not valid JSON ({error.msg})") from None
        if set(table) != {"vectors"} or not isinstance(words, dict):
            raise ValueError(f"{folder}: GloVe files hold no 'vectors' table or word index")
        vectorizer = GloveVectors(table["vectors"], words)
    else:
        raise ValueError(f"{config_path}: unknown word embedding {config.word_embedding!r}")
    return Evaluator(config, networks, vectorizer, Normalizer(stats["mean"], stats["std"]),
                     saved.get("info", {}), device)


def load_official_evaluator(checkpoint_path: str | Path, glove_dir: str | Path,
                            meta_dir: str | Path, dataset: str = "t2m",
                            device: str = "cpu") -> Evaluator:
    """The released Guo et al. evaluator, as the text-to-motion papers (MDM, T2M-GPT) use it.

    With MDM's README layout (files from the text-to-motion repository):

    * ``checkpoint_path``: ``./t2m/text_mot_match/model/finest.tar`` (``./kit/...`` for
      KIT-ML), a torch file with the state dicts ``text_encoder``, ``movement_encoder``,
      ``motion_encoder``; read with ``weights_only=True``, which refuses arbitrary objects;
    * ``glove_dir``: ``./glove/`` with ``our_vab_data.npy`` (N, 300) and ``our_vab_idx.pkl``
      (word -> row), the pickle read by an unpickler that refuses every class;
    * ``meta_dir``: ``./t2m/Comp_v6_KLD01/meta/`` with ``mean.npy`` and ``std.npy`` (the
      evaluator's own normaliser; MDM's copies ``t2m_mean.npy`` / ``t2m_std.npy`` also work);
    * the motions themselves come from ``./dataset/HumanML3D`` (``./dataset/KIT-ML``).
    """
    config = EvaluatorConfig.official(dataset)
    path = Path(checkpoint_path)
    if not path.is_file():
        raise FileNotFoundError(f"official evaluator checkpoint not found: {path}")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises UnpicklingError, RuntimeError, EOFError...
        summary = " ".join(str(error).split())[:300]
        raise ValueError(f"{path} is not a plain torch checkpoint ({summary})") from None
    missing = [p for p in OFFICIAL_PARTS
               if not isinstance(checkpoint, dict) or not isinstance(checkpoint.get(p), dict)]
    if missing:
        raise ValueError(f"{path} has no state dict for {', '.join(missing)}")
    networks = EvaluatorNetworks(config)
    state = {f"{part}.{key}": value for part in OFFICIAL_PARTS
             for key, value in checkpoint[part].items()}
    _load_state(networks, state, str(path))

    meta = Path(meta_dir)
    stats = []
    for name in ("mean", "std"):
        candidates = [meta / f"{name}.npy", meta / f"{dataset}_{name}.npy"]
        found = next((p for p in candidates if p.is_file()), None)
        if found is None:
            raise FileNotFoundError(f"evaluator normaliser missing: {candidates[0]}")
        stats.append(np.load(found, allow_pickle=False).astype(np.float32))
        if stats[-1].shape != (config.feature_dim,):
            raise ValueError(f"{found}: shape {stats[-1].shape}, expected ({config.feature_dim},)")
    info = {"source": "official", "checkpoint": str(path), "dataset": dataset}
    return Evaluator(config, networks, GloveVectors.from_dir(glove_dir), Normalizer(*stats),
                     info, device)


# ---------------------------------------------------------------------- training
def contrastive_loss(text_emb: torch.Tensor, motion_emb: torch.Tensor, negative: torch.Tensor,
                     shift: int, margin: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Guo et al.'s loss on Euclidean distances: (positive, negative) terms.

    ``negative (B,)`` marks the texts whose shifted motion (index i + shift) is a real
    mismatch; the others add nothing to the negative term.
    """
    positive = nn.functional.pairwise_distance(text_emb, motion_emb)            # (B,)
    shifted = torch.roll(motion_emb, -shift, dims=0)                           # (B, E)
    distance = nn.functional.pairwise_distance(text_emb, shifted)              # (B,)
    push = torch.clamp(margin - distance, min=0.0) ** 2 * negative             # (B,)
    return (positive ** 2).mean(), push.mean()


def _training_crop(motion: np.ndarray, config: EvaluatorConfig, rng: random.Random) -> np.ndarray:
    """Text2MotionDatasetV2's crop: whole units, one unit shorter one time in three, at a
    random start, at most max_motion_length frames."""
    unit = config.unit_length
    units = min(len(motion), config.max_motion_length) // unit
    if units > 1 and rng.random() < 1 / 3:
        units -= 1
    start = rng.randrange(len(motion) - units * unit + 1)
    return motion[start:start + units * unit]


def _grouped(entries) -> list[list[tuple[str, np.ndarray, object]]]:
    """Dataset entries (one per caption) grouped per motion, so each motion is drawn
    equally often whatever its number of captions, as in the reference loader."""
    groups: dict[str, list] = {}
    for entry in entries:
        groups.setdefault(entry[0], []).append(entry)
    return list(groups.values())


def train_evaluator(dataset_root: str | Path, out_dir: str | Path,
                    config: EvaluatorConfig = EvaluatorConfig(), steps: int = 3000,
                    batch_size: int = 32, seed: int = 0, progress: bool = True, *,
                    lr: float = 1e-4, margin: float = 10.0,
                    vectorizer: WordVectorizer | None = None, half: bool = False) -> dict:
    """Train on the dataset's train split, save to ``out_dir``; returns the loss curves.

    Each step draws ``batch_size`` distinct motions, one random caption each, a random crop
    (``_training_crop``); Adam at ``lr`` (1e-4 in the reference) on ``contrastive_loss``.
    """
    from tqdm import tqdm

    from ..data.dataset import MotionDataset
    data = MotionDataset(dataset_root, "train", normalize=False,
                         min_length=config.min_motion_length, max_length=10 ** 9)
    groups = _grouped(data.entries)
    if len(groups) < 2:
        raise ValueError(f"{dataset_root}: the train split needs at least 2 motions of "
                         f"{config.min_motion_length}+ frames, has {len(groups)}")
    vectorizer = vectorizer or MiniLMWordVectors()
    config = replace(config, feature_dim=data.layout.dim, word_dim=vectorizer.dim,
                     word_embedding=vectorizer.kind)
    torch.manual_seed(seed)
    rng = random.Random(seed)
    evaluator = Evaluator(config, EvaluatorNetworks(config), vectorizer, data.normalizer)
    networks = evaluator.networks.train()
    optimizer = torch.optim.Adam(networks.parameters(), lr=lr)
    batch_size = min(batch_size, len(groups))
    history: dict[str, list[float]] = {"loss": [], "loss_pos": [], "loss_neg": []}
    began = time.time()
    bar = tqdm(range(steps), desc="evaluator", unit="step", disable=not progress)
    for step in bar:
        picked = [rng.choice(groups[g]) for g in rng.sample(range(len(groups)), batch_size)]
        motions = [evaluator.normalizer.normalize(_training_crop(m, config, rng))
                   for _, m, _ in picked]
        motion, lengths = _motion_batch(motions, config)                        # (B, N, F), (B,)
        words, pos, cap_lens = evaluator.text_tensors([r for _, _, r in picked])  # (B, 22, Dw)
        shift = rng.randrange(1, batch_size)
        partner = [(i + shift) % batch_size for i in range(batch_size)]
        negative = torch.tensor([picked[i][0] != picked[j][0]
                                 and picked[i][2].caption != picked[j][2].caption
                                 for i, j in enumerate(partner)], dtype=torch.float32)  # (B,)
        text_emb = networks.encode_texts(words, pos, cap_lens)                 # (B, E)
        motion_emb = networks.encode_motions(motion, lengths)                  # (B, E)
        loss_pos, loss_neg = contrastive_loss(text_emb, motion_emb, negative, shift, margin)
        loss = loss_pos + loss_neg
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        for key, value in (("loss", loss), ("loss_pos", loss_pos), ("loss_neg", loss_neg)):
            history[key].append(value.item())
        if step % 20 == 0:
            bar.set_postfix(loss=f"{history['loss'][-1]:.3f}",
                            pos=f"{history['loss_pos'][-1]:.3f}",
                            neg=f"{history['loss_neg'][-1]:.3f}")
    networks.eval()
    tail = max(1, min(100, steps))
    evaluator.info = {"dataset": str(dataset_root), "steps": steps, "batch_size": batch_size,
                      "seed": seed, "lr": lr, "margin": margin,
                      "seconds": round(time.time() - began, 1),
                      "final_loss": float(np.mean(history["loss"][-tail:])) if steps else None,
                      "movement_encoder": "trained jointly (no autoencoder pre-training)"}
    evaluator.save(out_dir, half=half)
    return {**history, "seconds": evaluator.info["seconds"]}


# ---------------------------------------------------------------------- sanity
def sanity_check(evaluator: Evaluator, dataset_root: str | Path, split: str = "test",
                 batch_size: int = 32, seed: int = 0) -> dict:
    """R-Precision of real captions against real motions, and with the captions shuffled.

    One random caption per motion (a motion twice in a batch would make retrieval
    ambiguous). A working evaluator is far above chance (k / batch_size) on real pairs and
    at chance on shuffled ones.
    """
    from . import metrics
    from ..data.dataset import MotionDataset
    data = MotionDataset(dataset_root, split, normalize=False,
                         min_length=evaluator.config.min_motion_length, max_length=10 ** 9)
    rng = random.Random(seed)
    picked = [rng.choice(group) for group in _grouped(data.entries)]
    if len(picked) < batch_size:
        raise ValueError(f"the {split} split has {len(picked)} motions of "
                         f"{evaluator.config.min_motion_length}+ frames; R-Precision needs "
                         f"{batch_size}")
    texts = evaluator.embed_texts([r for _, _, r in picked])                   # (N, E)
    motions = evaluator.embed_motions([m for _, m, _ in picked])               # (N, E)
    shuffled = texts[np.random.default_rng(seed + 1).permutation(len(texts))]    # (N, E)
    matched = metrics.r_precision(texts, motions, batch_size=batch_size, top_k=3,
                                  rng=np.random.default_rng(seed))
    control = metrics.r_precision(shuffled, motions, batch_size=batch_size, top_k=3,
                                  rng=np.random.default_rng(seed))
    return {"split": split, "motions": len(picked), "batch_size": batch_size,
            "r_precision": matched.tolist(), "r_precision_shuffled": control.tolist(),
            "chance": [k / batch_size for k in (1, 2, 3)],
            "matching_score": metrics.matching_score(texts, motions),
            "matching_score_shuffled": metrics.matching_score(shuffled, motions)}


def format_sanity(result: dict) -> str:
    row = "{:<26}" + " {:>7}" * 3 + "  {:>8}"
    lines = [f"{result['split']} split: {result['motions']} motions, one caption each, "
             f"batches of {result['batch_size']}",
             row.format("", "top-1", "top-2", "top-3", "MM-Dist")]
    for label, key, dist in (("real captions", "r_precision", "matching_score"),
                             ("shuffled captions", "r_precision_shuffled",
                              "matching_score_shuffled"),
                             ("chance", "chance", None)):
        mm = f"{result[dist]:.3f}" if dist else ""
        lines.append(row.format(label, *(f"{v:.3f}" for v in result[key]), mm))
    return "\n".join(line.rstrip() for line in lines)
