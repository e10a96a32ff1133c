"""A user model (``--model FILE``): defaults from its size, its keyframes, and a
``config.json`` that names it relative to itself and pins it by sha256."""

import hashlib
import json
import shutil

from hybridpg_mj.cli import main
from hybridpg_mj.plants import model_path


def test_user_model_defaults_come_from_its_size(capsys, tmp_path):
    path = tmp_path / "double.xml"
    shutil.copy(model_path("double_cartpole.xml"), path)
    assert main(["pendulum", "--model", str(path), "--print-config"]) == 0
    config = json.loads(capsys.readouterr().out)
    # n = 6 states, p = 1 input: a full orthogonal frame has 6 directions; the default
    # preset's 600 steps of 0.05 s are 30 s on any step
    assert config["search"]["J"] == 6 and config["search"]["orthogonal"]
    assert config["search"]["horizon_s"] == 30.0
    assert main(["pendulum", "--model", str(path), "--preset", "paper", "--print-config"]) == 0
    assert json.loads(capsys.readouterr().out)["search"]["horizon_s"] is None


def test_keyframes_not_named_equilibrium_get_a_notice_and_task_keyframe_picks_one(
        capsys, tmp_path):
    xml = model_path("cartpole.xml").read_text().replace(
        "</mujoco>", '<keyframe><key name="start" qpos="0 0"/></keyframe></mujoco>')
    path = tmp_path / "keyed.xml"
    path.write_text(xml)
    assert main(["linearize", "--model", str(path), "--json"]) == 0
    err = capsys.readouterr().err
    assert "keyframes (start) but none named 'equilibrium'" in err
    code = main(["pendulum", "--model", str(path), "--set", "task.keyframe=nope",
                 "--runs", "1", "--iterations", "1", "--quiet", "--out",
                 str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "no keyframe named 'nope'" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_config_json_names_the_model_relative_to_itself_and_pins_it(capsys, tmp_path,
                                                                   monkeypatch):
    models = tmp_path / "models"
    models.mkdir()
    path = models / "mine.xml"
    shutil.copy(model_path("cartpole.xml"), path)
    out = tmp_path / "runs" / "first"
    # small: one run, two iterations, 64 candidate box gains a batch, K* from K_lin only
    argv = ["--runs", "1", "--iterations", "2", "--quiet", "--set", "init_batch=64",
            "--set", "k_star_scales=[1.0]"]
    assert main(["pendulum", "--model", str(path), *argv, "--out", str(out)]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["model"] == "../../models/mine.xml" and config["plant"] is None
    assert config["model_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert json.loads((out / "summary.json").read_text())["plant"] == "mine.xml"
    # fed back from elsewhere: the same summary, byte for byte
    monkeypatch.chdir(models)
    again = tmp_path / "again"
    assert main(["pendulum", "--config", str(out / "config.json"), "--quiet", "--out",
                 str(again)]) == 0
    assert (again / "summary.json").read_bytes() == (out / "summary.json").read_bytes()
    # a changed model is refused, one line, nothing written
    assert "leaves 0.000" in capsys.readouterr().err  # the default x0 ranks nothing: said so
    path.write_text(path.read_text().replace("<mujoco", "<!-- edited -->\n<mujoco", 1))
    code = main(["pendulum", "--config", str(out / "config.json"), "--quiet", "--out",
                 str(tmp_path / "third")])
    err = capsys.readouterr().err
    assert code == 2 and "the file changed" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "third").exists()
