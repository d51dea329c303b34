"""Pixel-mode policy benchmark for a GPU: three cameras, one task, one policy, record -> train -> evaluate
in about 10 minutes on one H100; ``--smoke`` runs the same path on a CPU at 64x64 in a few minutes.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_pixels.py --policy act --out outputs/bench_pixels_act
    MUJOCO_GL=egl .venv/bin/python scripts/bench_pixels.py --policy diffusion --device cuda
    MUJOCO_GL=egl .venv/bin/python scripts/bench_pixels.py --smoke        # CPU, 64x64, a few steps

Cameras ``top,left_wrist,right_wrist`` at 240x320: the size bimanual-record and the env render by default,
so the size users record and train at; 480x640 (gym-aloha's and the real ALOHA's) costs four times the
pixels in rendering, video decoding and the ResNet, which a 10-minute budget cannot pay. Presets
``configs/train/<task>_<policy>_pixels.yaml``: ACT with lerobot's sizes (dim 512, ResNet-18 per image,
lr 1e-4 for backbone and transformer) and Diffusion with a random crop of 90% of the image (216x288 at
240x320; ``resize_shape`` is set to ``--image-size`` so that the crop follows it) and GroupNorm in its
ResNets. The ResNet-18s start from ImageNet weights only when torchvision's cache already holds them
(``pretrained_backbone_weights`` is null otherwise; these machines cannot download them), and Diffusion
then keeps BatchNorm (lerobot refuses GroupNorm over pretrained weights).

Sizing for one H100 with 16 CPU cores (an estimate: not run on a GPU yet). Video decoding feeds the
GPU: one sample of the three 240x320 h264 cameras took 26 ms to decode (ACT, one frame a camera) and 35
ms (Diffusion, two) on the 2-core development machine under load 5, so 12 loader workers at that rate
serve ~14 (ACT) and ~11 (Diffusion) batches of 32 a second: 3000 steps in ~4-5 min (ResNet-18 over
96-192 images a step at mixed precision takes a few ms on an H100; the loader sets the pace). Then 50
demos recorded by 14 workers (~1 min), 50 evaluation episodes (seeds from 1,000,000) in 10 envs in
worker processes (~2 min), 3 episodes at batch 1 for the chunk latency. Prints each phase's time,
success with its 95% Wilson interval, steps/s (over the whole training call, start-up included) and
latency; writes OUT/pixels.json and a bimanual-report.

``--smoke`` took 2.2 min (ACT) and 2.1 min (Diffusion) on the 2-core machine under load 5.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import bench_common as bc

PROG = "bench_pixels.py"
POLICIES = ("act", "diffusion")
CAMERAS = "top,left_wrist,right_wrist"
#: tiny sizes of --smoke: the pixel path end to end on a CPU (the ResNet-18 backbones stay)
SMOKE_POLICY_ARGS = {
    "act": ["--policy.dim_model=64", "--policy.dim_feedforward=128", "--policy.n_heads=2"],
    "diffusion": ["--policy.down_dims=[32,64]", "--policy.diffusion_step_embed_dim=32"],
}


def build_parser() -> argparse.ArgumentParser:
    p = bc.bench_parser(PROG, __doc__, "default outputs/bench_pixels_<policy>[_smoke]")
    p.add_argument("--task", default="cube_transfer", help="a task with a <task>_<policy>_pixels.yaml preset")
    p.add_argument("--policy", default="act", choices=POLICIES)
    p.add_argument("--device", default=None, help="cuda or cpu (default: cuda when available; --smoke: cpu)")
    p.add_argument("--image-size", default=None, help="HxW (default 240x320; --smoke: 64x64)")
    p.add_argument("--demos", type=int, default=None, help="default 50 (--smoke: 2)")
    p.add_argument("--steps", type=int, default=None, help="default 3000 (--smoke: 2)")
    p.add_argument("--batch-size", type=int, default=None, help="default 32 (--smoke: 2)")
    p.add_argument("--num-workers", type=int, default=None, help="data loader (default: cores - 4, <= 12)")
    p.add_argument("--eval-episodes", type=int, default=None, help="default 50 (--smoke: 2)")
    p.add_argument("--smoke", action="store_true", help="CPU, 64x64, 2 demos of 40 steps, 2 steps, 2 eps")
    return p


def parse_size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise bc.BenchError(f"--image-size must be HxW, e.g. 240x320, got {text!r}") from None
    if h < 32 or w < 32:
        raise bc.BenchError(f"--image-size must be at least 32x32 (ResNet downsamples 32x), got {text!r}")
    return h, w


def cuda_available() -> bool:
    import torch

    return torch.cuda.is_available()


def imagenet_cached() -> bool:
    from bimanual.train import imagenet_weights_available

    return imagenet_weights_available()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    smoke = args.smoke
    try:
        h, w = parse_size(args.image_size or ("64x64" if smoke else "240x320"))
        bc.check_positive(args, "demos", "steps", "batch_size", "eval_episodes")
        if args.num_workers is not None and args.num_workers < 0:
            raise bc.BenchError(f"--num-workers must be >= 0, got {args.num_workers}")
        device = args.device or ("cpu" if smoke else ("cuda" if cuda_available() else "cpu"))
        if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
            raise bc.BenchError(f"--device must be cpu or cuda, got {device!r}")
        if device.startswith("cuda") and not cuda_available():
            raise bc.BenchError("--device cuda: torch sees no CUDA device here")
        preset = bc.preset_path(args.task, args.policy, "_pixels")
        if not preset.is_file():
            raise bc.BenchError(f"no pixel preset configs/train/{preset.name}")
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc))
    cores = os.cpu_count() or 2
    demos = args.demos or (2 if smoke else 50)
    steps = args.steps or (2 if smoke else 3000)
    batch = args.batch_size or (2 if smoke else 32)
    workers = args.num_workers
    if workers is None:
        workers = 0 if smoke else max(0, min(12, cores - 4))
    episodes = args.eval_episodes or (2 if smoke else 50)
    out = args.out or Path(f"outputs/bench_pixels_{args.policy}" + ("_smoke" if smoke else ""))
    sizes = {"task": args.task, "policy": args.policy, "image_size": [h, w], "demos": demos, "steps": steps}
    sizes.update(batch_size=batch, eval_episodes=episodes, device=device, smoke=smoke)
    try:
        bc.check_run_sizes(out, sizes)
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc))

    over = [f"--steps={steps}", f"--batch_size={batch}", f"--num_workers={workers}", f"--save_freq={steps}"]
    over += [f"--policy.device={device}", f"--policy.use_amp={str(device.startswith('cuda')).lower()}"]
    pretrained = imagenet_cached()
    if args.policy == "diffusion":
        # the preset's crop_ratio (0.9) of the recorded size: no resampling, a random crop while training
        over.append(f"--policy.resize_shape=[{h},{w}]")
        # Diffusion Policy trains its ResNets from scratch with GroupNorm (BatchNorm statistics drift under
        # its EMA and small per-camera batches); lerobot forbids GroupNorm over pretrained weights.
        over.append(f"--policy.use_group_norm={str(not pretrained).lower()}")
    if smoke:
        over += SMOKE_POLICY_ARGS[args.policy]
    # envs in worker processes render the cameras in parallel (the smoke run too: the GPU run relies on it)
    async_envs = ["--async_envs"]
    data = out / "data" / f"{args.task}_{demos}_{h}x{w}"
    times: dict[str, float] = {}
    t_all = time.monotonic()
    try:
        print(f"recording {demos} demos ({CAMERAS} at {h}x{w}) into {data}", flush=True)
        times["record_s"] = bc.record(
            args.task,
            bc.QUICK_RECORD_FLAGS if smoke else (),
            demos,
            data,
            out / "record.log",
            cameras=CAMERAS,
            image_size=f"{h}x{w}",
            workers=max(1, min(14, cores - 2)) if not smoke else 2,
            extra=("--vcodec", "h264"),
        )
        print(f"training {args.policy}: {steps} steps x {batch}, {workers} workers, {device}", flush=True)
        t = time.monotonic()
        meta = bc.train(preset, data, args.task, out / "train", out / "train.log", over)
        times["train_wall_s"] = time.monotonic() - t
        times["train_s"] = meta["train_time_s"]
        print(f"evaluating {episodes} episodes", flush=True)
        t = time.monotonic()
        extra = ["--device", device]
        run = out / "train"
        ev_log, ev_extra = out / "eval.log", extra + async_envs
        info = bc.evaluate(run, out / "eval", ev_log, episodes=episodes, batch=10, videos=2, extra=ev_extra)
        times["eval_s"] = time.monotonic() - t
        t = time.monotonic()
        n_lat = 1 if smoke else 3
        lat = bc.evaluate(run, out / "latency", out / "latency.log", episodes=n_lat, batch=1, extra=extra)
        times["latency_s"] = time.monotonic() - t
        title = f"{args.task} {args.policy}, pixels {h}x{w}"
        report_md = bc.report([out / "eval"], out / "report", title, out / "report.log")
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc), code=1)
    times["total_s"] = time.monotonic() - t_all
    lat_text, _, _ = bc.latency_cell(lat)
    result = {
        **sizes,
        "cameras": CAMERAS.split(","),
        "num_workers": workers,
        "pretrained_backbone": pretrained,
        "overall": info["overall"],
        "latency_batch1_ms": lat["latency_ms"]["per_chunk"],
        "times": times,
        "steps_per_s": steps / times["train_s"] if times["train_s"] else None,
    }
    (out / "pixels.json").write_text(json.dumps(result, indent=1))
    rows = [
        ["success (95% CI)", bc.success_cell(info)],
        ["record", f"{times['record_s'] / 60:.1f} min" + (" (reused)" if times["record_s"] == 0 else "")],
        ["train", f"{times['train_s'] / 60:.1f} min ({result['steps_per_s']:.2f} steps/s)"],
        ["evaluate", f"{times['eval_s'] / 60:.1f} min ({episodes} episodes)"],
        ["latency run", f"{times['latency_s'] / 60:.1f} min"],
        ["chunk latency p50 / p95, batch 1", f"{lat_text} ms on {device}"],
        ["total", f"{times['total_s'] / 60:.1f} min (budget ~10 min on one H100)"],
    ]
    head = f"{args.task} {args.policy}, pixels {h}x{w}, {CAMERAS}, {demos} demos"
    print(f"{head}, ImageNet weights: {pretrained}")
    print(bc.markdown_table(["measure", "value"], rows))
    print(f"report: {report_md}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
