"""bimanual-train / bimanual-eval / bimanual-report: presets, short real trainings, eval output, report."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
import yaml

from bimanual.artifacts import Checkpoint
from bimanual.evaluate import EvalConfig, EvalError, evaluate, load_policy, wilson_interval
from bimanual.report import ReportError, find_runs, write_report
from bimanual.train import TrainError, build_config

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures"
TRAIN_PRESETS = sorted((ROOT / "configs" / "train").glob("*.yaml"))
#: presets meant for a task variant: the tiny dataset is recorded with these options
PRESET_TASK_OPTIONS = {"parkour_student": {"privileged_scan": True}}
#: policies that refuse a pixel observation mode
STATE_ONLY_POLICIES = ("hierarchical",)


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [(8, 10, 0.4902, 0.9433), (0, 10, 0.0, 0.2775), (10, 10, 0.7225, 1.0), (50, 100, 0.4038, 0.5962)],
)
def test_wilson_interval_known_values(k, n, lo, hi):
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=1e-4) and b == pytest.approx(hi, abs=1e-4)
    with pytest.raises(ValueError):
        wilson_interval(3, 2)
    assert wilson_interval(0, 200)[0] == 0.0 and wilson_interval(200, 200)[1] == 1.0


@pytest.mark.parametrize("preset", TRAIN_PRESETS, ids=lambda p: p.stem)
@pytest.mark.parametrize("obs_mode", ["state", "pixels"])
def test_every_train_preset_builds_its_policy(preset, obs_mode, tiny_dataset, tmp_path, cli):
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.factory import get_policy_class

    data = yaml.safe_load(preset.read_text())
    task, ptype = data["task"], data["policy"]["type"]
    options = PRESET_TASK_OPTIONS.get(preset.stem, {})
    args = [
        f"--config={preset}",
        f"--obs_mode={obs_mode}",
        *cli.dataset_args(tiny_dataset(task, **options)),
        f"--output_dir={tmp_path / 'out'}",
    ]
    if obs_mode == "pixels" and ptype in STATE_ONLY_POLICIES:
        with pytest.raises(TrainError, match="state-only"):
            build_config(args)
        return
    cfg, meta = build_config(args)
    assert meta.task.name == task and meta.demos == 1
    assert meta.task.options == {"episode_steps": 20, **options}
    # the embodiment is the dataset's (its record meta names none: the task's first)
    from sim_tasks import TASKS

    assert meta.task.embodiment == TASKS.get(task).supported_embodiments[0]
    assert cfg["policy"]["push_to_hub"] is False and cfg["dataset"]["video_backend"] == "pyav"
    pol = dict(cfg["policy"])
    ptype = pol.pop("type")
    feats = {
        k: PolicyFeature(type=FeatureType[v["type"]], shape=tuple(v["shape"]))
        for k, v in pol.pop("input_features").items()
    }
    outs = {
        k: PolicyFeature(type=FeatureType[v["type"]], shape=tuple(v["shape"]))
        for k, v in pol.pop("output_features").items()
    }
    if obs_mode == "state":
        assert set(feats) == {"observation.state", "observation.environment_state"}
    else:
        assert "observation.images." + tiny_dataset(task)["camera"] in feats
        assert "observation.environment_state" not in feats
    pcfg = PreTrainedConfig.get_choice_class(ptype)(**pol, input_features=feats, output_features=outs)
    if pcfg.__class__.__name__ == "ClosedLoopConfig" and pcfg.uses_env_state_names:
        # as lerobot's make_policy does: privileged values resolved against the dataset's names
        info = json.loads((tiny_dataset(task, **options)["root"] / "meta" / "info.json").read_text())
        if obs_mode == "pixels":
            with pytest.raises(ValueError, match="environment_state"):
                pcfg.set_dataset_feature_metadata(info["features"])
                get_policy_class(ptype)(pcfg)
            return
        pcfg.set_dataset_feature_metadata(info["features"])
    policy = get_policy_class(ptype)(pcfg)
    assert sum(p.numel() for p in policy.parameters()) > 0


@pytest.fixture(scope="module")
def trained(recorded, tmp_path_factory, tiny_policy_args, cli) -> dict[tuple[str, str], Path]:
    """Two-step trainings of each policy in each observation mode, through the real CLI."""
    out: dict[tuple[str, str], Path] = {}
    base = tmp_path_factory.mktemp("train")
    for ptype in ("act", "diffusion"):
        for mode in ("state", "pixels"):
            run = base / f"{ptype}_{mode}"
            preset = ROOT / "configs" / "train" / f"cube_transfer_{ptype}.yaml"
            res = cli.train_two_steps(preset, recorded, run, f"--obs_mode={mode}", *tiny_policy_args[ptype])
            assert res.returncode == 0, res.stderr[-2500:]
            out[(ptype, mode)] = run
    return out


@pytest.mark.parametrize("ptype", ["act", "diffusion"])
@pytest.mark.parametrize("mode", ["state", "pixels"])
def test_two_step_train_save_and_reload(trained, ptype, mode):
    run = trained[(ptype, mode)]
    ckpt = Checkpoint.locate(run).model_dir
    meta = json.loads((run / "bimanual_train.json").read_text())
    assert meta["schema_version"] == 1 and meta["embodiment"] == "aloha"
    assert meta["policy_type"] == ptype and meta["obs_mode"] == mode and meta["train_time_s"] > 0
    policy, pre, post, cfg = load_policy(ckpt, "cpu", None)
    assert cfg.type == ptype
    assert ("observation.images.top" in cfg.input_features) == (mode == "pixels")
    batch = {"observation.state": torch.zeros(1, 14), "task": ["x"]}
    if mode == "state":
        n_env = cfg.input_features["observation.environment_state"].shape[0]
        batch["observation.environment_state"] = torch.zeros(1, n_env)
        # lerobot's own mappings leave the environment state unnormalized; ours do not
        assert cfg.normalization_mapping["ENV"].value != "IDENTITY"
    else:
        batch["observation.images.top"] = torch.zeros(1, 3, 64, 64)
        batch["observation.images.left_wrist"] = torch.zeros(1, 3, 64, 64)
    with torch.inference_mode():
        action = post(policy.select_action(pre(batch)))
    assert action.shape == (1, 14) and torch.isfinite(action).all()


def test_resume_continues_a_run(trained, tmp_path, cli):
    run = tmp_path / "resumed"
    shutil.copytree(trained[("act", "state")], run, symlinks=True)
    cfg_path = run / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg["output_dir"] = str(run)
    cfg_path.write_text(json.dumps(cfg))
    res = cli.run("bimanual-train", "--resume", f"--output_dir={run}", "--steps=4", timeout=900)
    assert res.returncode == 0, res.stderr[-2500:]
    assert (run / "checkpoints" / "000004" / "pretrained_model" / "model.safetensors").is_file()


@pytest.mark.parametrize("mode", ["state", "pixels"])
def test_eval_two_episodes_writes_eval_info(trained, mode, tmp_path):
    out = tmp_path / "eval"
    res = evaluate(
        EvalConfig(
            policy_path=trained[("act", mode)],
            output_dir=out,
            n_episodes=2,
            batch_size=2,
            videos=1,
            episode_length=20,
        ),
        progress=False,
    )
    info = json.loads((out / "eval_info.json").read_text())
    assert info == json.loads(json.dumps(res))
    o = info["overall"]
    assert o["n_episodes"] == 2 and 0.0 <= o["success_rate"] <= 1.0
    lo, hi = o["success_ci95"]
    assert 0.0 <= lo <= o["success_rate"] <= hi <= 1.0
    assert {"max_stage", "cube_height_m"} <= set(o["metrics"])
    for kind in ("per_step", "per_chunk"):
        assert (
            info["latency_ms"][kind]["p50"] > 0
            and info["latency_ms"][kind]["p95"] >= info["latency_ms"][kind]["p50"]
        )
    seeds = [e["seed"] for e in info["episodes"]]
    assert seeds == [1_000_000, 1_000_001] and all(e["steps"] == 20 for e in info["episodes"])
    assert info["train"]["demos"] == 2 and info["policy"]["obs_mode"] == mode
    # the eval env is the variant the demos were recorded with
    assert info["task_options"] == {"episode_steps": 300}
    video = out / info["videos"][0]
    assert video.is_file() and video.stat().st_size > 1000


def test_eval_temporal_ensembling_and_cli(trained, tmp_path, cli):
    out = tmp_path / "te"
    res = cli.run(
        "bimanual-eval",
        f"--policy.path={trained[('act', 'state')]}",
        "--n_episodes=2",
        "--batch_size=1",
        f"--output_dir={out}",
        "--temporal_ensemble_coeff=0.01",
        "--episode_length=10",
        "--videos=0",
        '--task_options={"cube_half_size_m": 0.025}',
    )
    assert res.returncode == 0, res.stderr[-2000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert info["policy"]["temporal_ensemble_coeff"] == 0.01
    # --task_options changes the recorded variant's fields and keeps the others
    assert info["task_options"] == {"episode_steps": 300, "cube_half_size_m": 0.025}
    # with ensembling the network runs at every step
    assert info["latency_ms"]["per_chunk"]["n"] == info["latency_ms"]["per_step"]["n"] == 20
    assert "success" in res.stdout and "95% CI" in res.stdout


def test_task_options_change_the_recorded_ones_and_null_restores_a_default():
    from bimanual.evaluate import merge_options

    recorded = {"terrain": "stairs", "segments": 1, "privileged_scan": True}
    assert merge_options(recorded, {"segments": None, "difficulty": 0.3}) == {
        "terrain": "stairs", "privileged_scan": True, "difficulty": 0.3
    }
    assert merge_options(recorded, None) == recorded and merge_options({}, {"a": None}) == {}


def test_bad_input_errors(recorded, tmp_path, cli):
    res = cli.run(
        "bimanual-eval", f"--policy.path={tmp_path / 'nope'}", f"--output_dir={tmp_path / 'e'}", timeout=300
    )
    assert res.returncode != 0 and "no checkpoint" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    res = cli.run(
        "bimanual-train",
        f"--config={ROOT}/configs/train/cube_transfer_act.yaml",
        "--policy.type=transformer9000",
        *cli.dataset_args(recorded),
        f"--output_dir={tmp_path / 't'}",
        timeout=900,
    )
    assert res.returncode != 0 and "unknown policy type 'transformer9000'" in res.stderr
    # a dataset whose features do not match the task
    fake = tmp_path / "fake"
    (fake / "meta").mkdir(parents=True)
    info = json.loads((Path(recorded["root"]) / "meta" / "info.json").read_text())
    info["features"]["observation.state"]["shape"] = [10]
    (fake / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(TrainError, match="does not match task 'cube_transfer'"):
        build_config(
            [
                f"--config={ROOT}/configs/train/cube_transfer_act.yaml",
                "--dataset.repo_id=a/b",
                f"--dataset.root={fake}",
                f"--output_dir={tmp_path / 'o'}",
            ]
        )
    with pytest.raises(TrainError, match="not a finalized LeRobotDataset"):
        build_config(
            [
                f"--config={ROOT}/configs/train/cube_transfer_act.yaml",
                "--dataset.repo_id=a/b",
                f"--dataset.root={tmp_path}",
                f"--output_dir={tmp_path / 'o2'}",
            ]
        )
    with pytest.raises(TrainError, match="already exists"):
        build_config(
            [
                f"--config={ROOT}/configs/train/cube_transfer_act.yaml",
                *cli.dataset_args(recorded),
                f"--output_dir={FIXTURES}",
            ]
        )
    with pytest.raises(TrainError, match="not writable"):
        build_config(
            [
                f"--config={ROOT}/configs/train/cube_transfer_act.yaml",
                *cli.dataset_args(recorded),
                "--output_dir=/proc/bimanual-test/run",
            ]
        )
    with pytest.raises(EvalError, match="not writable"):
        EvalConfig(policy_path=tmp_path, output_dir=Path("/proc/bimanual-test/eval")).validate()
    with pytest.raises(EvalError, match="seed_start"):
        EvalConfig(policy_path=tmp_path, output_dir=tmp_path / "x", seed_start=5).validate()


def test_report_renders_from_fixture_results(tmp_path, cli):
    runs = find_runs([FIXTURES / "eval_runs"])
    assert [r.policy for r in runs] == ["act", "diffusion"]
    files = write_report(runs, tmp_path / "report")
    md = files["md"].read_text()
    assert "| cube_transfer | act | act_cube | 90.0% | 69.9% - 97.2% | 20 |" in md
    assert "| cube_transfer | diffusion | dp_cube | 75.0% |" in md
    assert (
        "grasp_slip 15.0%, contact_collision 10.0%" in md or "contact_collision 10.0%, grasp_slip 15.0%" in md
    )
    assert "25.0" in md  # train minutes of the ACT fixture
    # task metrics get one table per task
    section = md.split("### cube_transfer", 1)[1]
    assert "| policy | run | " in section and "max_stage" in section and "| act | act_cube |" in section
    html = files["html"].read_text()
    assert html.count("data:image/png;base64,") == 2 and "<table>" in html
    for png in (files["success"], files["latency"]):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    res = cli.run("bimanual-report", FIXTURES / "eval_runs", "--output_dir", tmp_path / "cli", timeout=300)
    assert res.returncode == 0 and (tmp_path / "cli" / "report.html").is_file()


def test_report_with_a_zero_success_run(tmp_path):
    info = json.loads((FIXTURES / "eval_runs" / "dp_cube" / "eval_info.json").read_text())
    info["overall"].update(success_rate=0.0, success_ci95=[5.5e-17, 0.019], n_success=0)
    (tmp_path / "zero").mkdir()
    (tmp_path / "zero" / "eval_info.json").write_text(json.dumps(info))
    files = write_report(find_runs([tmp_path / "zero"]), tmp_path / "rep")
    assert "| 0.0% |" in files["md"].read_text() and files["success"].stat().st_size > 5000


def test_report_bad_input(tmp_path):
    with pytest.raises(ReportError, match="no eval_info.json"):
        find_runs([tmp_path])
    (tmp_path / "eval_info.json").write_text("{not json")
    with pytest.raises(ReportError, match="not valid JSON"):
        find_runs([tmp_path])
    (tmp_path / "eval_info.json").write_text(json.dumps({"task": "x"}))
    with pytest.raises(ReportError, match="missing policy"):
        find_runs([tmp_path])


def test_eval_with_async_envs_matches_sync(trained, tmp_path):
    kw = dict(policy_path=trained[("act", "state")], n_episodes=2, batch_size=2, videos=0, episode_length=15)
    sync = evaluate(EvalConfig(output_dir=tmp_path / "s", **kw), progress=False)
    asyn = evaluate(EvalConfig(output_dir=tmp_path / "a", async_envs=True, **kw), progress=False)
    strip = lambda res: [(e["seed"], e["success"], e["metrics"]) for e in res["episodes"]]  # noqa: E731
    assert strip(sync) == strip(asyn)  # same seeds, same policy, same outcome in worker processes


def test_expert_baseline_eval_and_report(tmp_path, cli):
    from bimanual.evaluate import evaluate_expert

    # --episode_length may lengthen an episode past the task's default (300 steps) too
    kw = dict(task="cube_transfer", n_episodes=2, batch_size=1, videos=1, episode_length=310)
    res = evaluate_expert(EvalConfig(policy_path=None, output_dir=tmp_path / "expert", **kw), progress=False)
    assert res["policy"]["type"] == "expert" and res["overall"]["n_episodes"] == 2
    assert res["overall"]["success_rate"] == 1.0  # the recording expert solves the eval seeds
    assert [e["seed"] for e in res["episodes"]] == [1_000_000, 1_000_001]
    assert [e["steps"] for e in res["episodes"]] == [310, 310]
    assert res["latency_ms"]["per_step"]["n"] == 620 and (tmp_path / "expert" / res["videos"][0]).is_file()
    # an expert predicts no action chunks: no chunk latency in its result, "-" in the report
    assert "per_chunk" not in res["latency_ms"] and res["embodiment"] == "aloha"
    md = write_report(find_runs([tmp_path / "expert"]), tmp_path / "rep")["md"].read_text()
    assert "| cube_transfer | expert | expert | 100.0% |" in md
    row = next(line for line in md.splitlines() if "| expert | expert |" in line)
    assert row.split(" | ")[7] == "-"
    with pytest.raises(EvalError, match="needs --task"):
        evaluate_expert(EvalConfig(policy_path=None, output_dir=tmp_path / "x", n_episodes=1), progress=False)
    res = cli.run("bimanual-eval", "--expert", f"--output_dir={tmp_path / 'y'}", timeout=120)
    assert res.returncode == 2 and "--expert needs --task" in res.stderr
