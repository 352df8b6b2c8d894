"""Training AMD: mixture routing, condition dropout, x0 + geometric losses, AdamW, EMA.

Each sample is routed to branch A or B at random (the paper's mixture of p_theta1 and
p_theta2). Condition dropout for classifier-free guidance: 10% of samples get c_l = ∅.
For branch B that keeps c_s and m, which is exactly the unconditional term of B_s;
another ``reference_drop`` share also loses c_s and m (the paper masks "the related
action information" too), so B also knows what to do when retrieval has nothing.

Runs on CPU, on one GPU, or on several processes/GPUs/machines under ``torchrun``
(DistributedDataParallel, gloo on CPU, nccl on CUDA): each rank draws its own batches from
a generator seeded by (seed, rank, step), so a resumed run continues the same stream.
Only rank 0 logs and writes checkpoints.
"""
from __future__ import annotations

import csv
import json
import math
import os
import random
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from .checkpoint import save_checkpoint
from ..data.dataset import MotionDataset
from .losses import LossWeights, diffusion_losses, snr_weights
from .network import AMDConfig, AMDNetwork
from .schedule import DiffusionSchedule, ScheduleConfig
from ..text.text_encoder import shared_encoder

# (motion_id, scripts, frames) -> raw reference features (frames, F) or None
ReferenceFn = Callable[[str, tuple[str, ...], int], "np.ndarray | None"]


@dataclass(frozen=True)
class TrainConfig:
    dataset: str
    out_dir: str
    model: AMDConfig = AMDConfig()
    schedule: ScheduleConfig = ScheduleConfig()
    losses: LossWeights = LossWeights()
    steps: int = 20_000
    batch_size: int = 32
    lr: float = 1e-4
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    warmup_steps: int = 500          # linear learning-rate warm-up, then constant
    cooldown_steps: int = 0          # the last N steps decay it linearly to 0 (WSD)
    ema_decay: float = 0.999         # reached after the EMA's own warm-up (see ema_decay_at)
    reference_share: float = 0.5     # share of samples routed to branch B
    cond_drop: float = 0.1           # c_l = ∅
    reference_drop: float = 0.05     # c_s and m dropped too (branch B)
    max_frames: int = AMDConfig.max_frames  # training crops: the model window
    min_frames: int = 20
    seed: int = 0
    log_every: int = 50
    checkpoint_every: int = 1000
    eval_samples: int = 32           # fixed evaluation batch size (0: none)
    check_samples: int = 32          # held-out motions for the x0 check per checkpoint (0: none)
    subset: int = 0                  # train on the first N motions only (the sanity check)
    bf16: bool = False               # bfloat16 autocast for the forward pass (CPU AMX, GPUs)
    threads: int = 0                 # torch intra-op threads (0: torch's default)
    init_from: str | None = None     # checkpoint to continue from when out_dir has no state
    device: str = "auto"
    loader_workers: int = 0          # processes building batches ahead (0: in the loop)
    time_limit: float = 0.0          # wall seconds: stop and save after this many (0: none)

    def to_dict(self) -> dict:
        return json.loads(json.dumps(asdict(self), default=str))


@dataclass
class TrainResult:
    steps: int
    losses: list[float] = field(default_factory=list)
    seconds: float = 0.0
    # The same fixed batch (samples, noise and timesteps spread over the whole schedule)
    # scored before training and with the final EMA weights: a like-for-like measure.
    initial_eval_loss: float = float("nan")
    final_eval_loss: float = float("nan")


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


DECOMPOSED_FILE = "scripts_decomposed.json"


