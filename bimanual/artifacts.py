"""The contract between the stages: what record, train and eval write, and what the next stage reads.

Three files carry a run from stage to stage, each described here once, with its schema version:

* ``<dataset>/meta/bimanual_record.json`` (``RecordMeta``): written by the recorder; the task, its
  embodiment and options, the seed of every episode and the merged shards.
* ``<run>/bimanual_train.json`` (``TrainMeta``): written by bimanual-train at the start of every run
  (resumed ones too) and updated at its end; the task spec, observation mode, policy type, dataset.
* ``<eval>/eval_info.json`` (``EvalInfo``): written by bimanual-eval; success, metrics, latency, episodes.

And the vocabulary they share: ``TaskSpec`` (task name, embodiment, options: the one form task options
travel in), ``ImageSize`` / ``CameraSetup`` (cameras and their resolution, whichever of the five
spellings a caller has), ``Checkpoint`` (lerobot's ``RUN/checkpoints/<step|last>/pretrained_model``
layout, so eval finds a run's metadata by that layout, not by searching parent folders) and
``verify_dataset`` (every file a LeRobotDataset's metadata points at is there and readable).

Files written before schema versions existed read as version 1; an embodiment missing from an older
file is the task's first supported one (the only one the pipeline could choose then). Keys this
version does not know are kept in ``extra`` and written back unchanged. Every reading error is an
``ArtifactError`` with a one-line message naming the file.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from bimanual.constants import (
    CHECKPOINTS_DIR,
    EVAL_INFO_FILE,
    LAST_CHECKPOINT,
    PRETRAINED_MODEL_DIR,
    RECORD_META_FILE,
    TRAIN_META_FILE,
    camera_of,
    image_key,
)
from bimanual.paths import write_text_atomic

#: version of the three files' layout written by this code; a reader accepts this one and older ones
SCHEMA_VERSION = 1

#: largest image side accepted (an offscreen buffer of 4096 x 4096 RGB frames is already ~50 MB a frame)
MAX_IMAGE_SIDE = 4096

__all__ = [
    "EVAL_INFO_FILE",
    "MAX_IMAGE_SIDE",
    "RECORD_META_FILE",
    "SCHEMA_VERSION",
    "TRAIN_META_FILE",
    "ArtifactError",
    "CameraSetup",
    "Checkpoint",
    "EvalInfo",
    "ForeignArtifactError",
    "ImageSize",
    "RecordMeta",
    "TaskSpec",
    "TrainMeta",
    "default_embodiment",
    "read_dataset_info",
    "verify_dataset",
]


class ArtifactError(ValueError):
    """A stage's file is missing, unreadable or not in the expected form (one-line message)."""


class ForeignArtifactError(ArtifactError):
    """A well-formed JSON file of the expected name that another tool wrote (e.g. stock lerobot-eval)."""


# ---------------------------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------------------------


def _read_json(path: Path, what: str) -> dict[str, Any]:
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ArtifactError(f"{path} does not exist (no {what})") from None
    except OSError as exc:
        raise ArtifactError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ArtifactError(f"{path} is not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise ArtifactError(f"{path} must hold a JSON object, not {type(data).__name__}")
    version = data.get("schema_version", 1)
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ArtifactError(f"{path}: schema_version must be a positive integer, got {version!r}")
    if version > SCHEMA_VERSION:
        raise ArtifactError(
            f"{path} has schema_version {version}; this bimanual reads up to {SCHEMA_VERSION} (upgrade it)"
        )
    return data


def _write_json_atomic(path: Path, payload: Mapping[str, Any]) -> None:
    """Write ``payload`` so that a reader sees the old file or the new one, never half of one."""
    write_text_atomic(path, json.dumps(payload, indent=1))


def _check(path: Path, key: str, value: Any, types: type | tuple[type, ...], what: str) -> Any:
    ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in _as_tuple(types))
    if not ok:
        raise ArtifactError(f"{path}: {key!r} must be {what}, got {value!r}")
    return value


def _as_tuple(types: type | tuple[type, ...]) -> tuple[type, ...]:
    return types if isinstance(types, tuple) else (types,)


def _json_copy(value: Any, what: str) -> Any:
    """A deep copy through JSON: what a file round trip would give (tuples become lists)."""
    try:
        return json.loads(json.dumps(value))
    except (TypeError, ValueError) as exc:
        raise ArtifactError(f"{what} must be JSON-serializable ({exc})") from None


