"""Training-step time of the state ACT preset's transformer against torch's thread count.

    .venv/bin/python scripts/bench_threads.py                      # 1 and 2 threads, 20 steps each
    .venv/bin/python scripts/bench_threads.py --threads 1,2,4 --steps 50 --busy 1

Each thread count runs in its own process (torch fixes inter-op threads once per process): lerobot's ACT
at the state preset's size (dim 128, feed-forward 512, 8 heads, 2 encoder / 1 decoder layers, chunk 50,
no VAE as in the presets), batch 32, cube transfer's feature sizes, AdamW; random batches, so only the
model update is timed. ``--busy N`` starts N processes that spin on a core for the whole run (a
machine shared with other jobs). Prints the median and p90 step time per thread count and the default
that ``bimanual.runtime.default_threads()`` picks on this machine.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import subprocess
import sys
import time


def _spin(stop: mp.Event) -> None:
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


def _measure(threads: int, steps: int, warmup: int) -> dict:
    import numpy as np
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy

    from bimanual.runtime import set_torch_threads

    set_torch_threads(threads)
    torch.manual_seed(0)
    n_state, n_env, n_act, chunk, batch = 14, 3, 14, 50, 32
    cfg = ACTConfig(
        input_features={
            "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(n_state,)),
            "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(n_env,)),
        },
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(n_act,))},
        dim_model=128,
        dim_feedforward=512,
        n_heads=8,
        n_encoder_layers=2,
        n_decoder_layers=1,
        chunk_size=chunk,
        n_action_steps=chunk,
        use_vae=False,
        pretrained_backbone_weights=None,
        device="cpu",
    )
    policy = ACTPolicy(cfg)
    policy.train()
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-4)
    batch_data = {
        "observation.state": torch.randn(batch, n_state),
        "observation.environment_state": torch.randn(batch, n_env),
        "action": torch.randn(batch, chunk, n_act),
        "action_is_pad": torch.zeros(batch, chunk, dtype=torch.bool),
    }
    times = []
    for i in range(warmup + steps):
        t = time.perf_counter()
        loss, _ = policy.forward(batch_data)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i >= warmup:
            times.append(time.perf_counter() - t)
    ms = np.asarray(times) * 1000
    return {
        "threads": threads,
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "steps": steps,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", default="1,2", help="comma-separated thread counts to time")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--busy", type=int, default=0, help="spinning processes to run beside the measurement")
    p.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child is not None:
        print(json.dumps(_measure(args.child, args.steps, args.warmup)))
        return
    from bimanual.runtime import default_threads, physical_cores

    stop = mp.Event()
    spinners = [mp.Process(target=_spin, args=(stop,), daemon=True) for _ in range(args.busy)]
    for s in spinners:
        s.start()
    try:
        rows = []
        for n in (int(x) for x in args.threads.split(",")):
            cmd = [sys.executable, __file__, f"--child={n}", f"--steps={args.steps}"]
            cmd.append(f"--warmup={args.warmup}")
            out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        stop.set()
        for s in spinners:
            s.join()
    print(
        f"state ACT preset step (dim 128, batch 32, chunk 50), {args.steps} steps, "
        f"{args.busy} busy process(es)"
    )
    for r in rows:
        print(f"  {r['threads']} thread(s): median {r['median_ms']:.1f} ms, p90 {r['p90_ms']:.1f} ms")
    print(f"physical cores: {physical_cores()}; bimanual's default: {default_threads()} thread(s)")


if __name__ == "__main__":
    main()
