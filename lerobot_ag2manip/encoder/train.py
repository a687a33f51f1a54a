"""Pre-training of the encoder: time-contrastive (ours, on agent-agnostic frames), R3M-style (the same TCN on
agent-visible frames) or VIP. One loop, read top to bottom; Hugging Face Accelerate runs it on CPU, one GPU
or several (``accelerate launch --multi_gpu -m lerobot_ag2manip.scripts.pretrain ...``) with no code change;
several CPU processes: ``ACCELERATE_USE_CPU=true torchrun --nproc_per_node=N -m ...`` (the launcher
``accelerate launch --multi_gpu`` uses; ``accelerate launch --cpu`` starts one process).

Output (``output_dir``)::

    encoder/                  the final encoder (config.json + model.safetensors), for from_pretrained
    checkpoints/step_XXXXXX/  encoder + optimizer.pt + trainer_state.json (step, sampler and RNG state)
    metrics.jsonl             one line per logged step: loss, tcn/vip loss, penalty, alignment
    training.png              loss and alignment curves
    summary.json
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from lerobot_ag2manip.datasets.frames import load_clips
from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.data import SAMPLE_FROM, FrameTupleSampler, augment
from lerobot_ag2manip.encoder.modeling_encoder import AgentAgnosticEncoder, load_encoder
from lerobot_ag2manip.encoder.objectives import OBJECTIVES, embedding_penalty, tcn_loss, vip_loss
from lerobot_ag2manip.fileio import write_dir

logger = logging.getLogger(__name__)
CHECKPOINTS = "checkpoints"
STATE_NAME = "trainer_state.json"
AGENT_AGNOSTIC_MARKER = "ag2manip_mask.json"  # written by ag2manip-mask


@dataclass
class PretrainConfig:
    """Flags of ``ag2manip-pretrain``.

    Attributes:
        datasets: comma-separated LeRobotDataset roots to train on.
        output_dir: where the encoder, checkpoints, metrics and plots go.
        objective: ``tcn`` (Ag2Manip: time-contrastive on agent-agnostic frames), ``r3m`` (the identical
            objective on agent-visible frames: the paper's R3M row) or ``vip``.
        camera: a camera name / key, or ``all`` (each camera of each episode is its own clip).
        encoder: the model (architecture, embedding_dim, image_size, similarity).
        paper_model: use the paper's model (ResNet-50, K = 1024, 256 px) instead of ``encoder``.
        trunk_weights: start the trunk from a local torchvision/timm ResNet state-dict file (default: scratch,
            like the authors).
        init_encoder: start the whole encoder from a trained one and fine-tune it: ``default`` (the shipped
            encoder), a local folder or a Hub id. Its architecture, embedding size and image size are the
            run's: ``--encoder.*`` flags that differ from them are refused.
        steps: optimisation steps.
        batch_size: frame tuples per step (per process).
        lr: Adam learning rate (paper 1e-4).
        lambda1: weight of the TCN term (paper 1.0).
        lambda2: weight of the L1 + L2 embedding penalty. The paper states 1.0; the authors' code uses 1e-5,
            the default here: with the negative-L2 similarity and no temperature a weight of 1.0 shrinks every
            embedding toward the origin (the BENCHMARKS.md lever study: rho 0.46 vs 0.68 at 3 seeds).
        negatives: other-episode negatives per tuple (cyclic shifts of the batch, as the authors' code).
        sample_from: ``all`` frames of a clip (the paper), or ``scene_change``: only from the frame where the
            agent-free scene first changes on (see ``encoder.data.FrameTupleSampler``).
        symmetric: add the mirrored TCN term with k as anchor (R3M, the authors' code).
        gamma: VIP discount (0.98).
        augment: random crop and colour jitter.
        checkpoint_every: save a resumable checkpoint every N steps (and at the end).
        log_every: log metrics every N steps.
        seed: seeds the model initialisation, the sampler and the augmentation.
        resume: continue from the last checkpoint in ``output_dir`` (same settings).
        keep_checkpoints: how many of the latest checkpoints to keep.
        torch_threads: torch CPU threads (default: torch's choice, every core). Frames are decoded once into
            memory, so sampling costs microseconds and the cores go to the network.
    """

    datasets: str = ""
    output_dir: Path = Path("outputs/encoder")
    objective: str = "tcn"
    camera: str = "all"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    paper_model: bool = False
    trunk_weights: Path | None = None
    init_encoder: str | None = None
    steps: int = 2000
    batch_size: int = 16
    lr: float = 1e-4
    lambda1: float = 1.0
    lambda2: float = 1e-5
    negatives: int = 3
    sample_from: str = "all"
    symmetric: bool = True
    gamma: float = 0.98
    augment: bool = False
    checkpoint_every: int = 500
    log_every: int = 10
    seed: int = 0
    resume: bool = False
    keep_checkpoints: int = 2
    torch_threads: int | None = None

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective={self.objective!r}: expected one of {OBJECTIVES}")
        if self.paper_model:
            self.encoder = EncoderConfig.paper()
        for name in ("steps", "batch_size", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: expected >= 1")
        if self.batch_size < 2:
            raise ValueError(f"batch_size={self.batch_size}: expected >= 2 (negatives come from the batch)")
        if not 0 < self.lr <= 1:
            raise ValueError(f"lr={self.lr}: expected a learning rate in (0, 1] (the paper's is 1e-4)")
        if not (self.lambda1 >= 0 and self.lambda2 >= 0 and self.lambda1 + self.lambda2 > 0):
            raise ValueError(
                f"lambda1={self.lambda1}, lambda2={self.lambda2}: expected finite weights >= 0, not both 0"
            )
        if self.sample_from not in SAMPLE_FROM:
            raise ValueError(f"sample_from={self.sample_from!r}: expected one of {SAMPLE_FROM}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma={self.gamma}: expected a discount in (0, 1]")

    @property
    def dataset_roots(self) -> list[Path]:
        roots = [Path(p.strip()) for p in self.datasets.split(",") if p.strip()]
        if not roots:
            raise ValueError("datasets is empty: pass --datasets=ROOT[,ROOT...]")
        return roots

    def fingerprint(self) -> dict:
        """What must not change between a run and its resume."""
        keep = ("datasets", "objective", "camera", "batch_size", "lr", "lambda1", "lambda2", "negatives")
        keep += ("sample_from", "init_encoder")
        return {**{k: str(getattr(self, k)) for k in keep}, "encoder": self.encoder.to_dict()}


def initial_encoder(cfg: PretrainConfig) -> AgentAgnosticEncoder | None:
    """The encoder ``init_encoder`` names, whose settings then become ``cfg.encoder`` (None: from scratch)."""
    if cfg.init_encoder is None:
        return None
    if cfg.trunk_weights:
        raise ValueError("init_encoder and trunk_weights both set: start from one of them")
    model = load_encoder(cfg.init_encoder)
    theirs, ours, default = model.config.to_dict(), cfg.encoder.to_dict(), EncoderConfig().to_dict()
    changed = sorted(k for k in ours if ours[k] != theirs[k] and ours[k] != default[k])
    if changed:
        raise ValueError(
            f"init_encoder={cfg.init_encoder}: its {changed} are {[theirs[k] for k in changed]}, the "
            f"--encoder flags ask for {[ours[k] for k in changed]}: drop those flags"
        )
    logger.info("starting from encoder %s: %s", cfg.init_encoder, model.config.to_dict())
    cfg.encoder = model.config
    return model


def pretrain(cfg: PretrainConfig, progress: bool = True) -> dict:
    from accelerate import Accelerator

    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    roots = cfg.dataset_roots
    _check_data_kind(cfg.objective, roots)
    initial = initial_encoder(cfg)
    accelerator = Accelerator()
    out = Path(cfg.output_dir)
    start_step, state = 0, None
    if cfg.resume:
        state = _last_checkpoint(out)
        if state is None:
            raise FileNotFoundError(f"--resume: no checkpoint in {out / CHECKPOINTS}")
        # Checkpoints from before these options did not record them.
        saved = {"sample_from": "all", "init_encoder": "None", **state["fingerprint"]}
        if saved != cfg.fingerprint():
            changed = sorted(k for k in cfg.fingerprint() if saved.get(k) != cfg.fingerprint()[k])
            raise ValueError(f"--resume: {out} was trained with other settings: {changed}")
        start_step = state["step"]
    elif out.exists() and any(out.iterdir()):
        raise FileExistsError(f"output_dir {out} is not empty: pass --resume=true or another directory")
    accelerator.wait_for_everyone()  # every process has checked before the main one writes

    clips, skipped = load_clips(roots, cfg.camera, cfg.encoder.image_size, progress=progress)
    torch.manual_seed(cfg.seed)
    model = initial or AgentAgnosticEncoder(cfg.encoder)
    if cfg.trunk_weights and state is None:
        model.load_trunk_weights(cfg.trunk_weights)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sampler = FrameTupleSampler(
        clips, cfg.objective, cfg.batch_size, cfg.seed + accelerator.process_index, cfg.sample_from
    )
    aug_generator = torch.Generator().manual_seed(cfg.seed + 1000 + accelerator.process_index)
    if state is not None:
        _restore(state, model, optimizer, sampler, aug_generator)
    model, optimizer = accelerator.prepare(model, optimizer)
    unwrapped = accelerator.unwrap_model(model)
    metrics_file = out / "metrics.jsonl"
    if accelerator.is_main_process:
        out.mkdir(parents=True, exist_ok=True)
        _truncate_metrics(metrics_file, start_step)

    began = time.perf_counter()
    model.train()
    bar = tqdm(
        range(start_step, cfg.steps),
        desc=f"pretrain {cfg.objective}",
        disable=not progress or not accelerator.is_main_process,
    )
    for step in bar:
        frames, episode = sampler.sample()  # (B, n, S, S, 3) uint8, (B,)
        batch, n = frames.shape[:2]
        images = unwrapped.preprocess(frames.flatten(0, 1))  # (B*n, 3, S, S)
        if cfg.augment:
            images = augment(images.cpu(), aug_generator).to(images.device)
        z = model(images).view(batch, n, -1)  # (B, n, K)
        if cfg.objective == "vip":
            main, alignment = vip_loss(*z.unbind(1), gamma=cfg.gamma, kind=cfg.encoder.similarity)
        else:
            main, alignment = tcn_loss(
                *z.unbind(1),
                episode.to(z.device),
                kind=cfg.encoder.similarity,
                negatives=cfg.negatives,
                symmetric=cfg.symmetric,
            )
        penalty = embedding_penalty(z.flatten(0, 1))
        loss = cfg.lambda1 * main + cfg.lambda2 * penalty
        if not torch.isfinite(loss):  # stop before the step: the weights and every checkpoint stay good
            last = _last_checkpoint(out)
            kept = f"step {last['step']}" if last else "none yet"
            raise FloatingPointError(
                f"pre-training diverged at step {step + 1}: loss = {loss.item()} (objective {main.item()}, "
                f"penalty {penalty.item()}); last good checkpoint: {kept} in {out / CHECKPOINTS}; "
                f"lower --lr (now {cfg.lr}) or --lambda2 (now {cfg.lambda2})"
            )
        optimizer.zero_grad(set_to_none=True)
        accelerator.backward(loss)
        optimizer.step()
        done = step + 1
        if accelerator.is_main_process and (done % cfg.log_every == 0 or done == cfg.steps):
            row = {
                "step": done,
                "loss": loss.item(),
                "objective_loss": main.item(),
                "penalty": penalty.item(),
                "alignment": alignment.item(),
                "embedding_norm": z.detach().norm(dim=-1).mean().item(),
            }
            with open(metrics_file, "a") as f:
                f.write(json.dumps(row) + "\n")
            bar.set_postfix(loss=f"{row['loss']:.3f}", align=f"{row['alignment']:.2f}")
        if done % cfg.checkpoint_every == 0 or done == cfg.steps:
            accelerator.wait_for_everyone()
            if accelerator.is_main_process:
                _save_checkpoint(out, done, cfg, unwrapped, optimizer, sampler, aug_generator)
    wall = time.perf_counter() - began

    summary = {}
    if accelerator.is_main_process:
        write_dir(out / "encoder", lambda d: unwrapped.save_pretrained(d))
        metrics = [json.loads(line) for line in metrics_file.read_text().splitlines()]
        plot_training(metrics, out / "training.png", title=f"{cfg.objective} on {len(clips)} clips")
        last = metrics[-5:]
        summary = {
            "objective": cfg.objective,
            "datasets": [str(r) for r in roots],
            "clips": len(clips),
            "skipped_clips": skipped,
            "steps": cfg.steps,
            "processes": accelerator.num_processes,
            "device": str(accelerator.device),
            "resumed_from": start_step,
            "wall_s": wall,
            "steps_per_s": (cfg.steps - start_step) / wall if wall else 0.0,
            "final_loss": float(np.mean([m["loss"] for m in last])),
            "final_alignment": float(np.mean([m["alignment"] for m in last])),
            "encoder": unwrapped.config.to_dict(),
            "config": {k: str(v) for k, v in asdict(cfg).items() if k != "encoder"},
        }
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _check_data_kind(objective: str, roots: list[Path]) -> None:
    for root in roots:
        agnostic = (root / AGENT_AGNOSTIC_MARKER).is_file()
        if objective == "tcn" and not agnostic:
            logger.warning(
                "objective=tcn on %s, which is not agent-agnostic (no %s)", root, AGENT_AGNOSTIC_MARKER
            )
        if objective == "r3m" and agnostic:
            logger.warning(
                "objective=r3m on %s, which is agent-agnostic: R3M trains on agent-visible frames", root
            )


def _save_checkpoint(out: Path, step: int, cfg, model, optimizer, sampler, aug_generator) -> None:
    def write(directory: Path) -> None:
        model.save_pretrained(directory)
        torch.save(optimizer.state_dict(), directory / "optimizer.pt")
        state = {
            "step": step,
            "fingerprint": cfg.fingerprint(),
            "sampler": sampler.state_dict(),
            "augment_rng": aug_generator.get_state().tolist(),
            "torch_rng": torch.random.get_rng_state().tolist(),
        }
        (directory / STATE_NAME).write_text(json.dumps(state))

    write_dir(out / CHECKPOINTS / f"step_{step:06d}", write)
    for old in sorted((out / CHECKPOINTS).glob("step_*"))[: -max(1, cfg.keep_checkpoints)]:
        shutil.rmtree(old)


def _last_checkpoint(out: Path) -> dict | None:
    folder = out / CHECKPOINTS
    steps = sorted(folder.glob("step_*/" + STATE_NAME)) if folder.is_dir() else []
    if not steps:
        return None
    state = json.loads(steps[-1].read_text())
    state["directory"] = str(steps[-1].parent)
    return state


def _restore(state: dict, model, optimizer, sampler, aug_generator) -> None:
    directory = Path(state["directory"])
    loaded = AgentAgnosticEncoder.from_pretrained(directory)
    model.load_state_dict(loaded.state_dict())
    optimizer.load_state_dict(torch.load(directory / "optimizer.pt", weights_only=True))
    sampler.load_state_dict(state["sampler"])
    aug_generator.set_state(torch.tensor(state["augment_rng"], dtype=torch.uint8))
    torch.random.set_rng_state(torch.tensor(state["torch_rng"], dtype=torch.uint8))


def _truncate_metrics(path: Path, step: int) -> None:
    """Keep the lines up to ``step`` (a resumed run re-logs what came after its checkpoint)."""
    if not path.is_file():
        return
    kept = [line for line in path.read_text().splitlines() if json.loads(line)["step"] <= step]
    path.write_text("".join(line + "\n" for line in kept))


def plot_training(metrics: list[dict], path: Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [m["step"] for m in metrics]
    fig, (ax_loss, ax_align) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax_loss.plot(steps, [m["objective_loss"] for m in metrics], label="objective")
    ax_loss.plot(steps, [m["loss"] for m in metrics], label="total", alpha=0.6)
    ax_loss.set_xlabel("step")
    ax_loss.set_ylabel("loss")
    ax_loss.legend()
    ax_align.plot(steps, [m["alignment"] for m in metrics])
    ax_align.axhline(0.5, color="grey", linestyle=":", label="chance")
    ax_align.set_ylim(0, 1)
    ax_align.set_xlabel("step")
    ax_align.set_ylabel("alignment")
    ax_align.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
