"""bimanual-report: compare evaluated policies across tasks in report.md, report.html and PNG plots."""

from __future__ import annotations

import base64
import dataclasses
import html
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bimanual.artifacts import EVAL_INFO_FILE, ArtifactError, EvalInfo


class ReportError(Exception):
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


def find_runs(paths: list[Path]) -> list[Run]:
    """Every ``eval_info.json`` under the given paths (files or directories), sorted by task and policy."""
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
    runs = []
    for f in files:
        try:
            info = EvalInfo.read(f).to_dict()
        except ArtifactError as exc:
            raise ReportError(str(exc)) from None
        # "eval" alone says little (bimanual-train runs keep theirs in <run>/eval): name it by the run.
        name = f.parent.name if f.parent.name != "eval" else f.parent.parent.name
        runs.append(Run(name=name, path=f, info=info))
    runs.sort(key=lambda r: (r.task, r.policy, r.name))
    return runs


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
        tags = ", ".join(f"{t} {_fmt_pct(s)}" for t, s in o.get("failure_tags", {}).items()) or "-"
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
    import numpy as np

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
        ax.bar(xs, ys, width, yerr=np.array(err), capsize=3, label=label)
    ax.set_xticks(range(len(tasks)), tasks)
    ax.set_ylabel("success (%) with 95% CI")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_latency(runs: list[Run], path: Path) -> None:
    """Horizontal bars: per-chunk inference latency p50 with a p95 marker, per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [f"{r.task} / {r.policy} [{r.name}]" for r in runs]
    p50 = [r.info["latency_ms"].get("per_chunk", {}).get("p50", 0.0) for r in runs]
    p95 = [r.info["latency_ms"].get("per_chunk", {}).get("p95", 0.0) for r in runs]
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(runs) + 1.2))
    ax.barh(range(len(runs)), p50, color="#4c72b0", label="p50")
    ax.scatter(p95, range(len(runs)), color="#c44e52", marker="|", s=200, label="p95", zorder=3)
    ax.set_yticks(range(len(runs)), names, fontsize=7)
    ax.set_xlabel("inference latency per chunk (ms)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(runs: list[Run], out_dir: Path, title: str = "bimanual policy report") -> dict[str, Path]:
    """Write report.md, report.html, success.png and latency.png into ``out_dir``."""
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
    md += ["", "![success](success.png)", "", "![latency](latency.png)", "", "Sources:"]
    md += [f"- `{r.path}`" for r in runs]
    (out_dir / "report.md").write_text("\n".join(md) + "\n")

    def img(p: Path) -> str:
        return f'<img alt="{p.stem}" src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'

    def table(head: list[str], body_rows: list[list[str]]) -> str:
        cells = "".join(f"<th>{html.escape(h)}</th>" for h in head)
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in body_rows
        )
        return f"<table><thead><tr>{cells}</tr></thead><tbody>{body}</tbody></table>"

    metric_html = "".join(f"<h3>{html.escape(t)}</h3>{table(h, r)}" for t, h, r in metrics)
    if metric_html:
        metric_html = "<h2>Task metrics (episode means)</h2>" + metric_html
    page = (
        "<!doctype html><html><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>"
        "body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;font-size:13px}"
        "td,th{border:1px solid #ccc;padding:4px 8px;text-align:left}th{background:#f3f3f3}"
        "img{max-width:100%;margin-top:1em}</style></head><body>"
        f"<h1>{html.escape(title)}</h1><p>{html.escape(note)}</p>"
        f"{table(header, rows)}{metric_html}"
        f"{img(success_png)}{img(latency_png)}</body></html>"
    )
    (out_dir / "report.html").write_text(page)
    return {
        "md": out_dir / "report.md",
        "html": out_dir / "report.html",
        "success": success_png,
        "latency": latency_png,
    }