class _JsonArtifact:
    """What the three stage files share (each a dataclass deriving from this): a file name under a
    directory (``path``), the file's keys derived from the dataclass's fields (``known_keys``), keys this
    version does not know kept in ``extra`` and written back, and an atomic ``write`` of ``to_dict()``."""

    extra: dict[str, Any]

    @staticmethod
    def path(directory: Path) -> Path:
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """The file's content: ``schema_version``, the ``task`` spec's flat keys, the other fields in
        their order, then the kept unknown keys (a subclass whose ``task`` is no TaskSpec overrides it)."""
        own = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)  # type: ignore[arg-type]  (every subclass is a dataclass)
            if f.name not in ("task", "extra", "schema_version")
        }
        return self._file_dict(self.task.to_dict(), own)  # type: ignore[attr-defined]

    @classmethod
    def known_keys(cls) -> tuple[str, ...]:
        """The keys this version reads: the dataclass's fields, a ``task`` as the spec's flat keys."""
        keys: list[str] = []
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            if f.name != "extra":
                keys += TaskSpec.KEYS if f.name == "task" else (f.name,)
        return tuple(dict.fromkeys(keys))

    @classmethod
    def _kept(cls, data: Mapping[str, Any]) -> dict[str, Any]:
        """The ``extra`` (keys this version does not know) and ``schema_version`` (1 for a file written
        before versions existed) of a file read as ``data``: keyword arguments of the constructor."""
        known = cls.known_keys()
        return {
            "extra": {k: v for k, v in data.items() if k not in known},
            "schema_version": int(data.get("schema_version", 1)),
        }

    def _file_dict(self, *parts: Mapping[str, Any]) -> dict[str, Any]:
        """A file's content: this version's ``schema_version``, then ``parts`` in order, then the kept
        unknown keys (never overriding a known one)."""
        out: dict[str, Any] = {"schema_version": SCHEMA_VERSION}
        for part in parts:
            out.update(part)
        out.update({k: v for k, v in self.extra.items() if k not in out})
        return out

    def write(self, directory: Path) -> Path:
        """Write the file (atomically) into its place under ``directory``; returns its path."""
        path = self.path(directory)
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_json_atomic(path, self.to_dict())
        return path


def default_embodiment(task: str) -> str | None:
    """The embodiment a task runs with when none is named: its first supported one (None: unknown task)."""
    from sim_tasks import TASKS

    if task not in TASKS:
        return None
    supported = TASKS.get(task).supported_embodiments
    return supported[0] if supported else None


