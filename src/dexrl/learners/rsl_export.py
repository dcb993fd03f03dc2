"""``dexrl export RUN``: an rsl_rl actor as TorchScript and ONNX, checked against PyTorch.

rsl_rl's models provide ``as_jit`` / ``as_onnx`` (recurrent state kept inside the TorchScript
module, passed explicitly through ONNX), and so does the point-cloud student
(:class:`dexrl.learners.point_student.PointRNNModel`); this module writes both and rolls the
env with the three to check that they give the same actions. A student whose point network
needs an eigendecomposition (``point_goal_rotation``) has no ONNX form: only its TorchScript
is written, and the message says why.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from dexrl.learners import rsl_ppo
from dexrl.runtime import CheckpointError


def export_main(run, out_dir: Path, argv: list[str]) -> int:
    """``run``: an opened run (or shipped policy); files go to ``out_dir/export``."""
    p = argparse.ArgumentParser(prog="dexrl export RUN", description="ONNX + TorchScript policy")
    p.add_argument("--out", default=None, help="folder (default: RUN/export)")
    p.add_argument("--no-check", action="store_true", help="skip the equivalence check")
    args = p.parse_args(argv)
    try:
        env = rsl_ppo.make_env(run, 1, 42, threads=1)
        model = run.learner_module().load_actor(run, env)
    except CheckpointError as e:
        print(f"dexrl export: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else out_dir / "export"
    out.mkdir(parents=True, exist_ok=True)
    jit_path, onnx_path = out / "policy.pt", out / "policy.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.jit.script(model.as_jit().cpu().eval()).save(str(jit_path))
        try:
            onnx_model = model.as_onnx(verbose=False).cpu().eval()
        except NotImplementedError as e:  # a point student's eigendecomposition (point_student)
            onnx_model, why = None, str(e)
        if onnx_model is not None:
            torch.onnx.export(
                onnx_model, onnx_model.get_dummy_inputs(), str(onnx_path), export_params=True,
                opset_version=18, input_names=onnx_model.input_names,
                output_names=onnx_model.output_names, dynamo=False,
            )  # fmt: skip
    if onnx_model is None:
        onnx_path.unlink(missing_ok=True)  # never leave an earlier export beside this one
        print(f"dexrl: wrote {jit_path}; no ONNX: {why}")
        onnx_path = None
    else:
        print(f"dexrl: wrote {jit_path} and {onnx_path}")
    if not args.no_check:
        err = check_export(env, model, jit_path, onnx_path)
        print(f"dexrl: exported policies match PyTorch (max |Δaction| {err:.2e})")
    env.close()
    return 0


def check_export(env, model, jit_path: Path, onnx_path: Path | None, steps: int = 20) -> float:
    """Roll ``env`` with ``model``; TorchScript and ONNX must give the same actions.

    ONNX (``onnx_path``; ``None``: none was written) is run with onnxruntime when installed;
    otherwise the graph is checked by ``onnx.checker``. Returns the largest absolute action difference.
    """
    import onnx

    sess = None
    if onnx_path is not None:
        onnx.checker.check_model(onnx.load(str(onnx_path)))
        try:
            import onnxruntime as ort

            sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
        except ImportError:
            pass
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        jit = torch.jit.load(str(jit_path))
    jit.reset()
    model.reset(None)
    recurrent = hasattr(model, "rnn")
    if recurrent:
        hsz, layers = model.rnn.rnn.hidden_size, model.rnn.rnn.num_layers
        h = np.zeros((layers, 1, hsz), np.float32)
        c = np.zeros((layers, 1, hsz), np.float32)
    obs = env.get_observations()
    worst = 0.0
    for _ in range(steps):
        with torch.inference_mode():
            ref = model(obs, stochastic_output=False)
            x = torch.cat([obs[g] for g in model.obs_groups], -1)  # the groups the model reads
            a_jit = jit(x)
        worst = max(worst, float((a_jit - ref).abs().max()))
        if sess is not None:
            feeds = {"obs": x.numpy()}
            names = [i.name for i in sess.get_inputs()]
            if recurrent:
                feeds["h_in"] = h
                if "c_in" in names:
                    feeds["c_in"] = c
            outs = sess.run(None, feeds)
            if recurrent:
                h = outs[1]
                if len(outs) > 2:
                    c = outs[2]
            worst = max(worst, float(np.abs(outs[0] - ref.numpy()).max()))
        obs, _, done, _ = env.step(ref)
        if bool(done.any()):
            break
    if worst > 1e-4:
        raise RuntimeError(f"exported policy differs from PyTorch (max |Δaction| {worst:.3g})")
    return worst
