"""bimanual-report: compare evaluated policies across tasks in report.md, report.html and PNG plots."""

from __future__ import annotations

import base64
import dataclasses
import html
import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bimanual.artifacts import EVAL_INFO_FILE, ArtifactError, EvalInfo
from bimanual.errors import StageError


class ReportError(StageError):
    """No usable eval results, or a result file that is not what bimanual-eval writes."""


REQUIRED = EvalInfo.REQUIRED


@dataclass
class Run:
    """One evaluation result."""

    name: str
    path: Path
    info: dict[str, Any]

    @property
    def task(self) -> str:
        """The task name, with its non-default options (``towel_fold[fold_type=triangle]``)."""
        opts = _non_default_options(self.info["task"], self.info.get("task_options") or {})
        if not opts:
            return self.info["task"]
        return self.info["task"] + "[" + ",".join(f"{k}={v}" for k, v in sorted(opts.items())) + "]"

    @property
    def policy(self) -> str:
        p = self.info["policy"]
        label = p["type"]
        if p.get("temporal_ensemble_coeff") is not None:
            label += "+te"
        if p.get("obs_mode") == "pixels":
            label += " (pixels)"
        return label


def _non_default_options(task: str, options: dict[str, Any]) -> dict[str, Any]:
    """``options`` without those equal to the task config's defaults (all of them for an unknown task)."""
    try:
        from sim_tasks import TASKS

        defaults = json.loads(json.dumps(dataclasses.asdict(TASKS.get(task).config_cls())))
    except Exception:  # noqa: BLE001 - a result from a task this install does not have
        return dict(options)
    return {k: v for k, v in options.items() if defaults.get(k, object()) != v}


def find_runs(paths: list[Path], notes: list[str] | None = None) -> list[Run]:
    """Every bimanual-eval result (``eval_info.json``) under the given paths, sorted by task and policy.

    Files that are not ours (a stock ``lerobot-eval`` result, a damaged file) are skipped, with a one-line
    note each appended to ``notes``; ReportError when nothing usable is left.
    """
    files: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_file():
            files.append(p)
        elif p.is_dir():
            files += sorted(p.rglob(EVAL_INFO_FILE))
        else:
            raise ReportError(f"{p} does not exist")
    if not files:
        raise ReportError(f"no {EVAL_INFO_FILE} found under {', '.join(map(str, paths))}")
    runs, skipped = [], []
    for f in files:
        info, reason = load_result(f)
        if info is None:
            skipped.append(f"{f} {reason}")
            continue
        # "eval" alone says little (bimanual-train runs keep theirs in <run>/eval): name it by the run.
        name = f.parent.name if f.parent.name != "eval" else f.parent.parent.name
        runs.append(Run(name=name, path=f, info=info))
    if not runs:
        more = f" (and {len(skipped) - 1} more like it)" if len(skipped) > 1 else ""
        raise ReportError(f"no bimanual-eval result to report: {skipped[0]}{more}")
    if notes is not None:
        notes += [f"skipped {line}" for line in skipped]
    runs.sort(key=lambda r: (r.task, r.policy, r.name))
    return runs


