import mujoco
import pytest

from dexrl.cli import main


def test_models_list(capsys):
    assert main(["models", "list"]) == 0
    out = capsys.readouterr().out
    assert "shadow-like" in out and "svh-like" in out and "DoA per finger" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("bice-like"))
    assert "20" in line and "13" in line


def test_models_export_loads(tmp_path):
    out = tmp_path / "scene.xml"
    assert main(["models", "export", "--hand", "svh-like", "--task", "reorient", str(out)]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nu == 9 and m.body("object") is not None


def test_models_export_unknown_hand(tmp_path):
    with pytest.raises(SystemExit, match="valid hands"):
        main(["models", "export", "--hand", "nope", str(tmp_path / "x.xml")])


def test_unknown_task(capsys):
    assert main(["train", "juggling"]) == 2
    assert "valid tasks" in capsys.readouterr().err


def test_bench_random(capsys):
    assert main(["bench", "--hand", "svh-like", "--num-envs", "4", "--steps", "3"]) == 0
    assert "env-steps/s" in capsys.readouterr().out
