"""``moe`` policy: a shared backbone over the observation history, expert action heads and a softmax gate."""

from __future__ import annotations

import math

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor, nn

from bimanual.policies.closed_loop.modeling_closed_loop import HistoryActing, HistoryNet, chunk_loss, mlp
from bimanual.policies.moe.configuration_moe import MoEConfig


def entropy(probs: Tensor, dim: int = -1) -> Tensor:
    """Shannon entropy (nats) of probability vectors along ``dim`` (0 log 0 counted as 0)."""
    return -(probs * probs.clamp_min(1e-12).log()).sum(dim)


def balance_loss(probs: Tensor, kind: str) -> Tensor:
    """Load-balancing term of a batch of gate distributions ``probs`` (B, K).

    ``"switch"``: K x sum_i f_i P_i, f_i the fraction of samples whose highest gate weight is expert i (not
    differentiable; the gradient flows through P_i, the batch-mean probability): 1 for balanced routing
    (f = P = 1/K), K for a batch routed wholly to one expert with certainty. ``"entropy"``: log K minus the
    entropy of the batch-mean gate: 0 when the experts are used equally on average, log K at a collapse.
    ``"none"``: 0.
    """
    k = probs.shape[-1]
    mean = probs.mean(0)
    if kind == "switch":
        frac = torch.bincount(probs.argmax(-1), minlength=k).to(probs.dtype) / probs.shape[0]
        return k * (frac * mean).sum()
    if kind == "entropy":
        return math.log(k) - entropy(mean)
    if kind == "none":
        return probs.new_zeros(())
    raise ValueError(f"unknown balance loss {kind!r}")


def route(probs: Tensor, logits: Tensor, top_k: int | None) -> Tensor:
    """Per-sample head weights (B, K): the gate's softmax, or for ``top_k`` only the k best-ranked heads
    (softmax over their logits; for k = 1 the head's full-softmax probability) and zeros elsewhere."""
    if top_k is None or top_k == probs.shape[-1]:
        return probs
    idx = logits.topk(top_k, dim=-1).indices
    chosen = probs.gather(-1, idx) if top_k == 1 else torch.softmax(logits.gather(-1, idx), dim=-1)
    return torch.zeros_like(probs).scatter(-1, idx, chosen)


