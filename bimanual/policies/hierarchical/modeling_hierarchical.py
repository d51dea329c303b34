"""``hierarchical`` policy: a leg MLP and an arm MLP over a short history, one action per control step."""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn

from bimanual.policies.closed_loop.modeling_closed_loop import mlp
from bimanual.policies.hierarchical.configuration_hierarchical import PARTS, HierarchicalConfig

#: normalization spreads below this are widened to it (near-constant inputs, such as a fixed command)
STD_FLOOR = 1e-2


class Part(nn.Module):
    """One sub-policy: selected inputs of the last ``n_frames`` frames -> its actions, normalized inside.

    ``in_idx`` picks its inputs from a frame (``observation.state`` then ``observation.environment_state``),
    ``out_idx`` says where its actions go; the buffers hold its normalization (raw = mean + std * x).
    """

    def __init__(
        self, in_idx: list[int], out_idx: list[int], n_frames: int, hidden: int, layers: int
    ) -> None:
        super().__init__()
        self.n_frames = n_frames
        self.register_buffer("in_idx", torch.tensor(in_idx, dtype=torch.long), persistent=False)
        self.register_buffer("out_idx", torch.tensor(out_idx, dtype=torch.long), persistent=False)
        self.register_buffer("in_mean", torch.zeros(len(in_idx)))
        self.register_buffer("in_std", torch.ones(len(in_idx)))
        self.register_buffer("out_mean", torch.zeros(len(out_idx)))
        self.register_buffer("out_std", torch.ones(len(out_idx)))
        self.net = mlp(n_frames * len(in_idx), hidden, layers, len(out_idx), 0.0)

    def set_stats(self, frame_mean: Tensor, frame_std: Tensor, act_mean: Tensor, act_std: Tensor) -> None:
        """Normalization from the dataset's per-value statistics of a whole frame and action."""
        self.in_mean.copy_(frame_mean[self.in_idx])
        self.in_std.copy_(frame_std[self.in_idx].clamp_min(STD_FLOOR))
        self.out_mean.copy_(act_mean[self.out_idx])
        self.out_std.copy_(act_std[self.out_idx].clamp_min(STD_FLOOR))

    def normalized_input(self, frames: Tensor) -> Tensor:
        """``(B, T, frame)`` raw frames -> ``(B, n_frames, inputs)`` normalized (the latest frames)."""
        x = frames[:, -self.n_frames :].index_select(-1, self.in_idx)
        return (x - self.in_mean) / self.in_std

    def forward_normalized(self, x: Tensor) -> Tensor:
        return self.net(x.flatten(1))

    def forward(self, frames: Tensor) -> Tensor:
        """Raw actions ``(B, outputs)``."""
        return self.out_mean + self.out_std * self.forward_normalized(self.normalized_input(frames))

    def normalized_target(self, action: Tensor) -> Tensor:
        return (action.index_select(-1, self.out_idx) - self.out_mean) / self.out_std


def _indices(names: list[str], wanted: list[str]) -> list[int]:
    where = {n: i for i, n in enumerate(names)}
    return [where[n] for n in wanted]


#: what must agree between a policy and the run it takes its legs from
LEG_KEYS = (
    "state_names",
    "leg_env_state_names",
    "leg_action_names",
    "n_obs_steps",
    "leg_hidden_dim",
    "leg_layers",
)


def check_legs_from(path: Path, config: HierarchicalConfig) -> Path:
    """The model dir of ``path`` if its leg policy fits ``config`` (ValueError naming what differs)."""
    from bimanual.artifacts import ArtifactError, Checkpoint

    try:
        model_dir = Checkpoint.locate(Path(path)).model_dir
    except ArtifactError as exc:
        raise ValueError(f"legs_from: {exc}") from None
    other = json.loads((model_dir / "config.json").read_text())
    if other.get("type") != "hierarchical":
        raise ValueError(f"legs_from {path} is a {other.get('type')!r} policy, not hierarchical")
    for key in LEG_KEYS:
        if other.get(key) != getattr(config, key):
            raise ValueError(f"legs_from {path}: its {key} differs from this policy's")
    return model_dir