def load_result(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """(the eval result, None) for a bimanual-eval ``eval_info.json``, else (None, why it is not one)."""
    try:
        info = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        return None, f"is not valid JSON ({exc.msg})"
    except OSError as exc:
        return None, f"cannot be read ({exc.strerror or exc})"
    if not isinstance(info, dict):
        return None, "is not a bimanual-eval result (not a JSON object)"
    if "per_task" in info and "pc_success" in (info.get("overall") or {}):
        return None, "is a stock lerobot-eval result, not a bimanual-eval one"
    missing = [k for k in REQUIRED if k not in info]
    if missing:
        return None, f"is not a bimanual-eval result (missing {', '.join(missing)})"
    try:  # the typed contract: validates the fields and fills what older files lack (the embodiment)
        return EvalInfo.from_dict(info, path).to_dict(), None
    except ArtifactError as exc:
        return None, f"is not a usable bimanual-eval result ({exc})"


def _fmt_pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def table_rows(runs: list[Run]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the task x policy table (task metrics are in ``metric_tables``)."""
    header = [
        "task",
        "policy",
        "run",
        "success",
        "95% CI",
        "episodes",
        "failure tags",
        "chunk ms p50/p95",
        "step ms p50",
        "train min",
        "demos",
    ]
    rows = []
    for r in runs:
        o, lat, tr = r.info["overall"], r.info["latency_ms"], r.info.get("train", {})
        lo, hi = o["success_ci95"]
        tags = failure_tags_cell(r)
        chunk = lat.get("per_chunk")  # none for a scripted expert: it predicts no chunks
        rows.append(
            [
                r.task,
                r.policy,
                r.name,
                _fmt_pct(o["success_rate"]),
                f"{_fmt_pct(lo)} - {_fmt_pct(hi)}",
                str(o["n_episodes"]),
                tags,
                f"{chunk['p50']:.1f} / {chunk['p95']:.1f}" if chunk else "-",
                f"{lat.get('per_step', {}).get('p50', float('nan')):.2f}",
                f"{tr['train_time_s'] / 60:.1f}" if "train_time_s" in tr else "-",
                str(tr.get("demos", "-")),
            ]
        )
    return header, rows


def metric_tables(runs: list[Run]) -> list[tuple[str, list[str], list[list[str]]]]:
    """Per task: (task, header, rows) of each run's mean task metrics (tasks measure different things)."""
    out = []
    for task in sorted({r.task for r in runs}):
        mine = [r for r in runs if r.task == task]
        names = sorted({m for r in mine for m in r.info["overall"].get("metrics", {})})
        if not names:
            continue
        rows = [
            [r.policy, r.name, *[f"{r.info['overall']['metrics'].get(m, float('nan')):.3g}" for m in names]]
            for r in mine
        ]
        out.append((task, ["policy", "run", *names], rows))
    return out


def plot_success(runs: list[Run], path: Path) -> None:
    """Grouped bars: success per task, one bar per policy, with 95% Wilson intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({r.task for r in runs})
    labels = sorted({f"{r.policy} [{r.name}]" for r in runs})
    width = 0.8 / max(1, len(labels))
    fig, ax = plt.subplots(figsize=(max(5, 1.8 * len(tasks) + 2), 3.6))
    for j, label in enumerate(labels):
        xs, ys, err = [], [], [[], []]
        for i, task in enumerate(tasks):
            for r in runs:
                if r.task == task and f"{r.policy} [{r.name}]" == label:
                    o = r.info["overall"]
                    lo, hi = o["success_ci95"]
                    xs.append(i + (j - (len(labels) - 1) / 2) * width)
                    ys.append(100 * o["success_rate"])
                    err[0].append(max(0.0, 100 * (o["success_rate"] - lo)))
                    err[1].append(max(0.0, 100 * (hi - o["success_rate"])))
        # Plain lists, not a (2, n) array: matplotlib 3.11 tests the array's first row with math.isfinite,
        # which NumPy >= 1.25 deprecates for one-element arrays (a DeprecationWarning per plot).
        ax.bar(xs, ys, width, yerr=err, capsize=3, label=label)
    ax.set_xticks(range(len(tasks)), tasks)
    ax.set_ylabel("success (%) with 95% CI")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def latency_figure(runs: list[Run]):
    """The latency plot as a matplotlib figure (``plot_latency`` saves it).

    The legend sits above the axes, outside them, so that it never covers a bar or a p95 marker; runs
    with no chunk timing (the scripted expert) get no bar and say so in their label.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chunks = [r.info["latency_ms"].get("per_chunk") or {} for r in runs]
    names = [
        f"{r.task} / {r.policy} [{r.name}]" + ("" if "p50" in c else " (no chunk timing)")
        for r, c in zip(runs, chunks, strict=True)
    ]
    p50 = [float(c.get("p50", float("nan"))) for c in chunks]
    p95 = [float(c.get("p95", float("nan"))) for c in chunks]
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(runs) + 1.6))
    ax.barh(range(len(runs)), p50, color="#4c72b0", label="p50")
    ax.scatter(p95, range(len(runs)), color="#c44e52", marker="|", s=200, label="p95", zorder=3)
    ax.set_yticks(range(len(runs)), names, fontsize=7)
    ax.set_ylim(-0.6, len(runs) - 0.4)
    finite = [v for v in p95 + p50 if v == v]
    ax.set_xlim(0, 1.08 * max(finite) if finite and max(finite) > 0 else 1.0)
    ax.set_xlabel("inference latency per chunk (ms)")
    ax.legend(fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=2, frameon=False)
    fig.tight_layout()
    return fig


