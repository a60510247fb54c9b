"""``jppd sarl-train``'s run: imitation learning, then temporal-difference RL; resumable.

The schedule is a list of *units*, one progress bar: ``il.episodes`` demonstration episodes
(``orca`` drives; each decision's target is its discounted return ``sum_k gamma_bar^k r_{t+k}``),
``il.epochs`` regression epochs over them (MSE, the original's SGD with momentum 0.9), then
``rl.episodes`` RL episodes. An RL episode: SARL drives epsilon-greedily (epsilon linear from
``epsilon_start`` to ``epsilon_end`` over ``epsilon_decay`` episodes), its decisions are pushed
with the target ``r + gamma_bar V_target(s')`` (``r`` alone at a collision or the goal; timeouts
are not stored unless ``keep_timeouts``, as the original, and then bootstrap from their last
state), ``train_batches`` batches of ``batch`` uniform draws from the memory are fitted, the
target network is copied every ``target_update`` episodes and the greedy policy is evaluated on
fixed seeds every ``eval_every`` episodes.

State (``work_dir/state.pt``, weights-only): the network, the target, the optimiser, the memory,
the random stream, the counters and the log; written every ``save_every`` units, at the end of
each phase and when stopped, so a rerun of the same command continues where the last state was
written and ends with the same parameters as an uninterrupted run. ``work_dir/log.jsonl`` and
``work_dir/curves.png`` are rewritten with it.
"""

from __future__ import annotations

import copy
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from jppd_core.errors import UserError
from jppd_sarl.checkpoint import save_checkpoint
from jppd_sarl.curves import write_curves
from jppd_sarl.episodes import Episode, SarlDriver, orca_driver, play_episode, training_scenario
from jppd_sarl.features import discount
from jppd_sarl.memory import ReplayMemory
from jppd_sarl.network import SarlValueNetwork
from jppd_sarl.policy import SarlPolicy
from jppd_sarl.sarl_config import SarlConfig
from jppd_sarl.train_config import EVAL_OFFSET, SarlTrainConfig

COUNTERS = ("unit", "il_episodes", "il_epochs", "rl_episodes")


def imitation_targets(rewards: np.ndarray, gamma_bar: float) -> np.ndarray:
    """(T,) discounted returns ``V_t = sum_{k >= t} gamma_bar^(k - t) r_k`` of one episode."""
    out = np.zeros(len(rewards))
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma_bar * acc
        out[t] = acc
    return out


