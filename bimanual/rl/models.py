"""The PPO actor that starts as a trained ``closed_loop`` policy, and rsl-rl's PPO with a BC anchor.

:class:`ClosedLoopActor` subclasses rsl-rl's ``MLPModel`` only to replace its network: rsl-rl builds the
actor from ``cfg["actor"]["class_name"]`` and talks to it through ``MLPModel``'s interface (forward with
``stochastic_output``, the output distribution, log-probabilities, KL, normalization updates); the mean
here is the ``closed_loop`` network itself (:class:`~bimanual.policies.closed_loop.modeling_closed_loop.
ClosedLoopModel`) behind the policy's own lerobot normalization, so at iteration 0 the actor's mean action
*is* the policy's action, and the trained weights drop back into a lerobot checkpoint unchanged in layout.
The Gaussian around it is rsl-rl's ``GaussianDistribution`` in normalized action units (units of the
demonstrations' per-joint action std), so ``init_std`` 0.1 means a tenth of what the demos varied.

:class:`AnchoredPPO` subclasses rsl-rl's ``PPO`` for two things its constructor has no option for, and
leaves the PPO loss, storage, GAE and optimizer step to the library:

- a **behaviour-cloning anchor**: ``bc_coef * E_batch[ sum_j (mu_j(o) - mu_ref_j(o))^2 ]``, the squared
  distance (normalized action units, summed over the action's joints, averaged over the mini-batch) between
  the actor's mean and the frozen starting policy's on the mini-batch's observations, added to PPO's loss
  before its backward pass and gradient clipping. It goes in through rsl-rl's auxiliary-actor-loss hook (the
  ``symmetry`` extension's mirror loss, which ``PPO.update`` adds as ``coeff * compute_loss(actor, batch)``):
  :class:`BCAnchor` has that extension's interface. Reported as ``bc_anchor`` in the loss dict.
- a **critic warm-up**: for the first ``critic_warmup_iterations`` updates the actor's parameters are
  frozen, so a fresh critic's first, meaningless advantages cannot push a good policy around.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.models import MLPModel
from rsl_rl.modules import HiddenState
from rsl_rl.modules.distribution import GaussianDistribution
from tensordict import TensorDict
from torch import nn

from bimanual.constants import ACTION, OBS_ENV_STATE, OBS_STATE

#: rsl-rl names of the classes our presets use
ACTOR_CLASS = "bimanual.rl.models:ClosedLoopActor"
ALGORITHM_CLASS = "bimanual.rl.models:AnchoredPPO"
NORM_EPS = 1e-8  # lerobot's NormalizerProcessorStep eps


class PolicyLoadError(ValueError):
    """A checkpoint PPO cannot start from (a one-line message)."""


def _normalizer_stats(pipeline) -> dict[str, dict[str, torch.Tensor]]:
    for step in getattr(pipeline, "steps", []):
        stats = getattr(step, "_tensor_stats", None)
        if stats:
            return {
                k: {s: t.detach().to("cpu", torch.float32) for s, t in v.items()} for k, v in stats.items()
            }
    raise PolicyLoadError("the checkpoint's processors hold no normalization stats")


def affine(
    mode: str, stats: dict[str, torch.Tensor] | None, dim: int, inverse: bool
) -> tuple[torch.Tensor, ...]:
    """(offset, scale) of lerobot's normalization ``(x - offset) / scale``
    (``inverse``: the unnormalization ``offset + scale * n``).

    Exactly lerobot 0.6's arithmetic: MEAN_STD divides by ``std + eps`` and multiplies back by ``std``;
    MIN_MAX maps [min, max] to [-1, 1] (a zero range is replaced by eps); IDENTITY or no stats: (0, 1).
    """
    zero, one = torch.zeros(dim), torch.ones(dim)
    if mode == "IDENTITY" or stats is None:
        return zero, one
    if mode == "MEAN_STD":
        return stats["mean"].reshape(-1), (stats["std"] if inverse else stats["std"] + NORM_EPS).reshape(-1)
    if mode == "MIN_MAX":
        lo, hi = stats["min"].reshape(-1), stats["max"].reshape(-1)
        denom = torch.where(hi - lo == 0, torch.full_like(lo, NORM_EPS), hi - lo)
        return lo + denom / 2, denom / 2
    raise PolicyLoadError(f"normalization mode {mode} is not supported for PPO (MEAN_STD, MIN_MAX, IDENTITY)")


def norm_mode(cfg, feature_type: str) -> str:
    """The lerobot normalization mode (its name) a policy config gives a feature type."""
    mode = cfg.normalization_mapping.get(feature_type)
    return str(getattr(mode, "value", mode) or "IDENTITY")


def load_closed_loop(path: str | Path) -> tuple[Any, dict[str, dict[str, torch.Tensor]]]:
    """A ``closed_loop`` policy (on CPU) from a ``pretrained_model`` dir and its normalization stats.

    PolicyLoadError for another policy type, camera inputs, or a policy that does not re-plan every step
    (``n_action_steps > 1`` or temporal ensembling: the PPO actor emits one action per observation).
    """
    from bimanual.evaluate import EvalError, load_policy

    try:
        policy, pre, _, cfg = load_policy(Path(path), "cpu", None)
    except EvalError as exc:
        raise PolicyLoadError(str(exc)) from None
    if cfg.type != "closed_loop":
        raise PolicyLoadError(
            f"PPO fine-tuning starts from a closed_loop checkpoint, got a {cfg.type!r} policy"
        )
    if cfg.image_features:
        raise PolicyLoadError("the checkpoint reads cameras; PPO here runs on state observations only")
    if cfg.n_action_steps != 1 or cfg.temporal_ensemble_coeff is not None:
        raise PolicyLoadError(
            "the checkpoint runs action chunks open loop (n_action_steps > 1 or temporal ensembling); "
            "PPO needs a policy that re-plans every step"
        )
    return policy, _normalizer_stats(pre)


class FrozenMean(nn.Module):
    """A copy of an actor's mean (network + normalization) that never trains: the anchor's reference."""

    def __init__(self, actor: ClosedLoopActor) -> None:
        super().__init__()
        self.actor = copy.deepcopy(actor)
        self.actor.requires_grad_(False)
        self.actor.eval()

    @torch.no_grad()
    def forward(self, obs: TensorDict) -> torch.Tensor:
        return self.actor.mean_action(obs)


class ClosedLoopActor(MLPModel):
    """rsl-rl actor whose mean is a trained ``closed_loop`` network (see the module docstring).

    Built by rsl-rl as ``ClosedLoopActor(obs, obs_groups, "actor", num_actions, **cfg)``; ``policy_path``
    names the lerobot ``pretrained_model`` dir. The observation group must be the env's frame history
    ``(N, n_obs_steps * frame_dim)`` with frames ``[observation.state, observation.environment_state]``
    (the keys the policy reads, in that order), raw; the output is the normalized action.
    """

    is_recurrent: bool = False

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        policy_path: str,
        init_std: float = 0.1,
        learn_std: bool = False,
        std_type: str = "log",
    ) -> None:
        # MLPModel.__init__ would build rsl-rl's own MLP; this actor's network is the policy's, so only
        # nn.Module is initialized and the attributes MLPModel's methods read are set here.
        nn.Module.__init__(self)
        self.obs_groups, self.obs_dim = self._get_obs_dim(obs, obs_groups, obs_set)
        self.obs_normalization = False
        self.obs_normalizer = nn.Identity()
        policy, stats = load_closed_loop(policy_path)
        cfg = policy.config
        self.policy_config = cfg
        self.model = policy.model
        self.vector_keys = list(self.model.vector_keys)
        self.sizes = [cfg.input_features[k].shape[0] for k in self.vector_keys]
        self.n_obs_steps = cfg.n_obs_steps
        frame_dim = sum(self.sizes)
        if self.obs_dim != self.n_obs_steps * frame_dim:
            raise PolicyLoadError(
                f"the policy reads {self.n_obs_steps} frames of {frame_dim} values "
                f"({', '.join(self.vector_keys)}); the env gives {self.obs_dim} values"
            )
        if cfg.output_features[ACTION].shape[0] != output_dim:
            raise PolicyLoadError(
                f"the policy outputs {cfg.output_features[ACTION].shape[0]} actions, "
                f"the env takes {output_dim}"
            )
        kinds = {OBS_STATE: "STATE", OBS_ENV_STATE: "ENV"}
        offs, scales = zip(
            *(
                affine(norm_mode(cfg, kinds[k]), stats.get(k), n, inverse=False)
                for k, n in zip(self.vector_keys, self.sizes, strict=True)
            ),
            strict=True,
        )
        self.register_buffer("obs_offset", torch.cat(offs))
        self.register_buffer("obs_scale", torch.cat(scales))
        act_off, act_scale = affine(norm_mode(cfg, "ACTION"), stats.get(ACTION), output_dim, inverse=True)
        #: env action = action_offset + action_scale * (this actor's output): the policy's unnormalizer
        self.register_buffer("action_offset", act_off)
        self.register_buffer("action_scale", act_scale)
        self.distribution = GaussianDistribution(
            output_dim, init_std=init_std, std_type=std_type, learn_std=learn_std
        )

    def mean_action(self, obs: TensorDict) -> torch.Tensor:
        """The policy's normalized action for each observation history (no sampling)."""
        x = torch.cat([obs[g] for g in self.obs_groups], dim=-1)
        frames = (x.view(x.shape[0], self.n_obs_steps, -1) - self.obs_offset) / self.obs_scale
        parts = torch.split(frames, self.sizes, dim=-1)
        chunk = self.model(dict(zip(self.vector_keys, parts, strict=True)))
        return chunk[:, 0]  # n_action_steps == 1: the chunk's first action is the one executed

    def forward(
        self,
        obs: TensorDict,
        masks: torch.Tensor | None = None,
        hidden_state: HiddenState = None,
        stochastic_output: bool = False,
    ) -> torch.Tensor:
        mean = self.mean_action(obs)
        if stochastic_output:
            self.distribution.update(mean)
            return self.distribution.sample()
        return mean

    def update_normalization(self, obs: TensorDict) -> None:
        """No-op: the normalization is the checkpoint's and stays so (the export reuses its processors)."""

    def reference(self) -> FrozenMean:
        """A frozen copy of the current mean (the BC anchor's target)."""
        return FrozenMean(self)

    def as_jit(self) -> nn.Module:
        raise NotImplementedError(
            "export the lerobot checkpoint instead (bimanual.rl.run.export_closed_loop)"
        )

    def as_onnx(self, verbose: bool) -> nn.Module:
        raise NotImplementedError(
            "export the lerobot checkpoint instead (bimanual.rl.run.export_closed_loop)"
        )

    def policy_state_dict(self) -> dict[str, torch.Tensor]:
        """The ``closed_loop`` policy's state dict (its ``model.`` prefix) for a lerobot checkpoint."""
        return {f"model.{k}": v.detach().cpu() for k, v in self.model.state_dict().items()}


