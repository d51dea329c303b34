"""bimanual.artifacts: the stage contract (files read and written, old formats, one-line errors), the task
spec and camera types, lerobot's checkpoint layout, damaged-dataset checks; no stage imports another."""

from __future__ import annotations

import ast
import json
import shutil
from pathlib import Path

import pytest

from bimanual.artifacts import (
    SCHEMA_VERSION,
    ArtifactError,
    CameraSetup,
    Checkpoint,
    EvalInfo,
    ForeignArtifactError,
    ImageSize,
    RecordMeta,
    TaskSpec,
    TrainMeta,
    verify_dataset,
)

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures"


# ----- task spec -----


def test_task_spec_resolves_the_default_embodiment_and_rejects_others():
    spec = TaskSpec.resolve("cube_transfer", options={"episode_steps": 20})
    assert spec == TaskSpec("cube_transfer", "aloha", {"episode_steps": 20})
    assert TaskSpec.resolve("walk").embodiment == "h1_2"
    with pytest.raises(ArtifactError, match="does not support embodiment 'h1_2' \\(supported: aloha\\)"):
        TaskSpec.resolve("cube_transfer", "h1_2")
    with pytest.raises(ArtifactError, match="unknown task 'nope' \\(known: .*cube_transfer"):
        TaskSpec.resolve("nope")
    with pytest.raises(ArtifactError, match="JSON-serializable"):
        TaskSpec.resolve("cube_transfer", options={"x": object()})


def test_task_options_in_their_three_spellings_agree():
    from_json = TaskSpec.parse_options('{"fold_type": "triangle", "episode_steps": 400}')
    from_flags = TaskSpec.options_from_flags("towel_fold", ["--fold-type", "triangle", "--episode_steps=400"])
    spec = TaskSpec.resolve("towel_fold", options=from_flags)
    assert from_json == from_flags == spec.options
    assert json.loads(spec.options_json) == from_json
    assert TaskSpec.from_dict(spec.to_dict()) == spec
    assert spec.label == "towel_fold[episode_steps=400,fold_type=triangle]"
    assert TaskSpec.parse_options("") == TaskSpec.parse_options(None) == {}
    with pytest.raises(ArtifactError, match="must be a JSON object"):
        TaskSpec.parse_options("[1, 2]")
    with pytest.raises(ArtifactError, match="not a towel_fold option .*fold_type"):
        TaskSpec.options_from_flags("towel_fold", ["--fold-tipe", "half"])
    with pytest.raises(ArtifactError, match="--fold-type needs a value"):
        TaskSpec.options_from_flags("towel_fold", ["--fold-type"])


# ----- cameras and image sizes -----


def test_image_size_reads_every_spelling():
    want = ImageSize(240, 320)
    assert ImageSize.parse("240x320") == ImageSize.parse((240, 320)) == ImageSize.parse([240, 320]) == want
    assert ImageSize.from_hwc((240, 320, 3)) == ImageSize.from_chw((3, 240, 320)) == want
    assert want.text == str(want) == "240x320" and want.hw == (240, 320)
    for bad in ("240", "axb", "0x10", (1, 2, 3), "100000x100000"):
        with pytest.raises(ValueError, match="image"):
            ImageSize.parse(bad)


def test_camera_setup_from_dataset_and_policy_features():
    dataset = {
        "observation.state": {"dtype": "float32", "shape": [14]},
        "observation.images.top": {"dtype": "video", "shape": [64, 96, 3]},
        "observation.images.left_wrist": {"dtype": "video", "shape": [64, 96, 3]},
    }
    cams = CameraSetup.from_dataset_features(dataset)
    assert cams == CameraSetup.parse("top,left_wrist", "64x96")
    policy = {"observation.state": {"shape": [14]}, "observation.images.top": {"shape": [3, 64, 96]}}
    assert CameraSetup.from_policy_features(policy) == CameraSetup.parse(["top"], (64, 96))
    want = {"obs_type": "pixels_agent_pos", "cameras": "top,left_wrist", "image_size": (64, 96)}
    assert cams.env_kwargs() == want
    assert cams.lerobot_env_kwargs()["image_width"] == 96
    assert CameraSetup.parse("none", "240x320").env_kwargs() == {"obs_type": "state"}
    dataset["observation.images.left_wrist"]["shape"] = [32, 32, 3]
    with pytest.raises(ValueError, match="different sizes"):
        CameraSetup.from_dataset_features(dataset)
    with pytest.raises(ValueError, match="camera listed twice"):
        CameraSetup.parse("top,top", "64x64")