# ---------------------------------------------------------------------------------------------
# the task spec
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TaskSpec:
    """Which task, performed by which embodiment, with which config overrides.

    The one form task options travel in between stages. On disk it is three flat keys, ``task``,
    ``embodiment`` and ``task_options`` (``to_dict``); on the command line a JSON object
    (``parse_options``) or task-config fields as flags (``options_from_flags``).
    """

    name: str
    embodiment: str
    options: dict[str, Any] = field(default_factory=dict)

    #: the flat keys a spec is stored under in the three files
    KEYS: ClassVar[tuple[str, ...]] = ("task", "embodiment", "task_options")

    @classmethod
    def resolve(
        cls, name: str, embodiment: str | None = None, options: Mapping[str, Any] | None = None
    ) -> TaskSpec:
        """A spec checked against the registries: the task exists, the embodiment is one it supports
        (default: its first), the options are JSON-serializable. ArtifactError otherwise."""
        from sim_tasks import TASKS

        if name not in TASKS:
            raise ArtifactError(f"unknown task {name!r} (known: {', '.join(TASKS.names())})")
        supported = tuple(TASKS.get(name).supported_embodiments)
        emb = embodiment or (supported[0] if supported else None)
        if emb is None:
            raise ArtifactError(f"task {name!r} declares no supported embodiment")
        if emb not in supported:
            raise ArtifactError(
                f"task {name!r} does not support embodiment {emb!r} (supported: {', '.join(supported)})"
            )
        opts = _json_copy(dict(options or {}), f"task options of {name!r}")
        return cls(name=name, embodiment=emb, options=opts)

    @staticmethod
    def parse_options(text: str | None, flag: str = "--task_options") -> dict[str, Any]:
        """A JSON object of task config overrides (``""`` or None: none); ArtifactError otherwise."""
        if text is None or not str(text).strip():
            return {}
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            raise ArtifactError(f"{flag} must be a JSON object, got {text!r}") from None
        if not isinstance(value, dict):
            raise ArtifactError(f"{flag} must be a JSON object, got {text!r}")
        return value

    @staticmethod
    def options_from_flags(task: str, tokens: Sequence[str], prog: str | None = None) -> dict[str, Any]:
        """Task config fields as flags: ``--fold-type half``, ``--fold_type=half``, ``--n-particles 100``.

        Values are JSON where they parse (numbers, lists, booleans), else the plain string. ArtifactError
        for a flag that is not a field of the task's config (the message lists the fields; ``prog``
        names the command whose own flags were tried first).
        """
        from sim_tasks import TASKS

        if task not in TASKS:
            raise ArtifactError(f"unknown task {task!r} (known: {', '.join(TASKS.names())})")
        fields = {f.name for f in dataclasses.fields(TASKS.get(task).config_cls)}
        options: dict[str, Any] = {}
        i = 0
        while i < len(tokens):
            tok = tokens[i]
            if not tok.startswith("--") or len(tok) == 2:
                raise ArtifactError(f"unrecognized argument {tok!r}")
            name, sep, value = tok[2:].partition("=")
            key = name.replace("-", "_")
            if key not in fields:
                what = f"a {prog} flag nor a {task} option" if prog else f"a {task} option"
                raise ArtifactError(
                    f"unrecognized argument {tok!r}: not {what} ({task} options: {', '.join(sorted(fields))})"
                )
            if not sep:
                if i + 1 >= len(tokens) or tokens[i + 1].startswith("--"):
                    raise ArtifactError(f"--{name} needs a value")
                value = tokens[i + 1]
                i += 1
            try:
                options[key] = json.loads(value)
            except json.JSONDecodeError:
                options[key] = value
            i += 1
        return options

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], path: Path | str = "<spec>") -> TaskSpec:
        """From the flat keys ``task``, ``embodiment`` (absent: the task's default), ``task_options``."""
        path = Path(path)
        name = _check(path, "task", data.get("task"), str, "a task name")
        options = data.get("task_options")
        options = {} if options is None else _check(path, "task_options", options, dict, "a JSON object")
        emb = data.get("embodiment")
        if emb is None:
            emb = default_embodiment(name)
            if emb is None:
                raise ArtifactError(f"{path}: names no embodiment and task {name!r} is not installed")
        _check(path, "embodiment", emb, str, "an embodiment name")
        return cls(name=name, embodiment=emb, options=dict(options))

    def to_dict(self) -> dict[str, Any]:
        """The flat keys of the spec as the three files store them."""
        return {"task": self.name, "embodiment": self.embodiment, "task_options": dict(self.options)}

    @property
    def options_json(self) -> str:
        """The options as a JSON object with sorted keys (lerobot env config, command lines)."""
        return json.dumps(self.options, sort_keys=True)

    def with_options(self, **overrides: Any) -> TaskSpec:
        """The same spec with some options replaced."""
        return dataclasses.replace(self, options={**self.options, **overrides})

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``sim_tasks.env.BimanualEnv`` (and of ``gym.make`` on its id)."""
        return {"task": self.name, "embodiment": self.embodiment, "task_options": dict(self.options)}

    def non_default_options(self) -> dict[str, Any]:
        """The options that differ from the task config's defaults (all of them for an unknown task)."""
        from sim_tasks import TASKS

        if self.name not in TASKS:
            return dict(self.options)
        defaults = _json_copy(dataclasses.asdict(TASKS.get(self.name).config_cls()), "task config")
        return {k: v for k, v in self.options.items() if defaults.get(k, object()) != v}

    @property
    def label(self) -> str:
        """``towel_fold[fold_type=triangle]``: the name with its non-default options."""
        opts = self.non_default_options()
        if not opts:
            return self.name
        return self.name + "[" + ",".join(f"{k}={v}" for k, v in sorted(opts.items())) + "]"