def decomposed_scripts(dataset: MotionDataset) -> dict[str, tuple[str, ...]]:
    """Scripts for captions the dataset has none for (real HumanML3D, KIT-ML), decomposed
    once with the offline splitter and cached next to the dataset (or in AMD_CACHE when
    the dataset folder is read-only)."""
    missing = sorted({e[2].caption for e in dataset.entries if e[2].scripts is None})
    if not missing:
        return {}
    from ..text.decompose import decompose_many
    from ..data.sources import cache_dir
    import hashlib
    candidates = [dataset.root / DECOMPOSED_FILE,
                  cache_dir() / "decomposed" / (hashlib.sha256(str(dataset.root.resolve())
                                                               .encode()).hexdigest()[:16] + ".json")]
    cached: dict[str, list[str]] = {}
    for path in candidates:
        if path.is_file():
            cached.update(json.loads(path.read_text()))
    todo = [c for c in missing if c not in cached]
    if todo:
        cached.update(zip(todo, decompose_many(todo)))
        for path in candidates:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(cached, indent=0))
                break
            except OSError:
                continue
    return {c: tuple(cached[c]) for c in missing}


def cached_embeddings(root: Path, texts: list[str], encoder,
                      say: Callable[[str], None] | None = None) -> np.ndarray:
    """MiniLM embeddings of ``texts`` (N, 384), kept on disk beside the dataset (or in
    AMD_CACHE when it is read-only) under a hash of the texts: encoding the ~30,000 captions
    and scripts of a training set takes minutes on 2 cores, at every start or resume.
    ``say`` hears one line before an encoding that the cache did not spare (a first run sat
    silent for minutes before its progress bar, QA session 25)."""
    import hashlib
    from ..data.sources import cache_dir
    key = hashlib.sha256("\n".join(texts).encode()).hexdigest()[:20] + ".npy"
    candidates = [Path(root) / "text_embeddings" / key, cache_dir() / "text_embeddings" / key]
    for path in candidates:
        if path.is_file():
            vectors = np.load(path)
            if vectors.shape == (len(texts), 384):
                return vectors
    if say is not None:
        say(f"[train] encoding {len(texts):,} captions and scripts with MiniLM, once: "
            f"cached for later runs (a few minutes on 2 cores)")
    vectors = encoder.encode(texts)
    for path in candidates:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            np.save(path, vectors)
            break
        except OSError:
            continue
    return vectors


def _scripts_of(record, decomposed: dict, max_scripts: int) -> tuple[str, ...]:
    scripts = record.scripts or decomposed.get(record.caption) or (record.caption,)
    return tuple(scripts)[:max_scripts]


def conditioning_texts(dataset: MotionDataset, max_scripts: int, indices=None,
                       decomposed: dict | None = None) -> list[str]:
    """Every caption and script the batches of ``indices`` (default: all) condition on,
    sorted: what training encodes, and what an embedding table for it must hold."""
    if decomposed is None:
        decomposed = decomposed_scripts(dataset)
    records = [dataset.entries[i][2] for i in (range(len(dataset.entries)) if indices is None
                                               else indices)]
    texts = {r.caption for r in records}
    texts |= {s for r in records for s in _scripts_of(r, decomposed, max_scripts)}
    return sorted(texts)


