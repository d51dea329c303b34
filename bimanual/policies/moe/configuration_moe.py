"""Config of ``moe``: a mixture-of-experts policy over a short observation history.

A shared backbone (as ``closed_loop``'s: an MLP over the flattened history, or a GRU over its frames) feeds
``n_experts`` action heads and a gating network; the gate's softmax mixes the heads (all of them, or the
``top_k`` it ranks highest). Meant for parkour (walk / jump / climb / land heads), where one network per
motion type is the product's description of the policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig

from bimanual.policies.closed_loop.configuration_closed_loop import HistoryBackboneConfig, check_at_least

#: load-balancing terms (``MoEConfig.balance_loss``); see ``bimanual.policies.moe.modeling_moe.balance_loss``
BALANCE_LOSSES = ("switch", "entropy", "none")
#: the product's four parkour skills; only labels: which head learns what is up to training
DEFAULT_EXPERT_NAMES = ("walk", "jump", "climb", "land")


@PreTrainedConfig.register_subclass("moe")
@dataclass
class MoEConfig(HistoryBackboneConfig):
    """Mixture of experts over the last ``n_obs_steps`` frames of state, environment state and cameras.

    Inputs, history and backbone as ``closed_loop`` (``HistoryBackboneConfig``): ``observation.state``,
    ``observation.environment_state`` and a keypoint encoding of each camera per frame, mean/std normalized;
    ``backbone="mlp"`` flattens the history, ``"gru"`` runs a GRU over it. The backbone's ``backbone_dim``
    features go to

    * ``n_experts`` heads, each an MLP with ``expert_layers`` hidden layers of ``expert_hidden_dim`` that
      predicts the ``chunk_size`` x action chunk; ``expert_names`` labels them in logs (default walk / jump /
      climb / land when there are four);
    * a gate (an MLP with one hidden layer of ``gate_hidden_dim``, or one linear layer when it is 0) whose
      softmax over the experts weighs the heads. ``top_k`` (None: every head) runs only the k heads the gate
      ranks highest for each sample: their weights are the softmax over those k logits, except for k = 1,
      where the single head is scaled by its full-softmax probability (Switch Transformer), as a weight of
      exactly 1 would give the gate no gradient. ``gate_noise_std`` adds Gaussian noise to the gate's logits
      in training (noisy top-k gating) so that routing keeps exploring.

    The loss is the action loss (L1 or MSE) plus ``balance_weight`` x a load-balancing term, so the gate
    neither sends every sample to one expert nor leaves all of them equally weighted:

    * ``"switch"`` (Switch Transformer): K x sum_i f_i P_i, with f_i the fraction of the batch whose
      highest-ranked expert is i and P_i the batch-mean gate probability of i; 1 when the routing is
      balanced, K when it has collapsed onto one expert;
    * ``"entropy"``: log K - H(mean gate), 0 when the batch-mean gate is uniform, log K when it has collapsed;
    * ``"none"``: no term (the collapse it guards against can then be seen in the logged gate use).

    ``sharpness_weight`` x the mean per-sample gate entropy is added on top (0 by default): the balancing
    terms spread the load over the batch, this one pushes each sample to a decisive choice, against a gate
    that stays uniform. The loss dict logs the action loss, the balancing term, the entropy of the
    batch-mean gate (``gate_entropy``, nats; log K = uniform use), the mean per-sample entropy
    (``gate_sample_entropy``) and each expert's batch-mean gate weight (``gate_<name>``).
    """

    backbone_dim: int = 256
    backbone_layers: int = 2
    n_experts: int = 4
    expert_names: list[str] = field(default_factory=lambda: list(DEFAULT_EXPERT_NAMES))
    expert_hidden_dim: int = 256
    expert_layers: int = 1
    gate_hidden_dim: int = 64
    top_k: int | None = None
    gate_noise_std: float = 0.0
    balance_loss: str = "switch"
    balance_weight: float = 0.01
    sharpness_weight: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.balance_loss not in BALANCE_LOSSES:
            raise ValueError(
                f"balance_loss must be one of {', '.join(BALANCE_LOSSES)}, got {self.balance_loss!r}"
            )
        if self.n_experts < 2:
            raise ValueError(f"n_experts must be >= 2 (one expert is a plain MLP), got {self.n_experts}")
        if len(self.expert_names) != self.n_experts:
            if list(self.expert_names) == list(DEFAULT_EXPERT_NAMES):
                # the default labels fit four experts; other counts get numbered ones
                self.expert_names = [f"expert{i}" for i in range(self.n_experts)]
            else:
                raise ValueError(
                    f"expert_names has {len(self.expert_names)} names for n_experts={self.n_experts}"
                )
        if len(set(self.expert_names)) != len(self.expert_names):
            raise ValueError(f"expert_names must be distinct, got {self.expert_names}")
        if self.top_k is not None and not 1 <= self.top_k <= self.n_experts:
            raise ValueError(f"top_k must be None or in [1, n_experts={self.n_experts}], got {self.top_k}")
        check_at_least(self, 1, "backbone_dim", "backbone_layers", "expert_hidden_dim")
        if self.expert_layers < 0 or self.gate_hidden_dim < 0:
            raise ValueError("expert_layers and gate_hidden_dim must be >= 0")
        check_at_least(self, 0, "gate_noise_std", "balance_weight", "sharpness_weight")

    @property
    def active_experts(self) -> int:
        """Heads that run for one sample: ``top_k``, or all of them."""
        return self.n_experts if self.top_k is None else self.top_k