# ----- the three files -----


def test_record_meta_reads_what_the_recorder_writes_and_keeps_every_key(recorded, tmp_path):
    meta = RecordMeta.read(recorded["root"])
    raw = json.loads((Path(recorded["root"]) / "meta" / "bimanual_record.json").read_text())
    assert meta.episode_seeds == raw["episode_seeds"] and meta.shards == raw["shards"]
    assert meta.task_spec == TaskSpec("cube_transfer", "aloha", {"episode_steps": 300})
    root = tmp_path / "ds"
    (root / "meta").mkdir(parents=True)
    meta.extra["future_key"] = 7
    meta.write(root)
    written = json.loads((root / "meta" / "bimanual_record.json").read_text())
    # today's keys, the same values, plus the schema version (and unknown keys kept)
    assert {k: written[k] for k in raw} == raw and written["schema_version"] == SCHEMA_VERSION
    assert written["future_key"] == 7 and RecordMeta.read(root) == meta
    # a dataset without the file: the empty meta read_record_meta returned (or an error when asked)
    empty = RecordMeta.read(tmp_path / "none")
    assert empty.to_dict() == {"schema_version": 1, "episode_seeds": [], "shards": [], "next_seed": 0}
    with pytest.raises(ArtifactError, match="does not exist"):
        RecordMeta.read(tmp_path / "none", missing_ok=False)


def test_old_train_meta_reads_with_the_task_default_embodiment(tmp_path):
    old = {
        "task": "towel_fold",
        "obs_mode": "state",
        "policy_type": "act",
        "dataset_repo_id": "local/towel",
        "dataset_root": "datasets/local/towel",
        "task_options": {"fold_type": "triangle"},
        "demos": 50,
        "frames": 20000,
        "train_time_s": 60.0,
        "steps": 100,
        "batch_size": 32,
    }
    (tmp_path / "bimanual_train.json").write_text(json.dumps(old))
    meta = TrainMeta.read(tmp_path)
    assert meta.task == TaskSpec("towel_fold", "aloha", {"fold_type": "triangle"})
    meta.write(tmp_path)
    new = json.loads((tmp_path / "bimanual_train.json").read_text())
    assert {k: new[k] for k in old} == old and new["embodiment"] == "aloha" and new["schema_version"] == 1


def test_eval_info_reads_old_results_and_round_trips(tmp_path):
    old = json.loads((FIXTURES / "eval_runs" / "act_cube" / "eval_info.json").read_text())
    info = EvalInfo.read(FIXTURES / "eval_runs" / "act_cube")
    assert info.task.name == old["task"] and info.task.embodiment == "aloha"
    out = info.to_dict()
    assert {k: out[k] for k in old} == old and out["schema_version"] == 1
    info.write(tmp_path)
    assert EvalInfo.read(tmp_path / "eval_info.json") == info


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "is not valid JSON"),
        ("[1, 2]", "must hold a JSON object"),
        ('{"schema_version": 99, "task": "x"}', "schema_version 99; this bimanual reads up to 1"),
        ('{"task": "x"}', "is not a bimanual-eval result \\(missing policy, overall, latency_ms\\)"),
    ],
)
def test_bad_files_are_one_line_errors_naming_the_file(tmp_path, content, message):
    path = tmp_path / "eval_info.json"
    path.write_text(content)
    with pytest.raises(ArtifactError, match=message) as err:
        EvalInfo.read(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ArtifactError, match="does not exist"):
        TrainMeta.read(tmp_path / "nothing")
    (tmp_path / "bimanual_train.json").write_text(json.dumps({"task": "cube_transfer", "obs_mode": 3}))
    with pytest.raises(ArtifactError, match="'obs_mode' must be a string"):
        TrainMeta.read(tmp_path)