class Batches:
    """Turns dataset entries into padded tensors with text embeddings and references."""

    def __init__(self, dataset: MotionDataset, reference_fn: ReferenceFn | None,
                 max_scripts: int, subset=None, say: Callable[[str], None] | None = None):
        self.dataset, self.reference_fn, self.max_scripts = dataset, reference_fn, max_scripts
        self.decomposed = decomposed_scripts(dataset)
        ordered = conditioning_texts(dataset, max_scripts, subset, self.decomposed)
        self.embedding = dict(zip(ordered, cached_embeddings(dataset.root, ordered,
                                                             shared_encoder(), say)))

    def scripts_of(self, index: int) -> tuple[str, ...]:
        return _scripts_of(self.dataset.entries[index][2], self.decomposed, self.max_scripts)

    def make(self, indices: list[int], rng: random.Random,
             crop: bool = True) -> dict[str, torch.Tensor]:
        """Padded tensors for ``indices``: random windows, or each motion's first (crop=False)."""
        samples = [self.dataset.random_window(i, rng) if crop else self.dataset[i]
                   for i in indices]
        n = max(s.length for s in samples)
        feature_dim = self.dataset.layout.dim
        b = len(samples)
        motion = torch.zeros(b, n, feature_dim)
        mask = torch.zeros(b, n, dtype=torch.bool)
        s_max = max(len(self.scripts_of(i)) for i in indices)
        script_emb = torch.zeros(b, s_max, 384)
        script_mask = torch.zeros(b, s_max, dtype=torch.bool)
        reference = torch.zeros(b, n, feature_dim)
        reference_mask = torch.zeros(b, n, dtype=torch.bool)
        text_emb = torch.zeros(b, 384)
        for row, (i, sample) in enumerate(zip(indices, samples)):
            motion[row, :sample.length] = torch.from_numpy(sample.features)
            mask[row, :sample.length] = True
            text_emb[row] = torch.from_numpy(self.embedding[sample.text.caption])
            scripts = self.scripts_of(i)
            for k, script in enumerate(scripts):
                script_emb[row, k] = torch.from_numpy(self.embedding[script])
            script_mask[row, :len(scripts)] = True
            if self.reference_fn is not None:
                raw = self.reference_fn(sample.motion_id, scripts, sample.length)
                if raw is not None:
                    ref = self.dataset.normalizer.normalize(raw[:sample.length])
                    reference[row, :len(ref)] = torch.from_numpy(np.asarray(ref, np.float32))
                    reference_mask[row, :len(ref)] = True
        return {"motion": motion, "mask": mask, "text_emb": text_emb, "script_emb": script_emb,
                "script_mask": script_mask, "reference": reference,
                "reference_mask": reference_mask}


def database_references(database, k: int = 8) -> ReferenceFn:
    """References for training samples from the retrieval database, never from the sample's
    own take (its motion or its mirror), so branch B learns to use a similar motion rather
    than to copy the answer."""
    from ..retrieval.database import fit_window
    from ..data.build import unmirrored_id as take

    def references(motion_id: str, scripts: tuple[str, ...], frames: int):
        if frames < len(scripts):
            return None
        edges = np.linspace(0, frames, len(scripts) + 1).round().astype(int)
        shares = np.diff(edges).tolist()
        hits = database.query(list(scripts), k=k, target_lengths=shares)
        parts = []
        for candidates, share in zip(hits, shares):
            chosen = next((c for c in candidates if take(c.motion_id) != take(motion_id)), None)
            if chosen is None:
                return None
            parts.append(fit_window(database.window(chosen.row), share))
        return np.concatenate(parts, axis=0)

    return references


class StepInputs(torch.utils.data.Dataset):
    """Everything random in training step ``step``: its batch, timesteps, noise and which
    samples take branch B or drop their conditioning, drawn from that step's own seeds
    (``train`` builds them here or in loader workers, alike)."""

    def __init__(self, config: TrainConfig, batches: Batches, timesteps: int, rank: int):
        self.config, self.batches, self.timesteps, self.rank = config, batches, timesteps, rank

    def __len__(self) -> int:
        return self.config.steps

    def __getitem__(self, step: int) -> dict[str, torch.Tensor]:
        config, rank = self.config, self.rank
        rng = random.Random(hash((config.seed, rank, step)) & 0xFFFFFFFF)
        generator = torch.Generator().manual_seed((config.seed * 1_000_003 + rank) * 7919 + step)
        count = len(self.batches.dataset)
        batch = self.batches.make([rng.randrange(count) for _ in range(config.batch_size)], rng)
        b = batch["motion"].shape[0]
        batch["t"] = torch.randint(0, self.timesteps, (b,), generator=generator)      # (B,)
        batch["noise"] = torch.randn(batch["motion"].shape, generator=generator)      # (B, N, D)
        batch["use_reference"] = torch.rand(b, generator=generator) < config.reference_share
        batch["drop_text"] = torch.rand(b, generator=generator) < config.cond_drop
        batch["drop_refs"] = batch["use_reference"] & (
            torch.rand(b, generator=generator) < config.reference_drop)
        return batch


