"""Benchmark of the parkour terrain: height-scan cost, height field against boxes, humanoid step rate.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_terrain.py            # every section
    MUJOCO_GL=egl .venv/bin/python scripts/bench_terrain.py --quick    # fewer repeats
    MUJOCO_GL=egl .venv/bin/python scripts/bench_terrain.py --only scan contact

Sections, all measured in this run on this machine (the load average is printed with each, as timings on a
shared machine are only as good as its load):

* ``scan``: one 187-point height scan (17 x 11 grid ahead of the base) in the h1_2 scene on a mixed course
  at d = 0.5, three ways side by side: ``HeightScanner`` on the grid (truth; and with noise + a 2-step
  delay), ``mujoco.mj_multiRay`` from the base towards the same points, and a Python loop of ``mj_ray``
  (vertical rays). Rays only see the terrain (geom group 0). Bar: <= 0.1 ms a scan.
* ``contact``: a sphere (r 0.1 m) and a box (0.2 m cube) dropped from 0.3 m onto edges (a gap's lip, a
  box's top edge, a stair nosing, a stepping stone's side) of height-field (0.05 and 0.1 m cells) and box
  terrain, overhanging the edge by 0.03-0.15 m: whether each stays on top or falls as the geometry says
  (centre over the top or not), deepest penetration (impact and at rest), residual linear speed (jitter)
  over the last 0.5 s, contacts at rest.
* ``step``: mj_step rate with a free 0.3 x 0.3 x 0.1 m slab resting on flat terrain and sliding over it
  (pushed at 0.5 m/s), per terrain mode, against a plane.
* ``humanoid``: the h1_2 embodiment from the registry standing on each terrain mode (its start pad) with a
  held action, physics only: control steps/s at 50 Hz x 10 substeps of 2 ms. Bar: >= 500.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from sim_tasks.registry import EMBODIMENTS  # noqa: E402
from sim_tasks.terrain import (  # noqa: E402
    HeightScanConfig,
    HeightScanner,
    TerrainConfig,
    attach_course,
    generate_course,
)

SECTIONS = ("scan", "contact", "step", "humanoid")
#: terrain variants compared: (label, attach mode, grid cell)
VARIANTS = (("hfield 0.05", "hfield", 0.05), ("hfield 0.10", "hfield", 0.1), ("boxes", "boxes", 0.05))
TERRAIN_GROUP = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # rays: terrain (group 0) only


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} CPUs"


def best_time(fn: Callable[[], object], number: int, repeat: int) -> float:
    """Best mean seconds per call over ``repeat`` runs of ``number`` calls (the least disturbed run)."""
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t) / number)
    return best


def scene(course, mode: str | None, humanoid: bool) -> tuple[mujoco.MjSpec, object]:
    """A spec with the locomotion scenes' physics options, the terrain (or a plane), and maybe the h1_2."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    if mode is None:
        spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[30, 30, 0.1],
                                friction=[1, 0.005, 0.0001])
    else:
        attach_course(spec, course, mode)
    emb = None
    if humanoid:
        emb = EMBODIMENTS.get("h1_2")()
        emb.build(spec)
    return spec, emb


# ----- scan -----
def bench_scan(quick: bool) -> None:
    print(f"\n## scan: 187 points ({load()})")
    course = generate_course(TerrainConfig(terrain="mixed", difficulty=0.5), 0)
    scanner = HeightScanner(HeightScanConfig())
    noisy = HeightScanner(HeightScanConfig(noise_std_m=0.02, offset_std_m=0.02, delay_steps=2))
    rng = np.random.default_rng(0)
    number = 2000 if quick else 10000
    for mode in ("hfield", "boxes"):
        scan_rows(course, mode, scanner, noisy, rng, number)
    print("bar: a scan <= 0.1 ms")