# ---------------------------------------------------------------------------------------------
# cameras and image sizes
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImageSize:
    """A camera resolution. Reads every spelling in use: ``"240x320"``, ``(240, 320)``, an HWC feature
    shape (``from_hwc``), a CHW policy feature shape (``from_chw``); ``height`` / ``width`` for the
    lerobot env config's ``image_height`` / ``image_width``."""

    height: int
    width: int

    def __post_init__(self) -> None:
        for name in ("height", "width"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_IMAGE_SIDE:
                raise ValueError(
                    f"image {name} must be an integer in [1, {MAX_IMAGE_SIDE}], got {v!r} "
                    f"(image size HxW, e.g. 240x320)"
                )

    @classmethod
    def parse(cls, value: str | Sequence[int] | ImageSize) -> ImageSize:
        """``"240x320"`` / ``(240, 320)`` / ``[240, 320]`` -> ImageSize; ValueError otherwise."""
        if isinstance(value, ImageSize):
            return value
        if isinstance(value, str):
            parts = value.lower().split("x")
            if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
                raise ValueError(f"image size must look like HxW with two positive integers, got {value!r}")
            return cls(int(parts[0]), int(parts[1]))
        items = list(value)
        if len(items) != 2 or not all(isinstance(v, int) or float(v).is_integer() for v in items):
            raise ValueError(f"image size must be two integers (H, W), got {value!r}")
        return cls(int(items[0]), int(items[1]))

    @classmethod
    def from_hwc(cls, shape: Sequence[int]) -> ImageSize:
        """From a dataset feature shape (height, width, channels)."""
        return cls(int(shape[0]), int(shape[1]))

    @classmethod
    def from_chw(cls, shape: Sequence[int]) -> ImageSize:
        """From a policy input feature shape (channels, height, width)."""
        return cls(int(shape[1]), int(shape[2]))

    @property
    def hw(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def text(self) -> str:
        return f"{self.height}x{self.width}"

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class CameraSetup:
    """The cameras a dataset holds or a policy reads, all at one resolution (none: a state-only setup)."""

    cameras: tuple[str, ...] = ()
    size: ImageSize | None = None

    def __post_init__(self) -> None:
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"camera listed twice: {','.join(self.cameras)}")
        if self.cameras and self.size is None:
            raise ValueError("cameras need an image size")

    @classmethod
    def parse(
        cls, cameras: str | Sequence[str] | None, image_size: str | Sequence[int] | ImageSize
    ) -> CameraSetup:
        """``("top,left_wrist" | ["top"] | "none" | None, "240x320" | (240, 320))`` -> CameraSetup."""
        if cameras is None:
            names: list[str] = []
        elif isinstance(cameras, str):
            names = [] if cameras.strip().lower() in ("", "none") else cameras.split(",")
        else:
            names = list(cameras)
        names = [c.strip() for c in names if c.strip()]
        return cls(tuple(names), ImageSize.parse(image_size) if names else None)

    @classmethod
    def _from(cls, keys_shapes: list[tuple[str, Sequence[int]]], to_size, where: str) -> CameraSetup:
        cams, sizes = [], set()
        for key, shape in keys_shapes:
            cam = camera_of(key)
            if cam is not None:
                cams.append(cam)
                sizes.add(to_size(shape))
        if len(sizes) > 1:
            raise ValueError(f"{where}: cameras at different sizes ({', '.join(sorted(map(str, sizes)))})")
        return cls(tuple(cams), sizes.pop() if sizes else None)

    @classmethod
    def from_dataset_features(cls, features: Mapping[str, Mapping[str, Any]]) -> CameraSetup:
        """From a dataset's ``meta/info.json`` features (image/video keys, HWC shapes)."""
        items = [(k, f["shape"]) for k, f in features.items() if f.get("dtype") in ("video", "image")]
        return cls._from(items, ImageSize.from_hwc, "dataset")

    @classmethod
    def from_policy_features(cls, features: Mapping[str, Any]) -> CameraSetup:
        """From a policy config's ``input_features`` (``PolicyFeature``s with CHW shapes, or dicts)."""
        items = []
        for k, f in features.items():
            shape = f["shape"] if isinstance(f, Mapping) else f.shape
            items.append((k, shape))
        return cls._from(items, ImageSize.from_chw, "policy")

    @property
    def obs_type(self) -> str:
        """The sim_tasks env observation type that produces this setup."""
        return "pixels_agent_pos" if self.cameras else "state"

    @property
    def feature_keys(self) -> list[str]:
        return [image_key(c) for c in self.cameras]

    def env_kwargs(self) -> dict[str, Any]:
        """``obs_type``, ``cameras`` and ``image_size`` for ``BimanualEnv`` / ``gym.make``."""
        if not self.cameras:
            return {"obs_type": "state"}
        return {"obs_type": self.obs_type, "cameras": ",".join(self.cameras), "image_size": self.size.hw}

    def lerobot_env_kwargs(self) -> dict[str, Any]:
        """The same for the lerobot env config (``--env.type=bimanual``, ``image_height`` / ``_width``)."""
        if not self.cameras:
            return {"obs_type": "state"}
        return {
            "obs_type": self.obs_type,
            "cameras": ",".join(self.cameras),
            "image_height": self.size.height,
            "image_width": self.size.width,
        }


# ---------------------------------------------------------------------------------------------
# the record meta (a dataset's meta/bimanual_record.json)
# ---------------------------------------------------------------------------------------------


@dataclass
class RecordMeta(_JsonArtifact):
    """The recorder's bookkeeping of a dataset: its task spec, each episode's seed, merged shards.

    ``task`` / ``task_options`` / ``embodiment`` are None where a file does not say (an older file, or
    the empty meta of a dataset bimanual-record did not write).

    ``episode_action_noise`` and ``episode_dagger_round`` run alongside ``episode_seeds``: each episode's
    ``--action-noise`` sigma and DAgger round (0: an expert demo). A file written before they existed
    reads as 0.0 and 0 for every episode (the only values there were).
    """

    episode_seeds: list[int] = field(default_factory=list)
    shards: list[str] = field(default_factory=list)
    next_seed: int = 0
    task: str | None = None
    task_options: dict[str, Any] | None = None
    embodiment: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION
    episode_action_noise: list[float] = field(default_factory=list)
    episode_dagger_round: list[int] = field(default_factory=list)

    @property
    def dagger_round(self) -> int:
        """The last DAgger round whose episodes the dataset holds (0: expert demos only)."""
        return max(self.episode_dagger_round, default=0)

    @staticmethod
    def path(root: Path) -> Path:
        """Where a dataset keeps it: ``root/meta/bimanual_record.json``."""
        return Path(root) / "meta" / RECORD_META_FILE

    @classmethod
    def read(cls, root: Path, missing_ok: bool = True) -> RecordMeta:
        """The meta of the dataset at ``root``; an empty one if it has none (unless not ``missing_ok``)."""
        path = cls.path(root)
        if not path.is_file():
            if missing_ok:
                return cls()
            raise ArtifactError(f"{path} does not exist (not a dataset recorded by bimanual-record)")
        return cls.from_dict(_read_json(path, "recording metadata"), path)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], path: Path | str = "<record meta>") -> RecordMeta:
        path = Path(path)
        seeds = _check(path, "episode_seeds", data.get("episode_seeds", []), list, "a list of seeds")
        for s in seeds:
            _check(path, "episode_seeds", s, int, "a list of integer seeds")
        shards = _check(path, "shards", data.get("shards", []), list, "a list of shard names")
        for s in shards:
            _check(path, "shards", s, str, "a list of shard names")
        next_seed = _check(path, "next_seed", data.get("next_seed", 0), int, "an integer")
        task = data.get("task")
        if task is not None:
            _check(path, "task", task, str, "a task name")
        options = data.get("task_options")
        if options is not None:
            _check(path, "task_options", options, dict, "a JSON object")
        emb = data.get("embodiment")
        if emb is not None:
            _check(path, "embodiment", emb, str, "an embodiment name")
        per_episode = {}
        per_episode_keys = (("episode_action_noise", (int, float), 0.0), ("episode_dagger_round", int, 0))
        for key, types, default in per_episode_keys:
            values = _check(path, key, data.get(key, [default] * len(seeds)), list, "a list, one per episode")
            if len(values) != len(seeds):
                raise ArtifactError(f"{path}: {key} has {len(values)} entries for {len(seeds)} episodes")
            for v in values:
                _check(path, key, v, types, "a list of numbers, one per episode")
            per_episode[key] = [type(default)(v) for v in values]
        return cls(
            episode_seeds=list(seeds),
            shards=list(shards),
            next_seed=next_seed,
            task=task,
            task_options=None if options is None else dict(options),
            embodiment=emb,
            **cls._kept(data),
            **per_episode,
        )

    def to_dict(self) -> dict[str, Any]:
        """The file's content: today's keys (``task`` ... ``next_seed``; the task keys only where known)."""
        out: dict[str, Any] = {}
        if self.task is not None:
            out["task"] = self.task
        if self.embodiment is not None:
            out["embodiment"] = self.embodiment
        if self.task_options is not None:
            out["task_options"] = dict(self.task_options)
        out.update(episode_seeds=list(self.episode_seeds), shards=list(self.shards), next_seed=self.next_seed)
        if self.episode_seeds:  # the empty meta of a dataset not yet recorded stays as it was
            out.update(
                episode_action_noise=list(self.episode_action_noise),
                episode_dagger_round=list(self.episode_dagger_round),
            )
        return self._file_dict(out)

    @property
    def task_spec(self) -> TaskSpec | None:
        """The task spec the dataset was recorded with (None when the meta names no task)."""
        if self.task is None:
            return None
        emb = self.embodiment or default_embodiment(self.task)
        if emb is None:
            raise ArtifactError(f"dataset names task {self.task!r}, which is not installed")
        return TaskSpec(self.task, emb, dict(self.task_options or {}))