class TrainingRun:
    """One resumable training run of ``cfg`` (``run`` plays the remaining units)."""

    def __init__(self, cfg: SarlTrainConfig, command: str = "", quiet: bool = False):
        torch.set_num_threads(cfg.threads)
        self.cfg, self.command, self.quiet = cfg, command, quiet
        self.work = Path(cfg.work_dir).expanduser()
        self.scenarios = {f: training_scenario(cfg.scenario_file(f), cfg.time_limit) for f in sorted(cfg.families)}
        periods = {sc.episode.control_period for sc in self.scenarios.values()}
        if len(periods) != 1:
            raise UserError([f"families: control periods {sorted(periods)} differ; expected one for all families"])
        self.model_cfg = SarlConfig(dt=periods.pop(), **cfg.model.model_dump())
        robots = {(sc.robot.max_speed, sc.robot.radius) for sc in self.scenarios.values()}
        self.v_pref = min(s for s, _ in robots)  # the discount's v_pref (one per run: the families agree by default)
        self.gamma_bar = discount(self.model_cfg.dt, self.v_pref, self.model_cfg.reward)
        torch.manual_seed(cfg.seed)
        self.net = SarlValueNetwork(self.model_cfg.network)
        self.target = copy.deepcopy(self.net)
        self.policy = SarlPolicy(self.net, self.model_cfg)
        self.target_policy = SarlPolicy(self.target, self.model_cfg)
        self.memory = ReplayMemory(cfg.rl.capacity, self.model_cfg.state.max_entities)
        self.rng = np.random.default_rng([cfg.seed, 0x5341524C])
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.cpu_s = self.wall_s = 0.0
        self.log: list[dict[str, Any]] = []
        self.opt = self._optimizer(cfg.il.lr)
        shares = np.array([cfg.families[f] for f in self.scenarios])
        self.family_p = shares / shares.sum()

    # ------------------------------------------------------------------ bookkeeping
    @property
    def total_units(self) -> int:
        c = self.cfg
        return c.il.episodes + c.il.epochs + c.rl.episodes

    def _optimizer(self, lr: float) -> torch.optim.Optimizer:
        if self.cfg.optimizer == "adam":
            return torch.optim.Adam(self.net.parameters(), lr=lr)
        return torch.optim.SGD(self.net.parameters(), lr=lr, momentum=0.9)

    def _phase(self) -> str:
        c, n = self.cfg, self.counters
        if n["il_episodes"] < c.il.episodes:
            return "il_demo"
        if n["il_epochs"] < c.il.epochs:
            return "il_fit"
        return "rl" if n["rl_episodes"] < c.rl.episodes else "done"

    def family_of(self, seed: int) -> str:
        """The family episode seed ``seed`` plays (a pure function of the seed and the shares)."""
        rng = np.random.default_rng([seed, 0x46414D])
        return list(self.scenarios)[int(rng.choice(len(self.family_p), p=self.family_p))]

    def save(self) -> None:
        """Write ``state.pt`` atomically, then ``log.jsonl`` and ``curves.png``."""
        self.work.mkdir(parents=True, exist_ok=True)
        state = {"identity": json.dumps(self.cfg.identity(), sort_keys=True), "counters": dict(self.counters),
                 "net": self.net.state_dict(), "target": self.target.state_dict(), "opt": self.opt.state_dict(),
                 "memory": self.memory.state(), "rng": json.dumps(self.rng.bit_generator.state),
                 "log": json.dumps(self.log), "cpu_s": self.cpu_s, "wall_s": self.wall_s}
        tmp = self.work / "state.pt.tmp"
        torch.save(state, tmp)
        os.replace(tmp, self.work / "state.pt")
        with open(self.work / "log.jsonl", "w") as f:
            f.writelines(json.dumps(r) + "\n" for r in self.log)
        write_curves(self.log, self.work / "curves.png")

    def resume(self) -> bool:
        """Load ``state.pt`` if there is one (a run of another config is refused); True if loaded."""
        path = self.work / "state.pt"
        if not path.is_file():
            return False
        state = torch.load(path, map_location="cpu", weights_only=True)
        mine = json.dumps(self.cfg.identity(), sort_keys=True)
        if state["identity"] != mine:
            theirs = json.loads(state["identity"])
            keys = sorted(k for k in set(theirs) | set(self.cfg.identity()) if theirs.get(k) != self.cfg.identity().get(k))
            raise UserError([f"{path}: written by a run of another config (keys {', '.join(keys)} differ); expected "
                             f"the same config, or another work_dir (--work)"])
        self.counters = {k: int(state["counters"][k]) for k in COUNTERS}
        self.net.load_state_dict(state["net"])
        self.target.load_state_dict(state["target"])
        if self._phase() in ("rl", "done"):
            self.opt = self._optimizer(self.cfg.rl.lr)
        self.opt.load_state_dict(state["opt"])
        self.memory.load(state["memory"])
        self.rng.bit_generator.state = json.loads(state["rng"])
        self.log = json.loads(state["log"])
        self.cpu_s, self.wall_s = float(state["cpu_s"]), float(state["wall_s"])
        return True

    # ------------------------------------------------------------------ the units
    def _record(self, episode: Episode, **extra: Any) -> dict[str, Any]:
        return {"seed": episode.seed, "family": episode.family, "outcome": episode.outcome, "steps": episode.steps,
                "return": round(episode.discounted_return(self.gamma_bar), 5), **extra}

    def _store(self, episode: Episode, targets: np.ndarray) -> None:
        if episode.outcome != "timeout" or self.cfg.rl.keep_timeouts:
            self.memory.push(episode.owns, episode.entities, targets.astype(np.float32))

    def demo_unit(self) -> dict[str, Any]:
        i = self.counters["il_episodes"]
        seed = self.cfg.seed_base + i
        family = self.family_of(seed)
        sc = self.scenarios[family]
        ep = play_episode(sc, seed, orca_driver(sc), self.model_cfg, family)
        self._store(ep, imitation_targets(ep.rewards, self.gamma_bar))
        self.counters["il_episodes"] += 1
        return {"phase": "il_demo", "episode": i, **self._record(ep), "memory": self.memory.size}

    def _fit(self, index: np.ndarray) -> float:
        own, ent, mask, value = self.memory.batch(index)
        self.net.train()
        loss = torch.nn.functional.mse_loss(self.net(own, ent, mask), value)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return float(loss.detach())

    def fit_unit(self) -> dict[str, Any]:
        e = self.counters["il_epochs"]
        order = self.rng.permutation(self.memory.size)
        b = self.cfg.il.batch
        losses = [self._fit(order[s:s + b]) for s in range(0, len(order), b)]
        self.counters["il_epochs"] += 1
        if self.counters["il_epochs"] == self.cfg.il.epochs:
            self.target.load_state_dict(self.net.state_dict())
        return {"phase": "il_fit", "epoch": e, "loss": round(float(np.mean(losses)) if losses else float("nan"), 7)}

    def epsilon(self, j: int) -> float:
        r = self.cfg.rl
        return r.epsilon_start + (r.epsilon_end - r.epsilon_start) * min(1.0, j / r.epsilon_decay)

    def rl_unit(self) -> list[dict[str, Any]]:
        r, j = self.cfg.rl, self.counters["rl_episodes"]
        if j == 0:  # RL's own optimiser and learning rate (the original's set_learning_rate)
            self.opt = self._optimizer(r.lr)
            self.target.load_state_dict(self.net.state_dict())
        seed = self.cfg.seed_base + self.cfg.il.episodes + j
        family = self.family_of(seed)
        sc = self.scenarios[family]
        eps = self.epsilon(j)
        driver = SarlDriver(self.policy, sc, eps, self.rng)
        ep = play_episode(sc, seed, driver, self.model_cfg, family)
        self._store(ep, self.td_targets(ep))
        losses = []
        if self.memory.size:
            for _ in range(r.train_batches):
                losses.append(self._fit(self.rng.integers(0, self.memory.size, r.batch)))
        self.counters["rl_episodes"] += 1
        if self.counters["rl_episodes"] % r.target_update == 0:
            self.target.load_state_dict(self.net.state_dict())
        out = [{"phase": "rl", "episode": j, **self._record(ep), "epsilon": round(eps, 4),
                "explored": ep.steps and round(driver.explored / ep.steps, 4),
                "loss": round(float(np.mean(losses)), 7) if losses else None, "memory": self.memory.size}]
        done = self.counters["rl_episodes"]
        if r.eval_episodes and (done % r.eval_every == 0 or done == r.episodes):
            out.append(self.evaluate(done))
        return out

    def td_targets(self, ep: Episode) -> np.ndarray:
        """(T,) ``r_t + gamma_bar V_target(s_{t+1})``; the last decision: its reward at a collision or
        the goal, bootstrapped from the final state after a timeout."""
        nxt_own, nxt_ent = list(ep.owns[1:]), list(ep.entities[1:])
        if ep.outcome == "timeout" and ep.final_own is not None:
            nxt_own.append(ep.final_own)
            nxt_ent.append(ep.final_entities)
        v = self.target_policy.state_values(np.array(nxt_own, np.float32).reshape(-1, 7), nxt_ent)
        boot = np.zeros(ep.steps)
        boot[: len(v)] = v
        return ep.rewards + self.gamma_bar * boot

    def evaluate(self, after: int) -> dict[str, Any]:
        """Greedy episodes on the fixed evaluation seeds ``seed_base + EVAL_OFFSET + k``."""
        outcomes, returns = [], []
        for k in range(self.cfg.rl.eval_episodes):
            seed = self.cfg.seed_base + EVAL_OFFSET + k
            family = self.family_of(seed)
            sc = self.scenarios[family]
            ep = play_episode(sc, seed, SarlDriver(self.policy, sc, 0.0, self.rng), self.model_cfg, family)
            outcomes.append(ep.outcome)
            returns.append(ep.discounted_return(self.gamma_bar))
        n = len(outcomes)
        return {"phase": "eval", "after_rl_episodes": after, "episodes": n,
                **{o: round(outcomes.count(o) / n, 4) for o in ("success", "collision", "timeout")},
                "return": round(float(np.mean(returns)), 5)}

    # ------------------------------------------------------------------ the run
    def _bar(self, rec: dict[str, Any], per_unit_s: float) -> None:
        if self.quiet:
            return
        u, n = self.counters["unit"], self.total_units
        recent = [x for x in self.log if x["phase"] == "rl"][-50:]
        tail = (f" success(last {len(recent)}) {sum(x['outcome'] == 'success' for x in recent) / len(recent):.0%}"
                if recent else "")
        what = {"il_demo": f"demo {rec.get('outcome')}", "il_fit": f"fit loss {rec.get('loss', 0):.5f}",
                "rl": f"rl eps {rec.get('epsilon', 0):.2f} {rec.get('outcome')} loss {rec.get('loss') or 0:.5f}",
                "eval": f"eval success {rec.get('success', 0):.0%}"}[rec["phase"]]
        print(f"\r[{'#' * int(30 * u / max(n, 1)):<30}] {u}/{n} {what}{tail} {per_unit_s:.1f} s/unit "
              f"eta {per_unit_s * (n - u) / 60:.1f} min   ", end="", file=sys.stderr, flush=True)

    def run(self, stop_after: int | None = None) -> Path | None:
        """Play the remaining units (``stop_after``: stop, state saved, once the unit count reaches it).

        Returns the checkpoint written at the end, or None when stopped before it.
        """
        resumed = self.resume()
        if not self.quiet:
            print(f"sarl-train: {self.total_units} units ({self.cfg.il.episodes} demos, {self.cfg.il.epochs} "
                  f"epochs, {self.cfg.rl.episodes} RL episodes), {'resumed at unit ' + str(self.counters['unit']) if resumed else 'fresh'}, "
                  f"{sum(p.numel() for p in self.net.parameters())} parameters, work {self.work}", file=sys.stderr)
        since = 0
        while self._phase() != "done":
            if stop_after is not None and self.counters["unit"] >= stop_after:
                self.save()
                if not self.quiet:
                    print(f"\nsarl-train: stopped at unit {self.counters['unit']} (rerun to resume)", file=sys.stderr)
                return None
            phase = self._phase()
            c0, w0 = time.process_time(), time.perf_counter()
            recs = {"il_demo": lambda: [self.demo_unit()], "il_fit": lambda: [self.fit_unit()],
                    "rl": self.rl_unit}[phase]()
            self.counters["unit"] += 1
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            self.cpu_s += cpu
            self.wall_s += wall
            for rec in recs:
                rec.update(unit=self.counters["unit"], cpu_s=round(cpu, 3))
                self.log.append(rec)
            self._bar(recs[-1], self.cpu_s / max(self.counters["unit"], 1))
            since += 1
            if since >= self.cfg.save_every or self._phase() != phase:
                self.save()
                since = 0
        self.save()
        if not self.quiet:
            print(file=sys.stderr)
        return self.write_checkpoint()

    def write_checkpoint(self) -> Path:
        evals = [r for r in self.log if r["phase"] == "eval"]
        meta = {"train_config": self.cfg.model_dump(mode="json"), "command": self.command,
                "counters": dict(self.counters), "cpu_s": round(self.cpu_s, 1), "wall_s": round(self.wall_s, 1),
                "final_eval": evals[-1] if evals else None,
                "episode_seeds": [self.cfg.seed_base, self.cfg.seed_base + self.cfg.il.episodes + self.cfg.rl.episodes - 1],
                "eval_seeds": [self.cfg.seed_base + EVAL_OFFSET, self.cfg.seed_base + EVAL_OFFSET + self.cfg.rl.eval_episodes - 1]}
        out = Path(self.cfg.output)
        digest = save_checkpoint(out, self.net, self.model_cfg, meta)
        if not self.quiet:
            print(f"sarl-train: checkpoint {out} (sha256 {digest})", file=sys.stderr)
        return out
