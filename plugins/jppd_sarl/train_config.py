"""``jppd sarl-train CONFIG``: the training configuration (YAML), validated.

Example (configs/train_sarl.yaml)::

    work_dir: /tmp/jppd_runs/sarl                  # resumable state, log.jsonl, curves.png
    output: plugins/jppd_sarl/checkpoints/sarl.pt  # the checkpoint (with .sha256)
    seed_base: 1000                                # episode seeds seed_base, seed_base + 1, ...
    families: {plaza_crossing: 0.3, random_dynamic: 0.25, blind_corner: 0.2, corridor_bottleneck: 0.25}
    il: {episodes: 200, epochs: 30}
    rl: {episodes: 1000}

Seeds: imitation episode i plays episode seed ``seed_base + i``, RL episode j ``seed_base +
il.episodes + j``, the greedy evaluations the fixed seeds ``seed_base + EVAL_OFFSET + k``; every
one is >= 1000 (``seed_base`` below is refused): evaluation owns 0-999 (EVALUATION.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from jppd_core.errors import UserError
from jppd_sarl.sarl_config import NetworkConfig, RewardConfig, StateConfig

MIN_SEED = 1000  # evaluation owns episode seeds 0-999
EVAL_OFFSET = 500_000  # greedy evaluation seeds start here above seed_base (never a training seed)
ROOT = Path(__file__).resolve().parents[2]  # the repository (scenario files are resolved against it)


class ModelConfig(BaseModel):
    """``model:`` the checkpoint's state, reward and network (``jppd_sarl.sarl_config``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    state: StateConfig = StateConfig()
    reward: RewardConfig = RewardConfig()
    network: NetworkConfig = NetworkConfig()


class ImitationConfig(BaseModel):
    """``il:`` imitation learning: value regression on ``orca``'s episodes (the original: 3000
    episodes, 50 epochs, SGD lr 0.01)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    episodes: int = Field(200, ge=0)
    epochs: int = Field(30, ge=0)
    batch: int = Field(100, ge=1)
    lr: float = Field(0.01, gt=0)


class RlConfig(BaseModel):
    """``rl:`` temporal-difference learning (the original: 10000 episodes, 100 batches of 100 per
    episode, SGD lr 0.001, epsilon 0.5 -> 0.1 over 4000 episodes, target every 50, memory 100000)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    episodes: int = Field(1000, ge=0)
    batch: int = Field(100, ge=1)
    train_batches: int = Field(50, ge=0)  # per episode
    lr: float = Field(0.001, gt=0)
    epsilon_start: float = Field(0.5, ge=0, le=1)
    epsilon_end: float = Field(0.1, ge=0, le=1)
    epsilon_decay: int = Field(400, ge=1)  # [episodes] linear from start to end
    target_update: int = Field(50, ge=1)  # [episodes] target network copied from the trained one
    capacity: int = Field(100_000, ge=1)  # replay memory (imitation's transitions start it)
    keep_timeouts: bool = False  # the original stores only episodes that end in success or collision
    eval_every: int = Field(100, ge=1)  # [episodes] greedy evaluation on fixed seeds
    eval_episodes: int = Field(10, ge=0)


class SarlTrainConfig(BaseModel):
    """The whole training run; see the module docstring and docs/sarl.md."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    work_dir: str = "/tmp/jppd_runs/sarl"
    output: str = "plugins/jppd_sarl/checkpoints/sarl.pt"
    seed: int = Field(0, ge=0)  # network initialisation and the sampling / exploration stream
    seed_base: int = MIN_SEED
    families: dict[str, float] = Field(
        default_factory=lambda: {"plaza_crossing": 0.3, "random_dynamic": 0.25, "blind_corner": 0.2,
                                 "corridor_bottleneck": 0.25}, min_length=1)
    scenario_dir: str = "scenarios"  # family f plays <scenario_dir>/<f>.yaml (relative: to the repository)
    time_limit: float = Field(30.0, gt=0)  # [s] of every training episode
    model: ModelConfig = ModelConfig()
    il: ImitationConfig = ImitationConfig()
    rl: RlConfig = RlConfig()
    optimizer: Literal["sgd", "adam"] = "sgd"  # the original: SGD, momentum 0.9
    save_every: int = Field(25, ge=1)  # [units] of the schedule (docs/sarl.md)
    threads: int = Field(1, ge=1, le=64)

    def scenario_file(self, family: str) -> Path:
        d = Path(self.scenario_dir)
        return (d if d.is_absolute() else ROOT / d) / f"{family}.yaml"

    def identity(self) -> dict[str, Any]:
        """What a resumed run must share with the run that wrote the state (not where it writes)."""
        return self.model_dump(mode="json", exclude={"work_dir", "output", "threads", "save_every"})


def _set(raw: dict[str, Any], key: str, value: Any) -> None:
    node = raw
    *parents, last = key.split(".")
    for p in parents:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise UserError([f"--set {key}: {p} is not a mapping"])
    node[last] = value


def check_config(cfg: SarlTrainConfig, where: str) -> list[str]:
    """The problems pydantic cannot see, one line each (seeds, files, shares)."""
    problems = []
    if cfg.seed_base < MIN_SEED:
        problems.append(f"{where}: seed_base: {cfg.seed_base} is below {MIN_SEED}; expected >= {MIN_SEED} "
                        f"(episode seeds 0-999 are evaluation seeds, never trained on)")
    if cfg.il.episodes + cfg.rl.episodes >= EVAL_OFFSET:
        problems.append(f"{where}: il.episodes + rl.episodes: {cfg.il.episodes + cfg.rl.episodes}; expected "
                        f"below {EVAL_OFFSET} (the evaluation seeds start there)")
    for family, share in cfg.families.items():
        if not share > 0:
            problems.append(f"{where}: families.{family}: share {share}; expected > 0")
        if not cfg.scenario_file(family).is_file():
            problems.append(f"{where}: families.{family}: {cfg.scenario_file(family)} not found; expected a "
                            f"scenario file per family in scenario_dir")
    if cfg.rl.epsilon_end > cfg.rl.epsilon_start:
        problems.append(f"{where}: rl.epsilon_end: {cfg.rl.epsilon_end}; expected <= rl.epsilon_start "
                        f"({cfg.rl.epsilon_start})")
    work = Path(cfg.work_dir).expanduser().resolve()
    if work == ROOT or ROOT in work.parents:
        problems.append(f"{where}: work_dir: {cfg.work_dir} is inside the repository; expected a folder outside "
                        f"it (e.g. /tmp/jppd_runs/sarl)")
    return problems


def load_train_config(path: str | Path, overrides: dict[str, Any] | None = None) -> SarlTrainConfig:
    """Read, override (dotted keys: ``rl.episodes``) and validate.

    Raises:
        UserError: one ``FILE: key: problem`` line per problem (the first five, then a count).
    """
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise UserError([f"{path}: file not found"]) from None
    except yaml.YAMLError as exc:
        raise UserError([f"{path}: not valid YAML ({str(exc).splitlines()[0]})"]) from None
    raw = {} if raw is None else raw
    if not isinstance(raw, dict):
        raise UserError([f"{path}: expected a mapping of training keys"])
    for key, value in (overrides or {}).items():
        _set(raw, key, value)
    try:
        cfg = SarlTrainConfig.model_validate(raw)
    except ValidationError as exc:
        lines = [f"{path}: {'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()]
        more = len(lines) - 5
        raise UserError(lines[:5] + ([f"and {more} more"] if more > 0 else [])) from None
    problems = check_config(cfg, str(path))
    if problems:
        raise UserError(problems)
    return cfg
