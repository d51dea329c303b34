"""bimanual-report: rollout-video links, the training-loss curve, where untagged failures stopped, the
latency legend, results that are not ours, and plots without NumPy deprecation warnings."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from bimanual.replay import Mp4Writer
from bimanual.report import (
    ReportError,
    find_runs,
    latency_figure,
    read_train_log,
    stopped_at,
    write_report,
)

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "eval_runs"


def fixture(name: str) -> dict:
    return json.loads((FIXTURES / name / "eval_info.json").read_text())


def write_mp4(path: Path, n: int = 5) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = Mp4Writer(path, 10, 32, 32)
    for i in range(n):
        writer.write(np.full((32, 32, 3), 40 * i, dtype=np.uint8))
    writer.close()


@pytest.fixture
def layout(tmp_path) -> Path:
    """outputs/: a bimanual-train run with its eval (videos, loss log), a plain eval dir without a loss
    log, and a stock lerobot-eval result."""
    out = tmp_path / "outputs"
    run = out / "train" / "act_cube"
    ckpt = run / "checkpoints" / "last" / "pretrained_model"
    ckpt.mkdir(parents=True)
    info = fixture("act_cube")
    info["policy"]["path"] = str(ckpt)
    info["videos"] = ["videos/episode_0000_seed_1000000.mp4", "videos/episode_0010_seed_1000010.mp4"]
    eps = info["episodes"]
    for e in eps:
        e.update(success=True, failure_tags=[], metrics={"max_stage": 4.0, "stage": 4.0})
    for i in (0, 1):
        eps[i].update(success=False, failure_tags=["grasp_slip"], metrics={"max_stage": 1.0, "stage": 0.0})
    for i in (2, 3, 4):  # untagged: reached the lift, then lost the cube
        eps[i].update(success=False, metrics={"max_stage": 2.0, "stage": 0.0})
    eps[5].update(success=False, metrics={"max_stage": 0.0, "stage": 0.0})
    (run / "eval").mkdir()
    (run / "eval" / "eval_info.json").write_text(json.dumps(info))
    write_mp4(run / "eval" / info["videos"][0])  # the second one is missing
    lines = [json.dumps({"step": s, "loss": 2.0 / (1 + s / 100), "lr": 1e-4}) for s in range(100, 1100, 100)]
    lines += [json.dumps({"step": 500, "loss": 0.25})]  # a resumed run logs step 500 again: it wins
    lines += ['{"step": 1100, "lo']  # cut by a kill
    (run / "train_log.jsonl").write_text("\n".join(lines) + "\n")
    (out / "eval" / "dp_cube").mkdir(parents=True)
    (out / "eval" / "dp_cube" / "eval_info.json").write_text(json.dumps(fixture("dp_cube")))
    (out / "stock").mkdir()
    stock = {"per_task": [], "per_group": {}, "overall": {"pc_success": 40.0, "n_episodes": 5}}
    (out / "stock" / "eval_info.json").write_text(json.dumps(stock))
    return out


def test_stage_pseudo_tags():
    assert stopped_at("cube_transfer", {"max_stage": 2.0, "stage": 0.0}) == "stopped at stage 2 (lift)"
    assert stopped_at("cube_transfer", {"max_stage": 0.0}) == "stopped at stage 0 (none reached)"
    assert stopped_at("screw_cap", {"stage": 3.0}) == "stopped at stage 3 (align_cap_to_bottle)"
    assert stopped_at("towel_fold", {"phase": 7.0, "fold_step": 1.0}) == "stopped at phase 7"
    assert stopped_at("walk", {"fallen": 0.0}) == "no tag, stage unknown"
    assert stopped_at("not_installed", {"stage": 2}) == "stopped at stage 2"


def test_report_links_videos_plots_loss_and_places_untagged_failures(layout, tmp_path):
    notes: list[str] = []
    runs = find_runs([layout], notes=notes)
    assert [r.name for r in runs] == ["act_cube", "dp_cube"]
    assert len(notes) == 1 and "stock lerobot-eval result" in notes[0] and "stock" in notes[0]
    out = tmp_path / "report"
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # NumPy's, from matplotlib's errorbar input
        files = write_report(runs, out)
    md, page = files["md"].read_text(), files["html"].read_text()

    # failures with no tag say where they stopped, as pseudo-tag rows and in the table's tag column
    assert "| cube_transfer | act | act_cube | grasp_slip | 2 | 10.0% |" in md
    assert "| cube_transfer | act | act_cube | stopped at stage 2 (lift) | 3 | 15.0% |" in md
    assert "| cube_transfer | act | act_cube | stopped at stage 0 (none reached) | 1 | 5.0% |" in md
    assert "grasp_slip 10.0%, stopped at stage 2 (lift) 15.0%, stopped at stage 0 (none reached) 5.0%" in md

    # rollout videos: relative links that resolve from the report's directory; a missing one says so
    section = md.split("## Rollout videos", 1)[1].split("##", 1)[0]
    links = [part.split(")", 1)[0] for part in section.split("](")[1:]]
    assert len(links) == 2 and (out / links[0]).resolve().is_file()
    assert "episode_0010_seed_1000010.mp4](" in section and section.count("(missing)") == 1
    assert f"<video controls preload='metadata' width='320' src='{links[0]}'>" in page

    # the training loss: read from the run's train_log.jsonl, plotted; the run without a log is named
    assert read_train_log(layout / "train" / "act_cube" / "train_log.jsonl")[3:5] == [(400, 0.4), (500, 0.25)]
    assert "![training loss](loss.png)" in md and files["loss"].is_file()
    assert "No training loss log (train_log.jsonl in the training run's directory) for: dp_cube." in md
    assert page.count("data:image/png;base64,") == 3
    from PIL import Image

    rgb = np.asarray(Image.open(files["loss"]).convert("RGB")).astype(int)
    line_pixels = (np.abs(rgb - [31, 119, 180]).sum(axis=2) < 60).sum()  # matplotlib's first line colour
    assert line_pixels > 300


def test_cli_skips_what_is_not_ours_with_a_note(layout, tmp_path):
    cmd = [sys.executable, "-m", "bimanual.cli.report"]
    res = subprocess.run(
        [*cmd, str(layout), "--output_dir", str(tmp_path / "r")], capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert "2 run(s)" in res.stdout
    notes = [line for line in res.stderr.splitlines() if "note:" in line]
    assert len(notes) == 1 and "stock lerobot-eval result" in notes[0]
    res = subprocess.run(
        [*cmd, str(layout / "stock"), "--output_dir", str(tmp_path / "s")], capture_output=True, text=True
    )
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "no bimanual-eval result to report" in res.stderr and "stock lerobot-eval" in res.stderr
    assert not (tmp_path / "s").exists()


def test_latency_legend_covers_no_marker(tmp_path):
    runs = find_runs([FIXTURES])
    expert = copy.deepcopy(runs[0])
    expert.name, expert.info["policy"]["type"] = "expert", "expert"
    expert.info["latency_ms"].pop("per_chunk")  # the scripted expert has no chunk timing
    # the longest p95 far to the right, where a legend inside the axes would sit
    runs[1].info["latency_ms"]["per_chunk"] = {"p50": 28.0, "p95": 40.0, "n": 10}
    fig = latency_figure([*runs, expert])
    fig.canvas.draw()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent()
    axes_box = ax.get_window_extent()
    assert legend.y0 >= axes_box.y1 - 1  # above the axes, outside them
    p95 = [r.info["latency_ms"]["per_chunk"]["p95"] for r in runs]
    for i, x in enumerate(p95):
        px, py = ax.transData.transform((x, i))
        assert axes_box.contains(px, py) and not legend.contains(px, py)
    assert ax.get_yticklabels()[2].get_text().endswith("(no chunk timing)")
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_nothing_usable_is_one_error(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "eval_info.json").write_text("{not json")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "eval_info.json").write_text("[1, 2]")
    with pytest.raises(ReportError, match=r"not valid JSON .* \(and 1 more like it\)"):
        find_runs([tmp_path])
