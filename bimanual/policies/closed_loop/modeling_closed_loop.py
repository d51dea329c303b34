"""``closed_loop`` policy: an MLP or GRU over the last ``n_obs_steps`` observations, re-planned every step."""

from __future__ import annotations

from collections import deque

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn

from bimanual.policies.closed_loop.configuration_closed_loop import ClosedLoopConfig, HistoryBackboneConfig


def mlp(in_dim: int, hidden_dim: int, n_hidden: int, out_dim: int, dropout: float) -> nn.Sequential:
    """``n_hidden`` Linear-ReLU(-Dropout) layers of width ``hidden_dim`` and a linear output layer."""
    layers: list[nn.Module] = []
    dim = in_dim
    for _ in range(n_hidden):
        layers += [nn.Linear(dim, hidden_dim), nn.ReLU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        dim = hidden_dim
    layers.append(nn.Linear(dim, out_dim))
    return nn.Sequential(*layers)


class KeypointEncoder(nn.Module):
    """A camera frame -> ``out_dim`` features: four strided convolutions, then a spatial soft-argmax that
    reduces each of ``num_keypoints`` feature maps to its expected (x, y) image position."""

    def __init__(self, in_channels: int, out_dim: int, num_keypoints: int = 32) -> None:
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(in_channels, 32, 5, stride=2, padding=2),
            nn.ReLU(),
            nn.Conv2d(32, 64, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(64, num_keypoints, 1),
        )
        self.out = nn.Linear(2 * num_keypoints, out_dim)

    def forward(self, images: Tensor) -> Tensor:
        feat = self.conv(images)  # (N, K, h, w)
        n, k, h, w = feat.shape
        attn = torch.softmax(feat.flatten(2), dim=-1)  # (N, K, h*w)
        ys = torch.linspace(-1.0, 1.0, h, device=feat.device, dtype=feat.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=feat.device, dtype=feat.dtype)
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
        grid = torch.stack([grid_x.flatten(), grid_y.flatten()], dim=-1)  # (h*w, 2)
        return self.out((attn @ grid).reshape(n, 2 * k))


class HistoryNet(nn.Module):
    """What the ``closed_loop`` and ``moe`` networks share: a history ``{key: (B, T, ...)}`` as one vector
    per frame (``observation.state``, ``observation.environment_state`` or its values at ``env_index``,
    then each camera's keypoints), and the GRU backbone's frame projection and recurrence."""

    def _build_inputs(self, config: HistoryBackboneConfig, env_idx: list[int] | None = None) -> int:
        """Set the input keys, the environment-state selection (``env_idx``: all values when None) and
        the camera encoders; return the width of one frame's vector."""
        self.vector_keys = [k for k in (OBS_STATE, OBS_ENV_STATE) if k in config.input_features]
        self.image_keys = list(config.image_features)
        env_idx = env_idx if OBS_ENV_STATE in self.vector_keys else None
        # a buffer (not saved: the indices live in the config) so that it follows the module's device
        index = None if env_idx is None else torch.tensor(env_idx, dtype=torch.long)
        self.register_buffer("env_index", index, persistent=False)
        frame_dim = sum(
            len(env_idx) if k == OBS_ENV_STATE and env_idx is not None else config.input_features[k].shape[0]
            for k in self.vector_keys
        )
        self.encoders = nn.ModuleDict(
            {
                key.replace(".", "_"): KeypointEncoder(ft.shape[0], config.image_feature_dim)
                for key, ft in config.image_features.items()
            }
        )
        return frame_dim + len(self.image_keys) * config.image_feature_dim

    def _build_gru(self, frame_dim: int, width: int) -> None:
        self.frame_in = nn.Sequential(nn.Linear(frame_dim, width), nn.ReLU())
        self.gru = nn.GRU(width, width, batch_first=True)

    def select_env_state(self, env_state: Tensor) -> Tensor:
        """The environment_state values that are inputs (all of them without ``env_index``)."""
        return env_state if self.env_index is None else env_state.index_select(-1, self.env_index)

    def frame_vectors(self, frames: dict[str, Tensor]) -> Tensor:
        """``(B, T, frame_dim)``, oldest frame first."""
        parts = [
            self.select_env_state(frames[k]) if k == OBS_ENV_STATE else frames[k] for k in self.vector_keys
        ]
        for key in self.image_keys:
            img = frames[key]  # (B, T, C, H, W)
            b, t = img.shape[:2]
            parts.append(self.encoders[key.replace(".", "_")](img.flatten(0, 1)).view(b, t, -1))
        return torch.cat(parts, dim=-1)

    def gru_last(self, x: Tensor) -> Tensor:
        """The GRU's output ``(B, width)`` at the latest frame of ``x`` ``(B, T, frame_dim)``."""
        seq, _ = self.gru(self.frame_in(x))
        return seq[:, -1]


class ClosedLoopModel(HistoryNet):
    """Normalized observation history ``{key: (B, T, ...)}`` -> normalized action chunk ``(B, chunk, A)``.

    With ``env_state_input_indices`` only those environment_state values enter the network; with
    ``aux_target_indices`` a linear head on the last hidden layer estimates those values (``forward_aux``).
    Neither adds a parameter or changes a name of the plain network, so older checkpoints load unchanged.
    """

    def __init__(self, config: ClosedLoopConfig) -> None:
        super().__init__()
        self.config = config
        frame_dim = self._build_inputs(config, config.env_state_input_indices)
        self.action_dim = config.action_feature.shape[0]
        out_dim = config.chunk_size * self.action_dim
        h = config.hidden_dim
        if config.backbone == "mlp":
            self.net = mlp(config.n_obs_steps * frame_dim, h, config.n_layers, out_dim, config.dropout)
        else:
            self._build_gru(frame_dim, h)
            self.head = mlp(h, h, config.n_layers - 1, out_dim, config.dropout)
        aux = config.aux_target_indices if config.aux_target is not None else None
        self.aux_head = nn.Linear(h, len(aux)) if aux else None

    def forward_aux(self, frames: dict[str, Tensor]) -> tuple[Tensor, Tensor | None]:
        """(normalized action chunk ``(B, chunk, A)``, the auxiliary estimate ``(B, n_aux)`` or None)."""
        x = self.frame_vectors(frames)
        if self.config.backbone == "mlp":
            net, feat = self.net, x.flatten(1)
        else:
            net, feat = self.head, self.gru_last(x)
        for layer in net[:-1]:  # the hidden layers; the last hidden features also feed the aux head
            feat = layer(feat)
        out = net[-1](feat).view(x.shape[0], self.config.chunk_size, self.action_dim)
        return out, None if self.aux_head is None else self.aux_head(feat)

    def forward(self, frames: dict[str, Tensor]) -> Tensor:
        return self.forward_aux(frames)[0]


def chunk_loss(pred: Tensor, batch: dict[str, Tensor], kind: str) -> Tensor:
    """Mean L1 (``kind="l1"``) or squared error between a predicted ``(B, chunk, A)`` and the batch's
    demonstrated (normalized) action chunk, over the steps lerobot did not pad past an episode's end."""
    target = batch[ACTION]
    if target.ndim == 2:
        target = target.unsqueeze(1)
    err = F.l1_loss(pred, target, reduction="none") if kind == "l1" else (pred - target) ** 2
    pad = batch.get(f"{ACTION}_is_pad")
    valid = torch.ones(err.shape[:2], dtype=torch.bool, device=err.device) if pad is None else ~pad
    mask = valid.unsqueeze(-1).to(err.dtype)
    return (err * mask).sum() / (mask.sum() * err.shape[-1]).clamp_min(1)


class HistoryActing:
    """How the closed-loop policies (``closed_loop``, ``moe``) act: a queue per input (``input_keys``) of
    the last ``n_obs_steps`` frames (the first frame after a reset fills it, as lerobot's datasets pad an
    episode's start), the network run through ``predict_action_chunk`` every ``n_action_steps`` steps, or
    every step with ``temporal_ensemble_coeff`` (ACT's ensembling). A mixin ahead of ``PreTrainedPolicy``
    whose network (``model_class``) is a :class:`HistoryNet`."""

    model_class: type[HistoryNet]

    def __init__(self, config: HistoryBackboneConfig, **kwargs) -> None:
        super().__init__(config)  # type: ignore[call-arg]  (PreTrainedPolicy's, next in the MRO)
        config.validate_features()
        self.config = config
        self.model = self.model_class(config)
        self.input_keys = [*self.model.vector_keys, *self.model.image_keys]
        self.reset()

    def noisy_inputs(self, frames: dict[str, Tensor]) -> dict[str, Tensor]:
        """``frames`` with ``obs_noise_std`` x Gaussian noise on the state and environment state, in
        training only (``frames`` itself is updated)."""
        if self.training and self.config.obs_noise_std > 0:
            for key in self.model.vector_keys:
                frames[key] = frames[key] + self.config.obs_noise_std * torch.randn_like(frames[key])
        return frames

    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset_history(self) -> None:
        self._obs_queues: dict[str, deque[Tensor]] = {
            k: deque(maxlen=self.config.n_obs_steps) for k in self.input_keys
        }
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        coeff = getattr(self.config, "temporal_ensemble_coeff", None)
        self._ensembler = None if coeff is None else ACTTemporalEnsembler(coeff, self.config.chunk_size)

    def _history(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """Each input as ``(B, n_obs_steps, ...)``; a single frame without a time axis is repeated."""
        n = self.config.n_obs_steps
        out = {}
        for key in self.input_keys:
            x = batch[key]
            frame_ndim = len(self.config.input_features[key].shape)
            if x.ndim == frame_ndim + 1:
                x = x.unsqueeze(1).expand(-1, n, *x.shape[1:])
            if x.ndim != frame_ndim + 2 or x.shape[1] != n:
                raise ValueError(f"{key}: expected (batch, {n}, ...) or (batch, ...), got {tuple(x.shape)}")
            out[key] = x
        return out

    def _push(self, batch: dict[str, Tensor]) -> None:
        for key in self.input_keys:
            frame = batch[key]
            queue = self._obs_queues[key]
            if queue and queue[-1].shape != frame.shape:
                raise ValueError(
                    f"{key}: shape {tuple(frame.shape)} differs from the history's {tuple(queue[-1].shape)}; "
                    "call reset() when the batch of environments changes"
                )
            while len(queue) < queue.maxlen - 1:
                queue.append(frame)
            queue.append(frame)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The next normalized action ``(B, A)`` for the current observation ``{key: (B, ...)}``."""
        self._push(batch)
        if self._ensembler is None and self._action_queue:
            return self._action_queue.popleft()
        history = {k: torch.stack(list(q), dim=1) for k, q in self._obs_queues.items()}
        chunk = self.predict_action_chunk(history)
        if self._ensembler is not None:
            return self._ensembler.update(chunk)
        self._action_queue.extend(chunk[:, : self.config.n_action_steps].transpose(0, 1))
        return self._action_queue.popleft()


class ClosedLoopPolicy(HistoryActing, PreTrainedPolicy):
    """Closed-loop imitation policy; see :class:`ClosedLoopConfig`.

    ``select_action`` keeps the last ``n_obs_steps`` observations per input in a queue (at the first step
    after ``reset()`` the observation fills the whole queue, as lerobot's datasets pad the history at an
    episode's start with its first frame) and runs the network every ``n_action_steps`` steps, or every
    step with temporal ensembling. Call ``reset()`` whenever the environments reset.
    """

    config_class = ClosedLoopConfig
    name = "closed_loop"
    model_class = ClosedLoopModel

    def reset(self) -> None:
        """Forget the observation history and any queued or ensembled actions."""
        self.reset_history()
        #: the auxiliary head's estimate (normalized, ``(B, n_aux)``) at the last network run, or None
        self.last_aux_estimate: Tensor | None = None

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Normalized actions ``(B, chunk_size, A)`` for a batch of histories (or of single frames); the
        auxiliary estimate of the same run is kept in ``last_aux_estimate``."""
        chunk, self.last_aux_estimate = self.model.forward_aux(self._history(batch))
        return chunk

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Masked L1 / MSE between the predicted and the demonstrated (normalized) action chunk, plus
        ``aux_loss_weight`` x the auxiliary estimator's MSE to the current frame's target values."""
        frames = self._history(batch)
        target_aux = None
        if self.model.aux_head is not None:
            # the current frame's privileged values, taken before any input noise
            idx = torch.as_tensor(self.config.aux_target_indices, device=frames[OBS_ENV_STATE].device)
            target_aux = frames[OBS_ENV_STATE][:, -1].index_select(-1, idx)
        pred, aux = self.model.forward_aux(self.noisy_inputs(frames))
        loss = chunk_loss(pred, batch, self.config.loss)
        info = {f"{self.config.loss}_loss": loss.item()}
        if aux is not None:
            aux_mse = F.mse_loss(aux, target_aux)
            info["aux_mse"] = aux_mse.item()
            loss = loss + self.config.aux_loss_weight * aux_mse
        return loss, info