@torch.no_grad()
def fixed_batch_loss(model: AMDNetwork, batches: Batches, schedule: DiffusionSchedule,
                     count: int, seed: int, weights: LossWeights, device) -> float:
    """x0 loss of ``model`` on a fixed batch: the same samples, noise and timesteps (evenly
    spread over the schedule) every call; half the samples through each branch."""
    was_training = model.training
    model.eval()
    rng = random.Random(seed)
    dataset = batches.dataset
    batch = {k: v.to(device) for k, v in batches.make(
        [rng.randrange(len(dataset)) for _ in range(count)], rng).items()}
    generator = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, schedule.num_train_timesteps - 1, count).round().long().to(device)
    noise = torch.randn(batch["motion"].shape, generator=generator).to(device)
    x_t = schedule.add_noise(batch["motion"], noise, t)
    use_reference = (torch.arange(count) % 2 == 1).to(device)
    pred = model(x_t, t, batch["text_emb"], batch["mask"], use_reference, batch["script_emb"],
                 batch["script_mask"], batch["reference"], batch["reference_mask"])
    mean = torch.as_tensor(dataset.normalizer.mean, device=device)
    std = torch.as_tensor(dataset.normalizer.std, device=device)
    terms = diffusion_losses(pred, batch["motion"], batch["mask"], mean, std, weights,
                             dataset.layout)
    model.train(was_training)
    return float(terms["total"])


def ema_decay_at(updates: int, decay: float) -> float:
    """The EMA's decay after ``updates`` updates: (1 + n) / (10 + n), capped at ``decay``.
    Without this warm-up a decay of 0.999 still holds a third of the initial (random)
    weights after 1,000 steps; with it the average follows the early, fast-moving weights
    and reaches the full decay after about 9,000 updates."""
    return min(decay, (1 + updates) / (10 + updates))


class EMA(nn.Module):
    """Exponential moving average of a model's weights (state keys as AveragedModel's:
    ``module.*`` and ``n_averaged``)."""

    def __init__(self, model: nn.Module, decay: float):
        super().__init__()
        import copy
        self.module = copy.deepcopy(model).eval().requires_grad_(False)
        self.register_buffer("n_averaged", torch.tensor(0, dtype=torch.long))
        self.decay = decay

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        decay = ema_decay_at(int(self.n_averaged), self.decay)
        for average, current in zip(self.module.state_dict().values(),
                                    model.state_dict().values()):
            if average.is_floating_point():
                average.lerp_(current.detach(), 1 - decay)
            else:
                average.copy_(current)
        self.n_averaged += 1


def _learning_rate(config: "TrainConfig", step: int, since_start: int | None = None) -> float:
    """Warm-up over ``warmup_steps`` (counted from ``since_start``, the steps since this
    run's weights were loaded, default ``step``), constant, then a linear decay to 0 over
    the run's last ``cooldown_steps``: the warmup-stable-decay schedule (Hägele et al. 2024,
    "Scaling Laws and Compute-Optimal Training Beyond Fixed Training Durations"), so a long
    constant-rate run can be branched and cooled down at any step without restarting it."""
    rate = config.lr
    if config.warmup_steps > 0:
        warmed = step if since_start is None else since_start
        rate *= min(1.0, (warmed + 1) / config.warmup_steps)
    if config.cooldown_steps > 0:
        rate *= min(1.0, max(0, config.steps - step) / config.cooldown_steps)
    return rate