# ---------------------------------------------------------------------------------------------
# the train meta (RUN/bimanual_train.json) and the checkpoint layout
# ---------------------------------------------------------------------------------------------


@dataclass
class TrainMeta(_JsonArtifact):
    """What bimanual-train knows about a run beyond lerobot's own ``train_config.json``."""

    task: TaskSpec
    obs_mode: str
    policy_type: str
    dataset_repo_id: str
    dataset_root: str
    demos: int
    frames: int
    steps: int | None = None
    batch_size: int | None = None
    train_time_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    @staticmethod
    def path(run_dir: Path) -> Path:
        return Path(run_dir) / TRAIN_META_FILE

    @classmethod
    def read(cls, run_dir: Path) -> TrainMeta:
        """The meta of the run at ``run_dir``; ArtifactError if it is missing or malformed."""
        path = cls.path(run_dir)
        return cls.from_dict(_read_json(path, "bimanual-train metadata"), path)

    @classmethod
    def find(cls, run_dir: Path | None) -> TrainMeta | None:
        """Like ``read``, but None where the run has no meta (trained by stock lerobot-train)."""
        if run_dir is None or not cls.path(run_dir).is_file():
            return None
        return cls.read(run_dir)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], path: Path | str = "<train meta>") -> TrainMeta:
        path = Path(path)
        spec = TaskSpec.from_dict(data, path)
        for key in ("obs_mode", "policy_type", "dataset_repo_id", "dataset_root"):
            _check(path, key, data.get(key), str, "a string")
        for key in ("demos", "frames"):
            _check(path, key, data.get(key), int, "an integer")
        for key in ("steps", "batch_size"):
            if data.get(key) is not None:
                _check(path, key, data[key], int, "an integer")
        train_time = _check(path, "train_time_s", data.get("train_time_s", 0.0), (int, float), "a number")
        return cls(
            task=spec,
            obs_mode=data["obs_mode"],
            policy_type=data["policy_type"],
            dataset_repo_id=data["dataset_repo_id"],
            dataset_root=data["dataset_root"],
            demos=data["demos"],
            frames=data["frames"],
            steps=data.get("steps"),
            batch_size=data.get("batch_size"),
            train_time_s=float(train_time),
            **cls._kept(data),
        )


