"""Does the Visual Dexterity teacher learn on this CPU? Train for a budget, then evaluate.

    python bench/learn_visual.py --minutes 60 --hand three-finger [--set setting=air]
    python bench/learn_visual.py --skip-train RUN --episodes 30

Trains the privileged teacher from scratch (``dexrl train visual-reorient``, preset ``cpu``: no
randomisation, targets ≤ 0.8 rad first, widened as it learns), then runs the protocol of
docs/tasks/visual-dexterity.md (seeds 42, 663, 9049; ``--episodes`` per seed) for the trained
policy, a uniform-random policy and a zero-action policy on the same hand, setting and config:
on uniform SO(3) targets (the protocol) and on targets ≤ ``--max-angle`` rad (the reduced task
the curriculum trains first), with the training set's objects and the held-out ones. It prints
the success rate (the first target within 0.4 rad), the median time to success, targets per
episode and drops per 100 episodes, and the training throughput (env-steps/s including the PPO
updates), then the throughput of the student's two observations (stage-1 synthetic clouds,
stage-2 rendered depth clouds) and of the student's network, acting and learning. The teacher
counts as having learned where its success is above both baselines'. Given a student (an
``rsl-distill`` run), the same table holds its teacher's row too (``--teacher RUN``, default the
teacher its config names), evaluated in its own env with the same seeds and object split (each
world draws its next object when its episode ends, so the two see a similar mix, not the very
same episodes), and the student's share of its teacher's success.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch
from _learn_common import parser, print_training, threads, train_or_open

from dexrl.cli import main as dexrl_main
from dexrl.runs.common import read_metrics

POLICIES = ("trained", "random", "zero")


def cloud_throughput(hand: str, frames: int = 20) -> list[tuple]:
    """Worlds × frames per second of the student's observations, one thread: the stage-1
    synthetic clouds (64 and 256 worlds) and the stage-2 rendered depth clouds (16 and 64
    worlds: rendering is one world at a time; unsegmented and segmented at the default camera,
    and segmented at 120 × 90 px and 25°, then registered to the object's shape, ``depth_fit``),
    the observation call alone and a whole env step with it;
    for depth, the median number of pixels per world that its points are drawn from."""
    from dexrl import registry

    torch.set_num_threads(1)
    rows = []
    narrow = {"depth_segment": True, "depth_width": 120, "camera_fovy": 25.0}
    for name, obs, worlds, sets in (
        ("synthetic-points", "synthetic-points", (64, 256), {}),
        ("depth-points", "depth-points", (16, 64), {}),
        ("depth-points, segmented", "depth-points", (16,), {"depth_segment": True}),
        ("depth-points, segmented, 120 px, 25°", "depth-points", (16,), narrow),
        (
            "the same, fitted to the shape (depth_fit)",
            "depth-points",
            (16,),
            {**narrow, "depth_fit": True},
        ),
    ):
        for n in worlds:
            env = registry.make_env("visual-reorient", n, hand, seed=0, nthread=1,
                                    preset_name="cpu", obs=obs, **sets)  # fmt: skip
            st = env.state()
            t = time.perf_counter()
            for _ in range(frames):
                env.task.observe(st)
            obs_rate = n * frames / (time.perf_counter() - t)
            a = torch.zeros((n, env.num_actions))
            t = time.perf_counter()
            for _ in range(frames):
                env.step(a)
            step_rate = n * frames / (time.perf_counter() - t)
            points = env.get_observations()["points"].shape[1] // 4
            depth = env.task.depth
            pixels = f"{depth.last_counts.median().item():,}" if depth is not None else "–"
            rows.append((name, n, points, pixels, obs_rate, step_rate))
            env.close()
    return rows


def student_throughput(worlds: int = 256, steps: int = 16) -> list[tuple]:
    """Samples per second of the point-cloud student's network, one thread: acting (a forward
    pass without gradients for ``worlds`` worlds, as in a DAgger rollout) and learning (a
    truncated-BPTT chunk of ``steps`` steps × ``worlds`` worlds, step by step with gradients,
    then the backward pass, as rsl_rl's ``Distillation.update`` does), for a GRU student (128
    units) with the paper-sized PointNet (64, 128, 256; the task's default 128 points per
    source) and with the ``cpu`` preset's (32, 64, 128; 64 points per source, as the
    documented CPU commands set). The per-point MLP runs on every point of every sample, so
    its cost grows with both."""
    from tensordict import TensorDict

    from dexrl.learners.point_student import PointRNNModel
    from dexrl.learners.rsl_distill import PRESETS

    torch.set_num_threads(1)
    rows = []
    sizes = ((PRESETS["paper"].point_features, 128), (PRESETS["cpu"].point_features, 64))
    for features, per_source in sizes:
        points = 3 * per_source  # hand, object, goal
        pts = torch.rand(worlds, points, 4)
        pts[..., 3] = torch.randint(0, 3, (worlds, points)).float()
        o = TensorDict({"points": pts.reshape(worlds, -1), "student": torch.randn(worlds, 27)},
                       batch_size=[worlds])  # fmt: skip
        model = PointRNNModel(o, {"student": ["points", "student"]}, "student", 10,
                              hidden_dims=(256, 128), rnn_type="gru", rnn_hidden_dim=128,
                              point_features=features)  # fmt: skip
        with torch.no_grad():
            model(o)
            t = time.perf_counter()
            for _ in range(4):
                model(o)
            act_rate = 4 * worlds / (time.perf_counter() - t)
        model.reset()
        t = time.perf_counter()
        loss = sum(model(o).square().mean() for _ in range(steps))
        loss.backward()
        learn_rate = steps * worlds / (time.perf_counter() - t)
        rows.append((features, points, act_rate, learn_rate))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, episodes=20, num_envs=20)
    p.set_defaults(hand="three-finger")
    p.add_argument("--max-angle", type=float, default=0.8, help="the reduced task's targets")
    p.add_argument("--quiet", action="store_true", help="no per-iteration training lines")
    p.add_argument("--throughput-only", action="store_true", help="only the point-cloud figures")
    p.add_argument("--teacher", default=None, metavar="RUN",
                   help="a student's teacher run, evaluated beside it (default: the teacher "
                        "its config names, where that folder exists)")  # fmt: skip
    a = p.parse_args(argv)
    if a.throughput_only:
        print_throughput(a.hand)
        return 0
    rc, run = train_or_open("visual-reorient", a, ["--quiet"] if a.quiet else [])
    if rc:
        return rc
    rows = read_metrics(run)
    ev = ["--episodes", str(a.episodes), "--seeds", a.seeds, "--num-envs", str(a.num_envs),
          *threads(a)]  # fmt: skip
    meta = json.loads((run / "run.json").read_text())
    student = meta.get("learner") == "rsl-distill"
    teacher = a.teacher or (meta["config"]["learner"]["teacher"] if student else None)
    if student and not a.teacher and not Path(teacher).is_dir():
        print(f"bench: the student's teacher '{teacher}' is not here; --teacher RUN adds it")
        teacher = None
    sources = [(run, pol, pol) for pol in POLICIES]
    if teacher:  # the teacher in its own env (privileged state), same seeds and object split
        sources.insert(1, (Path(teacher), "trained", "teacher"))
    table = []
    for objects in ("train", "held-out"):
        for near in (None, a.max_angle):
            for src, pol, label in sources:
                extra = ["--objects", objects] + (
                    [] if near is None else ["--max-angle", str(near)]
                )
                rc = dexrl_main(["eval", str(src), *ev, "--policy", pol, *extra])
                if rc:
                    return rc
                name = f"{pol}-{objects}" + ("" if near is None else f"-near{near:g}")
                r = json.loads((src / "eval" / f"{name}.json").read_text())["all"]
                table.append((objects, "SO(3)" if near is None else f"≤ {near:g} rad", label, r))
    trend = ("reward", "metrics/angle_to_target", "targets_reached", "target_max_angle",
             "metrics/tips_touching")  # fmt: skip
    if student:
        trend = ("loss_behavior", *trend[1:], "ended_by_finished", "metrics/declared_success")
    print_training(run, rows, trend)
    print("\n| objects | targets | policy | success | median time to success (s) | "
          "targets / episode | drops / 100 |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for objects, targets, pol, r in table:
        print(f"| {objects} | {targets} | {pol} | {r['success']:.2f} | "
              f"{r['median_time_to_success']:.2f} | {r['targets']:.2f} | "
              f"{r['drops_per_100']:.1f} |")  # fmt: skip
    for objects, targets in dict.fromkeys((o, t) for o, t, _, _ in table):  # table order
        rs = {pol: r for o, t, pol, r in table if (o, t) == (objects, targets)}
        best = max(rs["random"]["success"], rs["zero"]["success"])
        verdict = "ABOVE" if rs["trained"]["success"] > best else "NOT above"
        who = "student" if student else "teacher"
        print(f"bench: {objects} objects, {targets} targets: {who} {verdict} both baselines "
              f"(success {rs['trained']['success']:.2f} against {best:.2f})")  # fmt: skip
        if "teacher" in rs:  # the bar: the student keeps >= 70 % of its teacher's
            t = rs["teacher"]["success"]
            ratio = rs["trained"]["success"] / t if t > 0 else float("nan")
            print(f"bench: {objects} objects, {targets} targets: student / teacher success "
                  f"{rs['trained']['success']:.2f} / {t:.2f} = {ratio:.2f} (bar: >= 0.70)")  # fmt: skip
    print_throughput(a.hand)
    return 0


def print_throughput(hand: str) -> None:
    print("\n| observation | worlds | points per world | camera pixels drawn from (median) | "
          "the observation alone (worlds × frames / s) | env steps with it (worlds × frames / "
          "s) |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for obs, n, p, pixels, obs_rate, step_rate in cloud_throughput(hand):
        print(f"| {obs} | {n} | {p} | {pixels} | {obs_rate:,.0f} | {step_rate:,.0f} |")
    print("\n| student PointNet widths | points per world | acting (samples / s) | "
          "learning, forward + backward (samples / s) |")  # fmt: skip
    print("|---|---|---|---|")
    for features, points, act_rate, learn_rate in student_throughput():
        print(f"| {', '.join(map(str, features))} | {points} | {act_rate:,.0f} | "
              f"{learn_rate:,.0f} |")  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