class BCAnchor:
    """The behaviour-cloning anchor, with the interface of rsl-rl's ``Symmetry`` extension (see the module
    docstring): ``augment_batch`` leaves the batch alone and ``compute_loss`` returns the anchor loss, which
    ``PPO.update`` adds to its loss times ``mirror_loss_coeff`` (= ``bc_coef``)."""

    use_data_augmentation = False
    use_mirror_loss = True

    def __init__(self, reference: nn.Module, bc_coef: float) -> None:
        self.reference = reference
        self.mirror_loss_coeff = float(bc_coef)

    def augment_batch(self, batch: Any, original_batch_size: int) -> None:
        return None

    def compute_loss(self, actor: MLPModel, batch: Any, original_batch_size: int) -> torch.Tensor:
        # PPO.update ran the actor on this mini-batch just before: its distribution's mean is mu(o) with grad
        mean = actor.output_mean[:original_batch_size]
        target = self.reference(batch.observations[:original_batch_size])
        return (mean - target).pow(2).sum(dim=-1).mean()


class AnchoredPPO(PPO):
    """rsl-rl ``PPO`` plus ``bc_coef`` (the BC anchor; 0: none) and ``critic_warmup_iterations`` (see the
    module docstring). Every other argument is ``PPO``'s."""

    def __init__(
        self,
        actor: MLPModel,
        critic: MLPModel,
        storage,
        *,
        bc_coef: float = 0.0,
        critic_warmup_iterations: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__(actor, critic, storage, **kwargs)
        if bc_coef < 0 or critic_warmup_iterations < 0:
            raise ValueError("bc_coef and critic_warmup_iterations must be >= 0")
        self.bc_coef = float(bc_coef)
        self.critic_warmup_iterations = int(critic_warmup_iterations)
        self.updates_done = 0
        if self.bc_coef > 0:
            if not hasattr(actor, "reference"):
                raise ValueError(
                    "bc_coef > 0 needs an actor started from a policy (a closed_loop checkpoint)"
                )
            if self.symmetry is not None:
                raise ValueError(
                    "the BC anchor uses the symmetry extension's loss hook: use one or the other"
                )
            self.symmetry = BCAnchor(actor.reference().to(self.device), self.bc_coef)  # type: ignore[assignment]

    def update(self) -> dict[str, float]:
        warmup = self.updates_done < self.critic_warmup_iterations
        frozen = [p for p in self.actor.parameters() if p.requires_grad] if warmup else []
        for p in frozen:
            p.requires_grad_(False)
        try:
            losses = super().update()
        finally:
            for p in frozen:
                p.requires_grad_(True)
        self.updates_done += 1
        if isinstance(self.symmetry, BCAnchor) and "symmetry" in losses:
            losses["bc_anchor"] = losses.pop("symmetry")
        losses["actor_frozen"] = float(warmup)
        return losses

    def save(self) -> dict:
        out = super().save()
        out["updates_done"] = self.updates_done
        if isinstance(self.symmetry, BCAnchor):
            out["bc_reference_state_dict"] = self.symmetry.reference.state_dict()
        return out

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        out = super().load(loaded_dict, load_cfg, strict)
        self.updates_done = int(loaded_dict.get("updates_done", 0))
        if isinstance(self.symmetry, BCAnchor) and "bc_reference_state_dict" in loaded_dict:
            self.symmetry.reference.load_state_dict(loaded_dict["bc_reference_state_dict"])
        return out