def plot_latency(runs: list[Run], path: Path) -> None:
    """Horizontal bars: per-chunk inference latency p50 with a p95 marker, per run."""
    import matplotlib.pyplot as plt

    fig = latency_figure(runs)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ----- failures, rollout videos and training loss -----

#: episode metrics that say how far an episode got, in order of preference, and the word for them
STAGE_METRICS = (("max_stage", "stage"), ("stage", "stage"), ("phase", "phase"))
#: the loss log a bimanual-train run keeps in its output directory (one JSON object per line)
TRAIN_LOG_FILE = "train_log.jsonl"


def _stage_names(task: str) -> tuple[str, ...] | None:
    """Names of a task's stages in order (a ``stages`` class attribute or its module's ``STAGES``)."""
    import sys

    try:
        from sim_tasks import TASKS

        cls = TASKS.get(task)
    except Exception:  # noqa: BLE001 - a result from a task this install does not have
        return None
    names = getattr(cls, "stages", None) or getattr(sys.modules.get(cls.__module__), "STAGES", None)
    return tuple(names) if names else None


def stopped_at(task: str, metrics: dict[str, Any]) -> str:
    """Where a failed episode stopped, from its final metrics: ``stopped at stage 2 (lift)``."""
    for key, word in STAGE_METRICS:
        if isinstance(metrics.get(key), (int, float)):
            n = int(metrics[key])
            names = _stage_names(task) if word == "stage" else None
            if names and 1 <= n <= len(names):
                return f"stopped at {word} {n} ({names[n - 1]})"
            if names and n == 0:
                return f"stopped at {word} 0 (none reached)"
            return f"stopped at {word} {n}"
    return "no tag, stage unknown"


def failure_breakdown(run: Run) -> list[tuple[str, int, bool]]:
    """(failure, failed episodes, is a pseudo-tag) per failure tag, then per stage where the untagged
    failures stopped (pseudo-tags such as ``stopped at stage 2 (lift)``); from the episode rows."""
    tags: Counter[str] = Counter()
    pseudo: Counter[str] = Counter()
    for e in run.info.get("episodes") or []:
        if e.get("success"):
            continue
        if e.get("failure_tags"):
            tags.update(e["failure_tags"])
        else:
            pseudo[stopped_at(run.info["task"], e.get("metrics") or {})] += 1
    rows = [(t, n, False) for t, n in sorted(tags.items(), key=lambda kv: (-kv[1], kv[0]))]
    return rows + [(t, n, True) for t, n in sorted(pseudo.items(), key=lambda kv: (-kv[1], kv[0]))]


def failure_tags_cell(run: Run) -> str:
    """The table's failure-tag shares, then where the untagged failures stopped."""
    o = run.info["overall"]
    parts = [f"{t} {_fmt_pct(s)}" for t, s in o.get("failure_tags", {}).items()]
    n = max(1, int(o.get("n_episodes", 0)))
    parts += [f"{t} {_fmt_pct(c / n)}" for t, c, is_pseudo in failure_breakdown(run) if is_pseudo]
    return ", ".join(parts) or "-"


def failure_rows(runs: list[Run]) -> list[list[str]]:
    """Rows of the failures table: run, failure (tag or where it stopped), episodes, share."""
    rows = []
    for r in runs:
        n = max(1, int(r.info["overall"].get("n_episodes", 0)))
        for tag, count, _ in failure_breakdown(r):
            rows.append([r.task, r.policy, r.name, tag, str(count), _fmt_pct(count / n)])
    return rows


def video_links(run: Run, out_dir: Path) -> list[tuple[str, str, bool]]:
    """(file name, path relative to ``out_dir``, exists) of each rollout video the run's eval wrote."""
    import os

    out = []
    for rel in run.info.get("videos") or []:
        path = run.path.parent / rel
        out.append((Path(rel).name, os.path.relpath(path.resolve(), Path(out_dir).resolve()), path.is_file()))
    return out


def find_train_log(run: Run) -> Path | None:
    """The training run's ``train_log.jsonl``: beside its checkpoint (up to the run directory), or in
    the parent of the eval directory (bimanual-train runs keep their eval in ``<run>/eval``)."""
    cands = []
    ckpt = (run.info.get("policy") or {}).get("path")
    if ckpt:
        p = Path(ckpt)
        cands += [p, p.parent, p.parent.parent, p.parent.parent.parent]
    cands += [run.path.parent, run.path.parent.parent]
    for c in cands:
        if (c / TRAIN_LOG_FILE).is_file():
            return c / TRAIN_LOG_FILE
    return None