def _distributed() -> tuple[int, int]:
    if "RANK" in os.environ and "WORLD_SIZE" in os.environ:
        import torch.distributed as dist
        if not dist.is_initialized():
            dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _save_training_state(folder: Path, model: nn.Module, ema: nn.Module,
                         optimizer: torch.optim.Optimizer, step: int,
                         seconds: float = 0.0, cpu_seconds: float = 0.0,
                         loaded_at: int = 0) -> None:
    """Resumable state without pickle: tensors in safetensors, the rest in JSON.
    ``seconds`` and ``cpu_seconds`` are the training wall and process CPU time over every
    run so far, so CPU-hours add up across sessions and thread settings; ``loaded_at``
    is the step ``--init`` loaded its weights at (0: none), where the warm-up counts from."""
    from safetensors.torch import save_file
    folder.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()},
              str(folder / "model.safetensors"))
    # The whole EMA: its n_averaged counter decides how the next update mixes.
    save_file({k: v.detach().cpu().contiguous() for k, v in ema.state_dict().items()},
              str(folder / "ema.safetensors"))
    tensors, meta = {}, {"step": step, "seconds": seconds, "cpu_seconds": cpu_seconds,
                         "loaded_at": loaded_at, "param_groups": [],
                         "state_steps": {}}
    for group in optimizer.param_groups:
        meta["param_groups"].append({k: v for k, v in group.items() if k != "params"})
    positions = {id(p): i for i, p in enumerate(p for g in optimizer.param_groups
                                                 for p in g["params"])}
    for param, state in optimizer.state.items():
        position = positions[id(param)]
        for key, value in state.items():
            if torch.is_tensor(value) and value.dim() > 0:
                tensors[f"{position}.{key}"] = value.detach().cpu().contiguous()
            else:
                meta["state_steps"][f"{position}.{key}"] = float(value)
    save_file(tensors, str(folder / "optimizer.safetensors"))
    (folder / "state.json").write_text(json.dumps(meta, indent=2))


def _load_training_state(folder: Path, model: nn.Module, ema: nn.Module,
                         optimizer: torch.optim.Optimizer, device) -> tuple[int, float, float, int]:
    from safetensors.torch import load_file
    model.load_state_dict(load_file(str(folder / "model.safetensors"), device=str(device)))
    ema.load_state_dict(load_file(str(folder / "ema.safetensors"), device=str(device)))
    meta = json.loads((folder / "state.json").read_text())
    tensors = load_file(str(folder / "optimizer.safetensors"), device=str(device))
    positions = {id(p): i for i, p in enumerate(p for g in optimizer.param_groups
                                                 for p in g["params"])}
    state = {}
    for key, value in tensors.items():
        position, name = key.split(".", 1)
        state.setdefault(int(position), {})[name] = value
    for key, value in meta["state_steps"].items():
        position, name = key.split(".", 1)
        state.setdefault(int(position), {})[name] = torch.tensor(value)
    optimizer.load_state_dict({"state": state, "param_groups": [
        {**g, "params": [positions[id(p)] for p in group["params"]]}
        for g, group in zip(meta["param_groups"], optimizer.param_groups)]})
    return (int(meta["step"]), float(meta.get("seconds", 0.0)),
            float(meta.get("cpu_seconds", 0.0)), int(meta.get("loaded_at", 0)))