class MoEModel(HistoryNet):
    """Normalized observation history ``{key: (B, T, ...)}`` -> (action chunk ``(B, chunk, A)``, gate
    probabilities ``(B, K)``, head weights ``(B, K)``, zero for a head that did not run)."""

    def __init__(self, config: MoEConfig) -> None:
        super().__init__()
        self.config = config
        frame_dim = self._build_inputs(config)
        self.action_dim = config.action_feature.shape[0]
        d = config.backbone_dim
        if config.backbone == "mlp":
            self.trunk = self._stack(config.n_obs_steps * frame_dim, config.backbone_layers)
        else:
            self._build_gru(frame_dim, d)
            self.trunk = self._stack(d, config.backbone_layers - 1)
        out_dim = config.chunk_size * self.action_dim
        self.experts = nn.ModuleList(
            mlp(d, config.expert_hidden_dim, config.expert_layers, out_dim, config.dropout)
            for _ in range(config.n_experts)
        )
        if config.gate_hidden_dim > 0:
            self.gate = mlp(d, config.gate_hidden_dim, 1, config.n_experts, 0.0)
        else:
            self.gate = nn.Linear(d, config.n_experts)

    def _stack(self, in_dim: int, n: int) -> nn.Sequential:
        """``n`` Linear-ReLU(-Dropout) layers of width ``backbone_dim`` (none: identity)."""
        layers: list[nn.Module] = []
        for _ in range(n):
            layers += [nn.Linear(in_dim, self.config.backbone_dim), nn.ReLU()]
            if self.config.dropout > 0:
                layers.append(nn.Dropout(self.config.dropout))
            in_dim = self.config.backbone_dim
        return nn.Sequential(*layers)

    def features(self, frames: dict[str, Tensor]) -> Tensor:
        """The shared backbone's ``(B, backbone_dim)`` features of a history."""
        x = self.frame_vectors(frames)
        return self.trunk(x.flatten(1) if self.config.backbone == "mlp" else self.gru_last(x))

    def gate_logits(self, h: Tensor) -> Tensor:
        logits = self.gate(h)
        if self.training and self.config.gate_noise_std > 0:
            logits = logits + self.config.gate_noise_std * torch.randn_like(logits)
        return logits

    def forward(self, frames: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        h = self.features(frames)
        logits = self.gate_logits(h)
        probs = torch.softmax(logits, dim=-1)
        weights = route(probs, logits, self.config.top_k)
        b = h.shape[0]
        if self.config.top_k is None:
            outs = torch.stack([head(h) for head in self.experts], dim=1)  # (B, K, out)
            out = (weights.unsqueeze(-1) * outs).sum(1)
        else:
            # sparse dispatch: each head runs on the samples routed to it, and only on those
            out = h.new_zeros(b, self.config.chunk_size * self.action_dim)
            for i, head in enumerate(self.experts):
                rows = (weights[:, i] > 0).nonzero(as_tuple=True)[0]
                if rows.numel():
                    out = out.index_add(0, rows, weights[rows, i, None] * head(h[rows]))
        return out.view(b, self.config.chunk_size, self.action_dim), probs, weights

    def parameter_counts(self) -> dict[str, int]:
        """Parameters of the backbone (camera encoders included), one expert head, the gate, all of them,
        and the active ones (what one sample runs through: backbone + gate + ``active_experts`` heads)."""

        def count(module: nn.Module) -> int:
            return sum(p.numel() for p in module.parameters())

        head = count(self.experts[0])
        gate = count(self.gate)
        total = count(self)
        backbone = total - gate - head * len(self.experts)
        return {
            "backbone": backbone,
            "expert_head": head,
            "gate": gate,
            "total": total,
            "active": backbone + gate + head * self.config.active_experts,
        }


class MoEPolicy(HistoryActing, PreTrainedPolicy):
    """Mixture-of-experts imitation policy; see :class:`MoEConfig`.

    Acts like ``closed_loop``: ``select_action`` keeps the last ``n_obs_steps`` observations per input
    (the first one after ``reset()`` fills the queue, as lerobot pads an episode's start) and runs the
    network every ``n_action_steps`` steps. The gate weights of the latest network call are kept in
    ``last_gate`` ``(B, K)``, and ``gate_probs`` gives them for any batch of histories.
    """

    config_class = MoEConfig
    name = "moe"
    model_class = MoEModel

    def __init__(self, config: MoEConfig, **kwargs) -> None:
        super().__init__(config, **kwargs)
        self.last_gate: Tensor | None = None

    def reset(self) -> None:
        """Forget the observation history and any queued actions."""
        self.reset_history()

    @torch.no_grad()
    def gate_probs(self, batch: dict[str, Tensor]) -> Tensor:
        """The gate's softmax ``(B, K)`` (no noise) for a batch of normalized histories or single frames."""
        return torch.softmax(self.model.gate(self.model.features(self._history(batch))), dim=-1)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Normalized actions ``(B, chunk_size, A)`` for a batch of histories (or of single frames)."""
        actions, probs, _ = self.model(self._history(batch))
        self.last_gate = probs
        return actions

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Masked L1 / MSE on the action chunk + ``balance_weight`` x the balancing term (+ the sharpness
        term); the dict logs each part, the gate entropies and every expert's mean gate weight."""
        cfg = self.config
        pred, probs, _ = self.model(self.noisy_inputs(self._history(batch)))
        action_loss = chunk_loss(pred, batch, cfg.loss)
        balance = balance_loss(probs, cfg.balance_loss)
        sample_entropy = entropy(probs).mean()
        loss = action_loss + cfg.balance_weight * balance + cfg.sharpness_weight * sample_entropy
        mean_gate = probs.detach().mean(0)
        info = {
            f"{cfg.loss}_loss": action_loss.item(),
            "balance_loss": balance.item(),
            "gate_entropy": entropy(mean_gate).item(),
            "gate_sample_entropy": sample_entropy.item(),
        }
        info.update({f"gate_{name}": w.item() for name, w in zip(cfg.expert_names, mean_gate, strict=True)})
        return loss, info