def read_train_log(path: Path) -> list[tuple[int, float]]:
    """(step, loss) pairs of a train log, by step; a later line for a step (a resumed run) wins and
    lines that do not parse (a line cut by a kill) are skipped."""
    by_step: dict[int, float] = {}
    for line in Path(path).read_text().splitlines():
        try:
            row = json.loads(line)
            step, loss = int(row["step"]), float(row["loss"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue
        if loss == loss:  # not NaN
            by_step[step] = loss
    return sorted(by_step.items())


def plot_loss(curves: dict[str, list[tuple[int, float]]], path: Path) -> None:
    """Training loss against step, one line per training run (log scale when the loss stays positive)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for label, points in curves.items():
        steps, losses = zip(*points, strict=True)
        ax.plot(steps, losses, marker="." if len(points) < 30 else None, label=label)
    if all(v > 0 for pts in curves.values() for _, v in pts):
        ax.set_yscale("log")
    ax.set_xlabel("training step")
    ax.set_ylabel("training loss")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def loss_curves(runs: list[Run]) -> tuple[dict[str, list[tuple[int, float]]], list[str]]:
    """({label: (step, loss) points} for each distinct training log, [names of runs without one])."""
    curves: dict[str, list[tuple[int, float]]] = {}
    seen: set[Path] = set()
    missing = []
    for r in runs:
        log = find_train_log(r)
        points = read_train_log(log) if log is not None else []
        if not points:
            if r.policy != "expert":  # a scripted expert is not trained
                missing.append(r.name)
            continue
        if log.resolve() not in seen:
            seen.add(log.resolve())
            curves[f"{r.task} / {r.policy} [{r.name}]"] = points
    return curves, missing


def extra_sections(runs: list[Run], out_dir: Path) -> tuple[list[str], list[str], dict[str, Path]]:
    """(markdown lines, HTML fragments, written files) of the failures, rollout-video and training-loss
    sections."""
    md: list[str] = []
    frag: list[str] = []
    files: dict[str, Path] = {}
    fail_rows = failure_rows(runs)
    if fail_rows:
        head = ["task", "policy", "run", "failure", "episodes", "share"]
        md += ["", "## Failures", "", FAILURE_NOTE, ""]
        md += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        md += ["| " + " | ".join(row) + " |" for row in fail_rows]
        frag.append(f"<h2>Failures</h2><p>{html.escape(FAILURE_NOTE)}</p>{_html_table(head, fail_rows)}")
    links = [(r, video_links(r, out_dir)) for r in runs]
    if any(v for _, v in links):
        md += ["", "## Rollout videos", ""]
        items = []
        for r, vids in links:
            if not vids:
                continue
            cells = [f"[{name}]({rel})" + ("" if ok else " (missing)") for name, rel, ok in vids]
            md.append(f"- {r.task} / {r.policy} [{r.name}]: " + ", ".join(cells))
            clips = "".join(
                f"<figure><video controls preload='metadata' width='320' src='{html.escape(rel)}'></video>"
                f"<figcaption><a href='{html.escape(rel)}'>{html.escape(name)}</a>"
                f"{'' if ok else ' (missing)'}</figcaption></figure>"
                for name, rel, ok in vids
            )
            title = html.escape(f"{r.task} / {r.policy} [{r.name}]")
            items.append(f"<h3>{title}</h3><div class='clips'>{clips}</div>")
        frag.append("<h2>Rollout videos</h2>" + "".join(items))
    dagger_md, dagger_html = dagger_sections(runs)
    md += dagger_md
    frag += dagger_html
    curves, missing = loss_curves(runs)
    if curves or missing:
        md += ["", "## Training loss", ""]
        frag.append("<h2>Training loss</h2>")
    if curves:
        files["loss"] = Path(out_dir) / "loss.png"
        plot_loss(curves, files["loss"])
        md += ["![training loss](loss.png)", ""]
        frag.append(_img(files["loss"]))
    if missing:
        line = f"No training loss log ({TRAIN_LOG_FILE} in the training run's directory) for: "
        line += ", ".join(missing) + "."
        md.append(line)
        frag.append(f"<p>{html.escape(line)}</p>")
    return md, frag, files


#: the per-round table bimanual-dagger writes in its output dir (OUT/round_K/eval_info.json beside it)
DAGGER_TABLE = "dagger_rounds.md"


def dagger_sections(runs: list[Run]) -> tuple[list[str], list[str]]:
    """(markdown lines, HTML fragments) of the per-round table of every DAgger run the results come from."""
    dirs = sorted({r.path.parent.parent for r in runs if (r.path.parent.parent / DAGGER_TABLE).is_file()})
    if not dirs:
        return [], []
    md, frag = ["", "## DAgger rounds"], ["<h2>DAgger rounds</h2>"]
    for d in dirs:
        text = (d / DAGGER_TABLE).read_text().splitlines()
        lines = [ln for ln in text if ln.startswith("|")]
        notes = [ln for ln in text if ln.strip() and not ln.startswith("|")]  # the seeds and the best round
        md += ["", f"### {d.name}", "", *lines, *([""] + notes if notes else [])]
        cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
        body = [row for row in cells[1:] if not all(set(c) <= {"-"} for c in row)]
        frag.append(f"<h3>{html.escape(d.name)}</h3>" + (_html_table(cells[0], body) if cells else "")
                    + "".join(f"<p>{html.escape(n)}</p>" for n in notes))
    return md, frag


FAILURE_NOTE = (
    "Failed episodes per failure tag (an episode may carry several); failed episodes with no tag are "
    "counted by where they stopped: the furthest stage they reached (rows 'stopped at ...')."
)


def _img(p: Path) -> str:
    return f'<img alt="{p.stem}" src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'


def _html_table(head: list[str], body_rows: list[list[str]]) -> str:
    cells = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in body_rows)
    return f"<table><thead><tr>{cells}</tr></thead><tbody>{body}</tbody></table>"


def write_report(runs: list[Run], out_dir: Path, title: str = "bimanual policy report") -> dict[str, Path]:
    """Write report.md, report.html, success.png and latency.png (and loss.png when a run's training
    loss log is found) into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    success_png, latency_png = out_dir / "success.png", out_dir / "latency.png"
    plot_success(runs, success_png)
    plot_latency(runs, latency_png)
    header, rows = table_rows(runs)
    devices = sorted({str(r.info["latency_ms"].get("device", "?")) for r in runs})
    note = (
        f"Success: share of episodes whose env reported success at any step, with a 95% Wilson interval. "
        f"Latency measured on {', '.join(devices)} around the policy's chunk prediction (p50 / p95) and "
        f"per env step (batched over the eval's parallel envs)."
    )
    md = [f"# {title}", "", note, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(row) + " |" for row in rows]
    metrics = metric_tables(runs)
    if metrics:
        md += ["", "## Task metrics (episode means)"]
    for task, m_header, m_rows in metrics:
        md += ["", f"### {task}", "", "| " + " | ".join(m_header) + " |", "|" + "---|" * len(m_header)]
        md += ["| " + " | ".join(row) + " |" for row in m_rows]
    more_md, more_html, more_files = extra_sections(runs, out_dir)
    md += more_md
    md += ["", "![success](success.png)", "", "![latency](latency.png)", "", "Sources:"]
    md += [f"- `{r.path}`" for r in runs]
    (out_dir / "report.md").write_text("\n".join(md) + "\n")

    metric_html = "".join(f"<h3>{html.escape(t)}</h3>{_html_table(h, r)}" for t, h, r in metrics)
    if metric_html:
        metric_html = "<h2>Task metrics (episode means)</h2>" + metric_html
    page = (
        "<!doctype html><html><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>"
        "body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;font-size:13px}"
        "td,th{border:1px solid #ccc;padding:4px 8px;text-align:left}th{background:#f3f3f3}"
        "img{max-width:100%;margin-top:1em}figure{display:inline-block;margin:0 1em 1em 0}"
        "</style></head><body>"
        f"<h1>{html.escape(title)}</h1><p>{html.escape(note)}</p>"
        f"{_html_table(header, rows)}{metric_html}{''.join(more_html)}"
        f"{_img(success_png)}{_img(latency_png)}</body></html>"
    )
    (out_dir / "report.html").write_text(page)
    return {
        "md": out_dir / "report.md",
        "html": out_dir / "report.html",
        "success": success_png,
        "latency": latency_png,
        **more_files,
    }