def train(config: TrainConfig, reference_fn: ReferenceFn | None = None, *,
          progress: bool = True, resume: bool = True) -> TrainResult:
    from tqdm import tqdm

    rank, world = _distributed()
    device = _device(config.device)
    if device.type == "cuda" and world > 1:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    out = Path(config.out_dir)
    if config.threads:
        torch.set_num_threads(config.threads)
    dataset = MotionDataset(config.dataset, "train", min_length=config.min_frames,
                            max_length=config.max_frames)
    if len(dataset) == 0:
        raise ValueError(f"{config.dataset}: the train split has no motions")
    if config.subset:
        dataset.entries = dataset.entries[:config.subset]
    # The model's window is the training crop length: one home for it in a run.
    model_config = replace(config.model, feature_dim=dataset.layout.dim,
                           max_frames=config.max_frames)
    initial = None
    resuming = resume and (out / "train_state" / "state.json").is_file()
    if config.init_from:
        from .checkpoint import load_checkpoint
        shipped = load_checkpoint(config.init_from)
        # A run resumed with the same command keeps the checkpoint's shape too (built
        # from the command's --latent etc., a smaller shipped model failed to resume).
        model_config = shipped.model.config
        if not resuming:
            initial = shipped
    torch.manual_seed(config.seed)
    model = AMDNetwork(model_config).to(device)
    ema = EMA(model, config.ema_decay)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr,
                                  weight_decay=config.weight_decay)
    schedule = DiffusionSchedule(config.schedule)
    mean = torch.as_tensor(dataset.normalizer.mean, device=device)
    std = torch.as_tensor(dataset.normalizer.std, device=device)

    start, earlier_seconds, earlier_cpu = 0, 0.0, 0.0
    loaded_at = 0   # the step the weights came from: the warm-up counts from there
    if initial is not None:
        # The shipped checkpoint holds EMA weights only (what a commit can afford): they
        # seed both the model and its average; the optimizer restarts, and the learning-
        # rate warm-up eases it in again.
        model.load_state_dict(initial.model.state_dict())
        ema = EMA(model, config.ema_decay)
        start = loaded_at = int(initial.info.get("steps", 0))
        earlier_seconds = float(initial.info.get("train_seconds", 0.0))
        earlier_cpu = float(initial.info.get("train_cpu_seconds", 0.0))
        ema.n_averaged.fill_(start)
    state_dir = out / "train_state"
    if resuming:
        start, earlier_seconds, earlier_cpu, loaded_at = _load_training_state(
            state_dir, model, ema, optimizer, device)
    if start >= config.steps:
        # --steps counts the run's whole length: asked for "2000 more" from the 28,250-step
        # model, a run trained nothing and said where its checkpoint was (QA, session 25).
        whence = "the --init checkpoint" if initial is not None else "the run it resumes"
        raise ValueError(f"--steps is the run's total and {whence} is at step {start} "
                         f"already: ask for more than {start} (e.g. {start + config.steps})")
    # After the --steps check: a first run encodes ~30,000 texts here for minutes.
    batches = Batches(dataset, reference_fn, model_config.max_scripts,
                      say=print if progress and rank == 0 else None)
    trainable: nn.Module = model
    if world > 1:
        trainable = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None,
            find_unused_parameters=True)

    log_path = out / "loss.csv"
    log_columns = _log_columns(config.losses)
    check = None
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        if initial is not None:
            import shutil
            from .checkpoint import TRAINING_LOGS
            for name in TRAINING_LOGS:  # the shipped run's curve goes on in this folder
                if (Path(config.init_from) / name).is_file() and not (out / name).is_file():
                    shutil.copyfile(Path(config.init_from) / name, out / name)
        if start == 0 or not log_path.is_file():
            log_path.write_text(",".join(log_columns) + "\n")
        else:
            _truncate_logs(out, start)
            _widen_log_header(log_path, log_columns)
        check = _x0_check(config, dataset, reference_fn)
    result = TrainResult(start)
    if config.eval_samples and rank == 0:
        result.initial_eval_loss = fixed_batch_loss(model, batches, schedule, config.eval_samples,
                                                    config.seed + 1, config.losses, device)
    began, began_cpu = time.time(), time.process_time()
    steps = range(start, config.steps)
    bar = tqdm(steps, initial=start, total=config.steps, desc="training",
               disable=not progress or rank != 0, unit="step")
    inputs = StepInputs(config, batches, schedule.num_train_timesteps, rank)
    if config.loader_workers:
        # Worker processes build the next steps' batches while this one trains: on a GPU
        # the batches (crops, retrieval, noise) are the slow part. Each step's inputs come
        # from that step's own seeds, so the run is the same with or without workers.
        from torch.utils.data import DataLoader
        loaded = iter(DataLoader(inputs, batch_size=None, sampler=steps,
                                 num_workers=config.loader_workers, prefetch_factor=4,
                                 pin_memory=device.type == "cuda"))
    else:
        loaded = (inputs[step] for step in steps)
    for step in bar:
        batch = {k: v.to(device, non_blocking=True) for k, v in next(loaded).items()}
        t, noise, use_reference = batch["t"], batch["noise"], batch["use_reference"]
        drop_refs = batch["drop_refs"]
        x_t = schedule.add_noise(batch["motion"], noise, t)
        text = model.text_or_null(batch["text_emb"], batch["drop_text"] | drop_refs)
        script_mask = batch["script_mask"] & ~drop_refs[:, None]
        ref_mask = batch["reference_mask"] & ~drop_refs[:, None]
        for group in optimizer.param_groups:
            # The warm-up counts from the step --init loaded (kept in the training state),
            # so a resumed run goes on at the rate it would have had.
            group["lr"] = _learning_rate(config, step, step - loaded_at)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=config.bf16):
            pred = trainable(x_t, t, text, batch["mask"], use_reference, batch["script_emb"],
                             script_mask, batch["reference"] * ref_mask[..., None], ref_mask)
        weight = snr_weights(schedule.alphas_cumprod, t, config.losses.snr_cap)  # (B,)
        terms = diffusion_losses(pred.float(), batch["motion"], batch["mask"], mean, std,
                                 config.losses, dataset.layout, weight)
        optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        optimizer.step()
        ema.update(model)
        loss = float(terms["total"].detach())
        if not math.isfinite(loss):
            raise FloatingPointError(f"training diverged at step {step} (loss {loss})")
        result.losses.append(loss)
        result.steps = step + 1
        if rank == 0:
            bar.set_postfix(loss=f"{loss:.4f}")
            if (step + 1) % config.log_every == 0 or step + 1 == config.steps:
                with open(log_path, "a") as handle:
                    row = [step + 1] + [f"{float(terms[k].detach()) if k in terms else 0.0:.6f}"
                                        for k in LOGGED_TERMS]
                    row += [f"{earlier_seconds + time.time() - began:.1f}",
                            f"{earlier_cpu + time.process_time() - began_cpu:.1f}"]
                    row += [f"{float(terms[k].detach()):.6f}"
                            for k in log_columns[len(row):]]
                    handle.write(",".join(map(str, row)) + "\n")
        out_of_time = _out_of_time(config, began, world, device)
        if rank == 0:
            if ((step + 1) % config.checkpoint_every == 0 or step + 1 == config.steps
                    or out_of_time):
                seconds = earlier_seconds + time.time() - began
                cpu = earlier_cpu + time.process_time() - began_cpu
                _write_outputs(out, model, ema, optimizer, step + 1, dataset, config, seconds,
                               cpu, loaded_at)
                if check is not None:
                    _log_x0_check(out, ema.module, schedule, check, step + 1, seconds, cpu)
        if out_of_time:
            break
    result.seconds = time.time() - began
    if config.eval_samples and rank == 0:
        result.final_eval_loss = fixed_batch_loss(ema.module, batches, schedule,
                                                  config.eval_samples, config.seed + 1,
                                                  config.losses, device)
    if world > 1:
        import torch.distributed as dist
        dist.barrier()
    return result