@dataclass(frozen=True)
class Checkpoint:
    """A lerobot policy checkpoint: its ``pretrained_model`` dir and, in lerobot's run layout
    (``RUN/checkpoints/<NNNNNN|last>/pretrained_model``), the run dir that holds ``bimanual_train.json``."""

    model_dir: Path
    run_dir: Path | None

    @staticmethod
    def _is_model(path: Path) -> bool:
        return (path / "config.json").is_file() and (path / "model.safetensors").is_file()

    @classmethod
    def locate(cls, path: Path) -> Checkpoint:
        """From a run dir (its last checkpoint), a checkpoint dir, or a ``pretrained_model`` dir."""
        path = Path(path)
        for cand in (
            path,
            path / PRETRAINED_MODEL_DIR,
            path / CHECKPOINTS_DIR / LAST_CHECKPOINT / PRETRAINED_MODEL_DIR,
        ):
            if cls._is_model(cand):
                model = cand
                break
        else:
            raise ArtifactError(f"no checkpoint (config.json + model.safetensors) at {path}")
        run = None
        if model.name == PRETRAINED_MODEL_DIR and model.parent.parent.name == CHECKPOINTS_DIR:
            run = model.parent.parent.parent
        return cls(model_dir=model, run_dir=run)

    @classmethod
    def open(cls, path: Path, error: type[Exception] = ArtifactError) -> tuple[Checkpoint, TrainMeta | None]:
        """``locate(path)`` and its run's ``train_meta()``; a missing or unreadable file raises ``error``
        (the calling stage's one-line error) with the artifact's message."""
        try:
            ckpt = cls.locate(Path(path))
            return ckpt, ckpt.train_meta()
        except ArtifactError as exc:
            raise error(str(exc)) from None

    @staticmethod
    def last_train_config(run_dir: Path) -> Path:
        """The ``train_config.json`` lerobot resumes a run from."""
        return Path(run_dir) / CHECKPOINTS_DIR / LAST_CHECKPOINT / PRETRAINED_MODEL_DIR / "train_config.json"

    @staticmethod
    def last_step(run_dir: Path) -> int | None:
        """The step of a run's last checkpoint (None if it has none or it does not say)."""
        path = Path(run_dir) / CHECKPOINTS_DIR / LAST_CHECKPOINT / "training_state" / "training_step.json"
        try:
            step = json.loads(path.read_text()).get("step")
        except (OSError, json.JSONDecodeError, AttributeError):
            return None
        return step if isinstance(step, int) else None

    def train_meta(self) -> TrainMeta | None:
        """The run's ``bimanual_train.json`` (None outside a run dir or for a run bimanual did not train)."""
        return TrainMeta.find(self.run_dir)