def scan_rows(course, mode: str, scanner: HeightScanner, noisy: HeightScanner, rng: np.random.Generator,
              number: int) -> None:
    """Time the three scan methods in the h1_2 scene on ``course`` attached as ``mode``; print a table."""
    spec, emb = scene(course, mode, humanoid=True)
    model = spec.compile()
    data = mujoco.MjData(model)
    emb.bind(model)
    emb.reset(model, data, rng)
    mujoco.mj_forward(model, data)
    base = np.array([5.3, 0.15, 1.0])
    yaw = 0.2
    scanner.reset(course, rng, base, yaw)
    noisy.reset(course, rng, base, yaw)
    world = scanner.world_points(base, yaw)
    n = len(world)
    top = course.heights.max() + 1.0
    # multiRay: all rays leave one point (above the base), towards each scan point below the terrain
    origin = np.array([base[0], base[1], top])
    targets = np.column_stack([world, np.full(n, course.heights.min() - 1.0)])
    geomid = np.zeros(n, dtype=np.int32)
    dist = np.zeros(n)

    def multiray() -> np.ndarray:
        vec = (targets - origin).ravel()
        mujoco.mj_multiRay(model, data, origin, vec, TERRAIN_GROUP, 1, -1, geomid, dist, None, n, 100.0)
        return origin + dist[:, None] * (targets - origin)  # hit points

    gid = np.zeros(1, dtype=np.int32)
    down = np.array([0.0, 0.0, -1.0])
    starts = np.column_stack([world, np.full(n, top)])

    def ray_loop() -> np.ndarray:
        out = np.empty(n)
        for i in range(n):
            out[i] = top - mujoco.mj_ray(model, data, starts[i], down, TERRAIN_GROUP, 1, -1, gid)
        return out

    truth = course.heights_at(world)
    err_loop = np.abs(ray_loop() - truth)
    hits = multiray()
    err_multi = np.abs(hits[:, 2] - course.heights_at(hits[:, :2]))
    t_grid = best_time(lambda: scanner.scan(base, yaw), number, 5)
    t_noisy = best_time(lambda: noisy.observe(base, yaw), number, 5)
    t_multi = best_time(multiray, max(number // 20, 50), 5)
    t_loop = best_time(ray_loop, max(number // 100, 20), 5)
    print(f"\nterrain {mode} (h1_2 scene, {model.ngeom} geoms); ray heights against the grid: vertical "
          f"mj_ray median |dz| {np.median(err_loop):.4f} m (max {err_loop.max():.3f} m, at edges), "
          f"multiRay at its hit points median {np.median(err_multi):.4f} m")
    print("| method | time per scan | vs grid |")
    print("|---|---|---|")
    for label, t in (("HeightScanner.scan (grid, bilinear)", t_grid),
                     ("HeightScanner.observe (noise + 2-step delay)", t_noisy),
                     ("mj_multiRay (one call, 187 rays from one point)", t_multi),
                     ("Python loop of 187 mj_ray", t_loop)):
        print(f"| {label} | {t * 1e3:.4f} ms | {t / t_grid:.1f}x |")


# ----- contact -----
def edge_sites(d: float = 0.5) -> list[tuple[str, TerrainConfig, Callable]]:
    """(label, config, edge x from the course) of the edges the objects are dropped on."""
    def gap(course):
        seg = next(s for s in course.segments if s.kind == "gap")
        return seg.obstacle_x[0], 0.0, 0.0  # lip: ground on the -x side

    def box(course):
        seg = next(s for s in course.segments if s.kind == "box")
        return seg.obstacle_x[1], 0.0, seg.params["height_m"]  # top's far edge: box on the -x side

    def stair(course):
        seg = next(s for s in course.segments if s.kind == "stairs")
        p = seg.params
        # the landing's far edge, the first nosing of the flight down (the higher side at -x)
        x = seg.obstacle_x[0] + (p["steps"] - 1) * p["tread_m"] + p["landing_m"]
        return x, 0.0, p["top_height_m"]

    def stone(course):
        seg = next(s for s in course.segments if s.kind == "stones")
        x0, x1, y0, y1 = seg.stones[1]
        return x1, (y0 + y1) / 2, 0.0  # far edge of the second stone

    return [("gap lip", TerrainConfig(terrain="gaps", difficulty=d), gap),
            ("box top edge", TerrainConfig(terrain="boxes", difficulty=d), box),
            ("stair nosing (down)", TerrainConfig(terrain="stairs", difficulty=d), stair),
            ("stone edge", TerrainConfig(terrain="stones", difficulty=d), stone)]


def drop(course, mode: str, shape: str, where: tuple[float, float, float], overhang: float,
         seconds: float = 2.0) -> dict[str, float]:
    """Drop an object so that ``overhang`` (m) of it sticks out past the edge at ``where``; measure it."""
    spec, _ = scene(course, mode, humanoid=False)
    body = spec.worldbody.add_body(name="obj")
    body.add_freejoint()
    half = 0.1
    if shape == "sphere":
        body.add_geom(name="obj", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[half, 0, 0], mass=1.0)
    else:
        body.add_geom(name="obj", type=mujoco.mjtGeom.mjGEOM_BOX, size=[half] * 3, mass=2.0)
    model = spec.compile()
    data = mujoco.MjData(model)
    x_edge, y, top = where
    # the supporting side is at -x: the object's +x side reaches ``overhang`` past the edge
    data.qpos[:3] = (x_edge - half + overhang, y, top + half + 0.3)
    data.qpos[3:7] = (1, 0, 0, 0)
    gid = model.geom("obj").id
    steps = int(seconds / model.opt.timestep)
    tail = int(0.5 / model.opt.timestep)
    pen, speeds = 0.0, []
    t = time.perf_counter()
    for i in range(steps):
        mujoco.mj_step(model, data)
        if data.ncon:
            c = data.contact
            mine = (c.geom1 == gid) | (c.geom2 == gid)
            if mine.any():
                pen = max(pen, float(-c.dist[mine].min()))
        if i >= steps - tail:
            speeds.append(float(np.linalg.norm(data.qvel[:3])))
    wall = time.perf_counter() - t
    mine = (data.contact.geom1 == gid) | (data.contact.geom2 == gid) if data.ncon else np.zeros(0, bool)
    on_top = data.qpos[2] > top + 0.5 * half
    return {"on_top": bool(on_top), "z": float(data.qpos[2]), "pen": pen,
            "rest_pen": float(-data.contact.dist[mine].min()) if mine.any() else 0.0,
            "jitter": float(np.mean(speeds)), "ncon": int(mine.sum()), "steps_s": steps / wall}


def bench_contact(quick: bool) -> None:
    print(f"\n## contact: objects dropped from 0.3 m onto edges, 2 s each ({load()})")
    print("overhang: how far the object sticks out past the edge; below half its size (0.1 m) its centre is "
          "over the top and it should stay there, above it it should fall. Jitter: mean linear speed over "
          "the last 0.5 s of the drops that stay on top.")
    print("\n| edge | object | overhang | should | " + " | ".join(v[0] for v in VARIANTS) + " |")
    print("|---|---|---|---|" + "---|" * len(VARIANTS))
    rows: dict[str, list[dict]] = {v[0]: [] for v in VARIANTS}
    overhangs = (0.03, 0.06, 0.08, 0.12, 0.15) if not quick else (0.06, 0.15)
    for label, base_cfg, site in edge_sites():
        courses = {
            v[0]: generate_course(TerrainConfig(**{**base_cfg.__dict__, "cell_m": v[2]}), 0) for v in VARIANTS
        }
        for shape in ("sphere", "box"):
            for overhang in overhangs:
                should_stay = overhang < 0.1
                cells = []
                for name, mode, _ in VARIANTS:
                    r = drop(courses[name], mode, shape, site(courses[name]), overhang)
                    r["right"] = r["on_top"] == should_stay
                    r["should_stay"] = should_stay
                    rows[name].append(r)
                    jitter = f", jitter {r['jitter']:.0e} m/s" if r["on_top"] else ""
                    wrong = "" if r["right"] else " (WRONG)"
                    cells.append(("stays" if r["on_top"] else "falls") + wrong + jitter)
                print(f"| {label} | {shape} | {overhang:.2f} | {'stay' if should_stay else 'fall'} | "
                      + " | ".join(cells) + " |")
    print("\n| terrain | right outcome | worst impact penetration | worst resting penetration "
          "| worst jitter on top | mean contacts at rest (box on top) | mj_step rate of the drops |")
    print("|---|---|---|---|---|---|---|")
    for name, rs in rows.items():
        stayed = [r for r in rs if r["on_top"] and r["should_stay"]]
        boxes_on_top = [r["ncon"] for r in stayed]
        print(f"| {name} | {sum(r['right'] for r in rs)}/{len(rs)} | "
              f"{max(r['pen'] for r in rs) * 1e3:.1f} mm | "
              f"{max((r['rest_pen'] for r in stayed), default=0) * 1e3:.1f} mm | "
              f"{max((r['jitter'] for r in stayed), default=0):.1e} m/s | "
              f"{np.mean(boxes_on_top) if boxes_on_top else 0:.1f} | "
              f"{np.median([r['steps_s'] for r in rs]):.0f} steps/s |")


# ----- step -----
def slab_scene(course, mode: str | None) -> tuple[mujoco.MjModel, mujoco.MjData, int]:
    """Terrain (or a plane) and a free 0.3 x 0.3 x 0.1 m, 2 kg slab (flat: it slides rather than tips)."""
    spec, _ = scene(course, mode, humanoid=False)
    body = spec.worldbody.add_body(name="obj", pos=[0.0, 0.0, 0.05])
    body.add_freejoint()
    body.add_geom(name="obj", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.15, 0.15, 0.05], mass=2.0)
    model = spec.compile()
    return model, mujoco.MjData(model), model.body("obj").id


def bench_step(quick: bool) -> None:
    print(f"\n## step: a free slab on flat terrain, mj_step rate ({load()})")
    steps = 1000 if quick else 2500
    print("sliding: pushed at 0.5 m/s (a force of friction + 50 N s/m x the speed error); best of 3 runs")
    print("\n| terrain | resting | sliding | mean contacts resting / sliding |")
    print("|---|---|---|---|")
    for name, mode, cell in (("plane", None, 0.05), *VARIANTS):
        course = generate_course(TerrainConfig(terrain="flat", cell_m=cell, flat_length_m=6.0), 0)
        model, data, body = slab_scene(course, mode)
        rates, ncons = [], []
        for speed in (0.0, 0.5):
            counts: list[int] = []

            def run(model=model, data=data, speed=speed, body=body, counts=counts) -> None:
                mujoco.mj_resetData(model, data)
                data.qpos[:3] = (0.0, 0.0, 0.05)
                counts.clear()
                for _ in range(steps):
                    if speed:
                        data.xfrc_applied[body, 0] = 2.0 * 9.81 + 50.0 * (speed - data.qvel[0])
                    mujoco.mj_step(model, data)
                    counts.append(data.ncon)

            rates.append(steps / best_time(run, 1, 3))
            ncons.append(float(np.mean(counts)))
        print(f"| {name} | {rates[0]:.0f} steps/s | {rates[1]:.0f} steps/s | "
              f"{ncons[0]:.1f} / {ncons[1]:.1f} |")


# ----- humanoid -----
def bench_humanoid(quick: bool) -> None:
    print(f"\n## humanoid: h1_2 holding its start pose on the start pad, physics only ({load()})")
    n = 300 if quick else 1500
    print("held action = the start pose; the robot is reset when its pelvis drops below 0.8 m (it sags and "
          "falls after a few s on servos alone), so most steps are of a standing robot; best of 3 runs")
    course_cfg = TerrainConfig(terrain="mixed", difficulty=0.5)
    print("\n| terrain | control steps/s (50 Hz, 10 x 2 ms) | resets | mean contacts |")
    print("|---|---|---|---|")
    rng = np.random.default_rng(0)
    for name, mode, cell in (("plane", None, 0.05), *VARIANTS):
        course = generate_course(TerrainConfig(**{**course_cfg.__dict__, "cell_m": cell}), 0)
        spec, emb = scene(course, mode, humanoid=True)
        model = spec.compile()
        data = mujoco.MjData(model)
        emb.bind(model)
        stats = {}

        def run(model=model, data=data, emb=emb, stats=stats) -> None:
            emb.reset(model, data, rng)
            mujoco.mj_forward(model, data)
            resets, contacts = 0, 0
            for _ in range(n):
                emb.apply_action(model, data, emb.home_action)
                for _ in range(10):
                    mujoco.mj_step(model, data)
                contacts += data.ncon
                if data.xpos[emb.pelvis_body][2] < 0.8:
                    emb.reset(model, data, rng)
                    mujoco.mj_forward(model, data)
                    resets += 1
            stats.update(resets=resets, contacts=contacts / n)

        rate = n / best_time(run, 1, 3)
        print(f"| {name} | {rate:.0f} | {stats['resets']} | {stats['contacts']:.1f} |")
    print("bar: >= 500 control steps/s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and drops")
    ap.add_argument("--only", nargs="+", choices=SECTIONS, default=list(SECTIONS), help="sections to run")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}; {load()}")
    sections = {"scan": bench_scan, "contact": bench_contact, "step": bench_step, "humanoid": bench_humanoid}
    for name in args.only:
        sections[name](args.quick)
    print(f"\nwall time {time.perf_counter() - t0:.0f} s; {load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