def _out_of_time(config: TrainConfig, began: float, world: int, device) -> bool:
    """Whether ``config.time_limit`` has passed: every process stops at the same step."""
    if not config.time_limit:
        return False
    late = time.time() - began > config.time_limit
    if world == 1:
        return late
    # Only several processes need a tensor (and a sync on the device) to agree on the step.
    import torch.distributed as dist
    flag = torch.tensor(float(late), device=device)
    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
    return bool(flag)


# loss.csv's columns: the terms every run has, the clocks, then optional terms (after the
# clocks, so a run that adds one goes on appending to the shipped run's log).
LOGGED_TERMS = ("total", "x0", "joints", "velocity", "foot_contact")
OPTIONAL_TERMS = ("bone_length",)


def _log_columns(weights: LossWeights) -> tuple[str, ...]:
    return (("step",) + LOGGED_TERMS + ("seconds", "cpu_seconds")
            + tuple(name for name in OPTIONAL_TERMS if getattr(weights, name)))


def _widen_log_header(path: Path, columns: tuple[str, ...]) -> None:
    """A run that logs a term its log's earlier rows lack names it in the header (those
    rows read as empty there)."""
    header, rest = path.read_text().split("\n", 1)
    if len(columns) > len(header.split(",")):
        path.write_text(",".join(columns) + "\n" + rest)