# ---------------------------------------------------------------------------------------------
# the eval result (eval_info.json)
# ---------------------------------------------------------------------------------------------


@dataclass
class EvalInfo(_JsonArtifact):
    """One evaluation's result (a policy's or the scripted expert's).

    ``latency_ms`` holds ``per_step`` p50/p95/n, ``batch_size`` and ``device``, and ``per_chunk`` only
    where a network predicts action chunks (a policy; an expert has none).
    """

    task: TaskSpec
    policy: dict[str, Any]
    overall: dict[str, Any]
    latency_ms: dict[str, Any]
    seeds: list[int] = field(default_factory=list)
    train: dict[str, Any] = field(default_factory=dict)
    videos: list[str] = field(default_factory=list)
    episodes: list[dict[str, Any]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    REQUIRED: ClassVar[tuple[str, ...]] = ("task", "policy", "overall", "latency_ms")

    @staticmethod
    def path(out_dir: Path) -> Path:
        return Path(out_dir) / EVAL_INFO_FILE

    @classmethod
    def read(cls, path: Path) -> EvalInfo:
        """From an ``eval_info.json`` file or the dir holding one. ForeignArtifactError for a JSON file
        bimanual-eval did not write (no ``task`` / ``policy`` / ``overall`` / ``latency_ms``)."""
        path = Path(path)
        if path.is_dir():
            path = cls.path(path)
        return cls.from_dict(_read_json(path, "eval result"), path)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], path: Path | str = "<eval info>") -> EvalInfo:
        path = Path(path)
        missing = [k for k in cls.REQUIRED if k not in data]
        if missing:
            raise ForeignArtifactError(f"{path} is not a bimanual-eval result (missing {', '.join(missing)})")
        name = _check(path, "task", data["task"], str, "a task name")
        options = data.get("task_options") or {}
        _check(path, "task_options", options, dict, "a JSON object")
        # an older result names no embodiment; a result of a task this install lacks keeps "?"
        emb = data.get("embodiment") or default_embodiment(name) or "?"
        for key in ("policy", "overall", "latency_ms"):
            _check(path, key, data[key], dict, "a JSON object")
        return cls(
            task=TaskSpec(name, emb, dict(options)),
            policy=dict(data["policy"]),
            overall=dict(data["overall"]),
            latency_ms=dict(data["latency_ms"]),
            seeds=list(data.get("seeds") or []),
            train=dict(data.get("train") or {}),
            videos=list(data.get("videos") or []),
            episodes=list(data.get("episodes") or []),
            **cls._kept(data),
        )

    def to_dict(self) -> dict[str, Any]:
        """The file's content (as every artifact's), deep-copied through JSON: what a reader gets."""
        return _json_copy(super().to_dict(), "eval result")