class HierarchicalPolicy(PreTrainedPolicy):
    """Leg and arm policies as one; see :class:`HierarchicalConfig`.

    ``select_action`` keeps the last ``n_obs_steps`` frames (the first frame after ``reset()`` fills the
    history, as lerobot pads an episode's start) and runs both parts every step.
    """

    config_class = HierarchicalConfig
    name = "hierarchical"

    def __init__(
        self,
        config: HierarchicalConfig,
        dataset_stats: dict[str, dict[str, Any]] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(config)
        config.validate_features()
        self.config = config
        frame_names = [*config.state_names, *config.env_state_names]
        leg_in = [*config.state_names, *config.leg_env_state_names]
        arm_out = [n for n in config.action_names if n not in set(config.leg_action_names)]
        self.legs = Part(
            _indices(frame_names, leg_in),
            _indices(config.action_names, config.leg_action_names),
            config.n_obs_steps,
            config.leg_hidden_dim,
            config.leg_layers,
        )
        self.arms = Part(
            list(range(len(frame_names))),
            _indices(config.action_names, arm_out),
            config.arm_obs_steps,
            config.arm_hidden_dim,
            config.arm_layers,
        )
        if dataset_stats is not None:
            self._set_stats(dataset_stats)
            if config.legs_from:
                self.load_legs(Path(config.legs_from))
                config.legs_init_from, config.legs_from = str(config.legs_from), None
        self._freeze()
        self.reset()

    # ----- building -----
    def _set_stats(self, stats: dict[str, dict[str, Any]]) -> None:
        def vec(key: str, stat: str, size: int, fill: float) -> Tensor:
            if key not in stats:
                return torch.full((size,), fill)
            return torch.as_tensor(np.asarray(stats[key][stat], dtype=np.float32)).reshape(-1)

        c = self.config
        mean = torch.cat([vec(OBS_STATE, "mean", len(c.state_names), 0.0)] + (
            [vec(OBS_ENV_STATE, "mean", len(c.env_state_names), 0.0)] if c.env_state_names else []
        ))
        std = torch.cat([vec(OBS_STATE, "std", len(c.state_names), 1.0)] + (
            [vec(OBS_ENV_STATE, "std", len(c.env_state_names), 1.0)] if c.env_state_names else []
        ))
        a_mean = vec(ACTION, "mean", len(c.action_names), 0.0)
        a_std = vec(ACTION, "std", len(c.action_names), 1.0)
        for part in (self.legs, self.arms):
            part.set_stats(mean, std, a_mean, a_std)

    def load_legs(self, path: Path) -> None:
        """Take the leg policy (weights and normalization) of another hierarchical run or checkpoint; its
        leg inputs and outputs must have the same names as this one's (ValueError otherwise)."""
        from safetensors.torch import load_file

        model_dir = check_legs_from(path, self.config)
        weights = load_file(str(model_dir / "model.safetensors"))
        self.legs.load_state_dict({k[len("legs.") :]: v for k, v in weights.items() if k.startswith("legs.")})

    def _freeze(self) -> None:
        for name in PARTS:
            train = self.config.train_parts in (name, "all")
            for p in getattr(self, name).parameters():
                p.requires_grad_(train)

    def trained_parts(self) -> list[Part]:
        return [getattr(self, n) for n in PARTS if self.config.train_parts in (n, "all")]

    def get_optim_params(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    # ----- acting -----
    def reset(self) -> None:
        """Forget the observation history."""
        self._frames: deque[Tensor] = deque(maxlen=self.config.n_obs_steps)

    def _frame(self, batch: dict[str, Tensor]) -> Tensor:
        parts = [batch[OBS_STATE]]
        if self.config.env_state_names:
            parts.append(batch[OBS_ENV_STATE])
        return torch.cat(parts, dim=-1).float()

    def _act(self, frames: Tensor) -> Tensor:
        b = frames.shape[0]
        action = frames.new_zeros(b, len(self.config.action_names))
        for part in (self.legs, self.arms):
            action[:, part.out_idx] = part(frames)
        return action

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """Actions ``(B, 1, A)`` for a batch of histories ``(B, n_obs_steps, ...)`` (or single frames)."""
        frames = self._frame(batch)
        if frames.ndim == 2:
            frames = frames.unsqueeze(1)
        return self._act(frames).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """The next action ``(B, A)`` for the current observation ``{key: (B, ...)}``."""
        frame = self._frame(batch)
        if self._frames and self._frames[-1].shape != frame.shape:
            raise ValueError("the batch of environments changed; call reset() first")
        while len(self._frames) < self.config.n_obs_steps - 1:
            self._frames.append(frame)
        self._frames.append(frame)
        history = torch.stack(list(self._frames), dim=1)
        n_state = len(self.config.state_names)
        split = {OBS_STATE: history[..., :n_state], OBS_ENV_STATE: history[..., n_state:]}
        return self.predict_action_chunk(split)[:, 0]  # through the method: evaluation times it

    # ----- training -----
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """L1 between predicted and demonstrated actions, in each trained part's normalized units."""
        frames = self._frame(batch)
        if frames.ndim == 2:
            frames = frames.unsqueeze(1).expand(-1, self.config.n_obs_steps, -1)
        target = batch[ACTION]
        if target.ndim == 3:
            target = target[:, 0]
        losses, logs = [], {}
        for name in PARTS:
            part = getattr(self, name)
            x = part.normalized_input(frames)
            if self.training and self.config.obs_noise_std > 0:
                x = x + self.config.obs_noise_std * torch.randn_like(x)
            err = (part.forward_normalized(x) - part.normalized_target(target)).abs().mean()
            logs[f"{name}_l1"] = err.item()
            if part in self.trained_parts():
                losses.append(err)
        loss = torch.stack(losses).mean()
        return loss, logs