def test_a_stock_lerobot_eval_result_is_told_apart(tmp_path):
    (tmp_path / "eval_info.json").write_text(json.dumps({"per_episode": [], "aggregated": {}}))
    with pytest.raises(ForeignArtifactError):
        EvalInfo.read(tmp_path)


# ----- checkpoint layout -----


def _fake_model(path: Path) -> None:
    path.mkdir(parents=True)
    (path / "config.json").write_text("{}")
    (path / "model.safetensors").write_bytes(b"")


def test_checkpoint_layout_finds_the_run_without_searching_parents(tmp_path):
    run = tmp_path / "run"
    for step in ("000002", "last"):
        _fake_model(run / "checkpoints" / step / "pretrained_model")
    (run / "bimanual_train.json").write_text(
        json.dumps(
            {
                "task": "cube_transfer",
                "obs_mode": "state",
                "policy_type": "act",
                "dataset_repo_id": "a/b",
                "dataset_root": "x",
                "demos": 1,
                "frames": 2,
            }
        )
    )
    for given in (run, run / "checkpoints" / "last", run / "checkpoints" / "000002" / "pretrained_model"):
        ckpt = Checkpoint.locate(given)
        assert ckpt.run_dir == run and ckpt.train_meta().task.name == "cube_transfer"
    assert Checkpoint.locate(run).model_dir == run / "checkpoints" / "last" / "pretrained_model"
    # a model dir outside lerobot's layout has no run, even with a train meta in a parent folder
    lone = tmp_path / "exported" / "model"
    _fake_model(lone)
    shutil.copy(run / "bimanual_train.json", tmp_path / "exported" / "bimanual_train.json")
    assert Checkpoint.locate(lone).run_dir is None and Checkpoint.locate(lone).train_meta() is None
    with pytest.raises(ArtifactError, match="no checkpoint"):
        Checkpoint.locate(tmp_path / "nothing")


# ----- damaged datasets -----


def test_verify_dataset_names_a_truncated_parquet_and_a_missing_video(recorded, tmp_path):
    info = verify_dataset(recorded["root"])
    assert info["total_episodes"] == 2
    trunc = tmp_path / "trunc"
    shutil.copytree(recorded["root"], trunc)
    data = next((trunc / "data").rglob("*.parquet"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    with pytest.raises(ArtifactError, match=f"damaged dataset .*{data.relative_to(trunc)} cannot be read"):
        verify_dataset(trunc)
    novideo = tmp_path / "novideo"
    shutil.copytree(recorded["root"], novideo)
    video = next((novideo / "videos").rglob("*.mp4"))
    video.unlink()
    with pytest.raises(ArtifactError, match=f"{video.relative_to(novideo)} is missing"):
        verify_dataset(novideo)
    with pytest.raises(ArtifactError, match="not a finalized LeRobotDataset"):
        verify_dataset(tmp_path)


# ----- stages -----

#: the modules that implement each stage (record, train, evaluate, report), by stage
STAGE_MODULES = {
    "record": ("bimanual.recorder", "bimanual.cli.record"),
    "train": ("bimanual.train", "bimanual.cli.train"),
    "evaluate": ("bimanual.evaluate", "bimanual.cli.eval"),
    "report": ("bimanual.report", "bimanual.cli.report"),
}


def _imports(path: Path) -> set[str]:
    """Every module a file imports, at any level (function-local imports included)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


@pytest.mark.parametrize("stage", sorted(STAGE_MODULES))
def test_no_stage_imports_another_stage(stage):
    others = {m for s, mods in STAGE_MODULES.items() if s != stage for m in mods}
    for module in STAGE_MODULES[stage]:
        path = ROOT / (module.replace(".", "/") + ".py")
        if not path.is_file():
            continue
        bad = sorted(m for m in _imports(path) if any(m == o or m.startswith(o + ".") for o in others))
        assert not bad, f"{module} imports {bad}"