def _truncate_logs(out: Path, step: int) -> None:
    """Drop log rows past the step a run resumes from: a run stopped between checkpoints
    logged steps it will now train again."""
    from .checkpoint import TRAINING_LOGS
    for name in TRAINING_LOGS:
        path = out / name
        if path.is_file():
            header, *rows = path.read_text().splitlines()
            kept = [r for r in rows if int(r.split(",", 1)[0]) <= step]
            path.write_text("\n".join([header, *kept]) + "\n")


def _x0_check(config: TrainConfig, train_set: MotionDataset, reference_fn):
    """The held-out batch the x0 check scores at every checkpoint (val split), or None."""
    from .denoising_check import first_windows_batch
    if not config.check_samples:
        return None
    try:
        held_out = MotionDataset(config.dataset, "val", min_length=config.min_frames,
                                 max_length=config.max_frames)
    except FileNotFoundError:
        return None
    if len(held_out) == 0:
        return None
    return first_windows_batch(held_out, config.check_samples, reference_fn)


def _log_x0_check(out: Path, model: AMDNetwork, schedule: DiffusionSchedule, batch,
                  step: int, seconds: float, cpu_seconds: float) -> None:
    """One row per checkpoint in x0_check.csv: the EMA model's x0 error on held-out motions
    at each check timestep, canonical and reference branch."""
    from .denoising_check import CHECK_TIMESTEPS, x0_errors
    path = out / "x0_check.csv"
    if not path.is_file():
        path.write_text("step,seconds,cpu_seconds,branch,"
                        + ",".join(f"t{t}" for t in CHECK_TIMESTEPS)
                        + "\n")
    with open(path, "a") as handle:
        for branch in ("canonical", "reference"):
            errors = x0_errors(model, schedule, batch, CHECK_TIMESTEPS, branch=branch)
            handle.write(f"{step},{seconds:.1f},{cpu_seconds:.1f},{branch},"
                         + ",".join(f"{errors[t]:.5f}" for t in CHECK_TIMESTEPS) + "\n")


def _write_outputs(out: Path, model, ema, optimizer, step: int, dataset: MotionDataset,
                   config: TrainConfig, seconds: float = 0.0, cpu_seconds: float = 0.0,
                   loaded_at: int = 0) -> None:
    _save_training_state(out / "train_state", model, ema, optimizer, step, seconds, cpu_seconds,
                         loaded_at)
    world = int(os.environ.get("WORLD_SIZE", 1))
    info = {"steps": step, "train_seconds": round(seconds, 1),
            "train_cpu_seconds": round(cpu_seconds, 1), "world_size": world,
            "dataset": str(config.dataset), "train": config.to_dict()}
    save_checkpoint(out / "model", ema.module, dataset.normalizer, config.schedule, info)
    plot_losses(out / "loss.csv", out / "loss.png")


def plot_losses(csv_path: Path, png_path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(csv_path) as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        return
    steps = [int(r["step"]) for r in rows]
    figure, axis = plt.subplots(figsize=(6, 3.5))
    for key in LOGGED_TERMS + tuple(k for k in OPTIONAL_TERMS if k in rows[-1]):
        logged = [(s, float(r[key])) for s, r in zip(steps, rows) if r.get(key)]
        axis.plot([s for s, _ in logged], [max(v, 1e-8) for _, v in logged], label=key)
    axis.set_yscale("log")
    axis.set_xlabel("step")
    axis.set_ylabel("loss")
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(png_path, dpi=100)
    plt.close(figure)