# ---------------------------------------------------------------------------------------------
# dataset files
# ---------------------------------------------------------------------------------------------


def read_dataset_info(root: Path) -> dict[str, Any]:
    """A LeRobotDataset's ``meta/info.json``; ArtifactError unless the dataset is a finalized one."""
    path = Path(root) / "meta" / "info.json"
    if not path.is_file():
        raise ArtifactError(f"{root} is not a finalized LeRobotDataset (no meta/info.json)")
    info = _read_json(path, "dataset info")
    for key in ("features", "total_episodes", "total_frames"):
        if key not in info:
            raise ArtifactError(f"{path} is damaged (no {key!r})")
    return info


def verify_dataset(root: Path) -> dict[str, Any]:
    """Check that every file a LeRobotDataset's metadata points at is there and readable; returns its info.

    Reads the parquet footers of the episode index and of every data file (a truncated file has none),
    checks that the data files hold the frames ``info.json`` counts, and opens every video file the
    episodes point at. ArtifactError naming the first damaged or missing file. Cost: a few ms a file.
    """
    import pyarrow.parquet as pq

    root = Path(root)
    info = read_dataset_info(root)

    def damaged(path: Path, reason: str) -> ArtifactError:
        return ArtifactError(f"damaged dataset {root}: {path.relative_to(root)} {reason}")

    def read_parquet(path: Path, columns: list[str] | None = None):
        if not path.is_file():
            raise damaged(path, "is missing")
        try:
            return pq.read_table(path, columns=columns)
        except Exception as exc:  # noqa: BLE001 - pyarrow raises several types for a damaged file
            raise damaged(path, f"cannot be read ({str(exc).splitlines()[0][:120]})") from None

    episode_files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not episode_files:
        raise ArtifactError(f"damaged dataset {root}: no episode index under meta/episodes/")
    video_keys = [k for k, f in info["features"].items() if f.get("dtype") == "video"]
    wanted = ["data/chunk_index", "data/file_index"]
    for key in video_keys:
        wanted += [f"videos/{key}/chunk_index", f"videos/{key}/file_index"]
    data_files: set[tuple[int, int]] = set()
    video_files: set[tuple[str, int, int]] = set()
    n_episodes = 0
    for path in episode_files:
        table = read_parquet(path)
        missing = [c for c in wanted if c not in table.column_names]
        if missing:
            raise damaged(path, f"lacks the columns {', '.join(missing)}")
        cols = table.select(wanted).to_pydict()
        n_episodes += table.num_rows
        data_files |= set(zip(cols["data/chunk_index"], cols["data/file_index"], strict=True))
        for key in video_keys:
            pairs = zip(cols[f"videos/{key}/chunk_index"], cols[f"videos/{key}/file_index"], strict=True)
            video_files |= {(key, c, f) for c, f in pairs}
    if n_episodes != info["total_episodes"]:
        raise ArtifactError(
            f"damaged dataset {root}: meta/episodes lists {n_episodes} episodes, meta/info.json says "
            f"{info['total_episodes']}"
        )
    frames = 0
    for chunk, file in sorted(data_files):
        path = root / info["data_path"].format(chunk_index=chunk, file_index=file)
        if not path.is_file():
            raise damaged(path, "is missing")
        try:
            frames += pq.read_metadata(path).num_rows
        except Exception as exc:  # noqa: BLE001
            raise damaged(path, f"cannot be read ({str(exc).splitlines()[0][:120]})") from None
    if frames != info["total_frames"]:
        raise ArtifactError(
            f"damaged dataset {root}: its data files hold {frames} frames, meta/info.json says "
            f"{info['total_frames']}"
        )
    if video_files:
        import av

        for key, chunk, file in sorted(video_files):
            path = root / info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file)
            if not path.is_file():
                raise damaged(path, "is missing")
            try:
                with av.open(str(path)) as container:
                    if not container.streams.video:
                        raise damaged(path, "holds no video stream")
            except ArtifactError:
                raise
            except Exception as exc:  # noqa: BLE001 - PyAV raises per-FFmpeg-error types
                raise damaged(path, f"cannot be read ({str(exc).splitlines()[0][:120]})") from None
    return info
