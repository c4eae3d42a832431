"""Per-UAV policy export (ONNX, TorchScript, policy.json) and flying the exported models:
the same decisions as the torch policy, the run's own final evaluation reproduced."""

from __future__ import annotations

import json

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from uavtrack_rl import evaluate as evaluate_cli  # noqa: E402
from uavtrack_rl import export  # noqa: E402
from uavtrack_rl.envs import compose_config  # noqa: E402
from uavtrack_rl.training import RESULTS, Trainer  # noqa: E402

METHODS = ("zdrl", "vdn", "mappo")
AGENTS = ["active", "passive_0", "passive_1", "passive_2", "passive_3"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A smoke-budget run of each method, exported into RUN_DIR/export."""
    out = {}
    for method in METHODS:
        run_dir = tmp_path_factory.mktemp(method)
        Trainer(compose_config([f"algo={method}", "preset=smoke", "recipe=paper", "train.threads=1"]), run_dir).train()
        assert export.main([str(run_dir)]) == 0
        out[method] = run_dir
    return out


@pytest.mark.parametrize("method", METHODS)
def test_files_opset_and_spec(runs, method):
    models = runs[method] / "export"
    spec = json.loads((models / export.SPEC_FILE).read_text())
    assert spec["algo"] == method and [a["name"] for a in spec["agents"]] == AGENTS
    n_moves = len(spec["action"]["yaw_grid_deg"]) * len(spec["action"]["pitch_grid_deg"])
    assert [a["n_actions"] for a in spec["agents"]] == [n_moves * len(spec["action"]["power_levels_w"])] + [n_moves] * 4
    cols = spec["observation"]["columns"]
    assert cols[0]["name"] == "position" and cols[0]["scale"] == 1e-3 and cols[-1]["columns"][1] == spec["obs_dim"]
    for agent in spec["agents"]:
        model = onnx.load(str(models / agent["onnx"]))
        onnx.checker.check_model(model)
        assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
        assert [i.name for i in model.graph.input] == ["observation", "action_mask"]
        outputs = ["action", "yaw_index", "pitch_index"] + (["power_index"] if agent["role"] == "active" else [])
        assert [o.name for o in model.graph.output] == outputs
        assert (models / agent["torchscript"]).exists()


@pytest.mark.parametrize("method", METHODS)
def test_onnx_and_torchscript_choose_the_torch_action_on_10000_observations(runs, method):
    report = export.check_agreement(runs[method], runs[method] / "export", n=10_000)
    assert report["observations"] == 10_000
    assert report["onnx_equal"] == dict.fromkeys(AGENTS, 10_000)
    assert report["torchscript_equal"] == dict.fromkeys(AGENTS, 10_000)


def test_outputs_decode_the_action_and_honour_the_mask(runs):
    models = runs["zdrl"] / "export"
    spec = json.loads((models / export.SPEC_FILE).read_text())
    n_pitch, n_moves = len(spec["action"]["pitch_grid_deg"]), spec["action"]["n_moves"]
    obs = np.random.default_rng(0).normal(size=(64, spec["obs_dim"])).astype(np.float32)
    for agent in spec["agents"]:
        session = ort.InferenceSession(str(models / agent["onnx"]), providers=["CPUExecutionProvider"])
        n = agent["n_actions"]
        outs = session.run(None, {"observation": obs, "action_mask": np.ones((64, n), bool)})
        action, yaw, pitch = outs[:3]
        power = outs[3] if agent["role"] == "active" else np.zeros_like(action)
        np.testing.assert_array_equal(action, power * n_moves + yaw * n_pitch + pitch)
        assert (yaw < len(spec["action"]["yaw_grid_deg"])).all() and (pitch < n_pitch).all()
        if agent["role"] == "active":
            assert (power < len(spec["action"]["power_levels_w"])).all()
        # forbid the chosen action: another allowed one is chosen; a single allowed action is taken
        mask = np.ones((64, n), bool)
        mask[np.arange(64), action] = False
        other = session.run(["action"], {"observation": obs, "action_mask": mask})[0]
        assert (other != action).all() and mask[np.arange(64), other].all()
        only = np.zeros((64, n), bool)
        only[:, n - 1] = True
        assert (session.run(["action"], {"observation": obs, "action_mask": only})[0] == n - 1).all()


@pytest.mark.parametrize("method", METHODS)
def test_evaluate_policy_onnx_reproduces_the_final_evaluation(runs, method, capsys):
    """The exported models flown by onnxruntime print the torch policy's row, and the run's own final
    evaluation (results.json), to every printed digit (the references do not depend on the policy)."""
    run_dir = runs[method]
    assert evaluate_cli.main([str(run_dir), "--policy", "onnx", "--no-references"]) == 0
    onnx_lines = capsys.readouterr().out.splitlines()
    assert evaluate_cli.main([str(run_dir), "--no-references"]) == 0
    torch_lines = capsys.readouterr().out.splitlines()
    assert "(onnx models)" in onnx_lines[0]
    assert onnx_lines[1:-1] == torch_lines[1:-1]  # the table
    final = json.loads((run_dir / RESULTS).read_text())
    record = json.loads((run_dir / "evaluations" / "nominal.onnx.json").read_text())
    assert record["policy"] == "onnx"
    expected = evaluate_cli.format_table({"algo": method, "eval": final["eval"], "reference": {}})
    assert "\n".join(onnx_lines[1:3]) == expected


def test_evaluate_policy_onnx_on_another_scenario_matches_torch(runs, capsys):
    """An override flies the same exported models on another scenario: the same row as the torch policy."""
    run_dir, overrides = runs["zdrl"], ["env.trajectory.speed_mps=22", "train.eval_episodes=4"]
    assert evaluate_cli.main([str(run_dir), *overrides, "--policy", "onnx", "--no-references"]) == 0
    onnx_lines = capsys.readouterr().out.splitlines()
    assert evaluate_cli.main([str(run_dir), *overrides, "--no-references"]) == 0
    assert onnx_lines[1:-1] == capsys.readouterr().out.splitlines()[1:-1]


@pytest.mark.parametrize("method", ["qtran", "ippo"])
def test_other_methods_with_the_planner_hint_export_the_same_decisions(tmp_path, method):
    """QTRAN's utilities and IPPO's actor, on ``recipe=planner_hint``'s observation (the BS's suggested
    move appended as a one-hot of n_moves columns): ONNX and TorchScript choose the torch action."""
    Trainer(compose_config([f"algo={method}", "preset=smoke", "recipe=planner_hint", "train.threads=1"]),
            tmp_path).train()
    models = export.export_run(tmp_path, tmp_path / "models")
    spec = json.loads((models / export.SPEC_FILE).read_text())
    hint = spec["observation"]["columns"][-1]
    assert hint["name"] == "planner_hint" and hint["columns"] == [spec["obs_dim"] - spec["action"]["n_moves"],
                                                                   spec["obs_dim"]]
    report = export.check_agreement(tmp_path, models, n=1_000)
    assert report["onnx_equal"] == report["torchscript_equal"] == dict.fromkeys(AGENTS, 1_000)


def test_missing_run_and_missing_models_are_refused_in_one_line(runs, tmp_path, capsys):
    assert export.main([str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "RUN_DIR=" in err and "checkpoint.pt" in err
    assert evaluate_cli.main([str(runs["vdn"]), "--policy", "onnx", "--models", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--models=" in err and "python -m uavtrack_rl.export" in err


def test_export_needs_the_export_extra_only(runs, tmp_path, monkeypatch):
    """``pip install -e ".[export]"`` without ``pettingzoo``: the export and the ONNX flight still work."""
    import sys

    monkeypatch.setitem(sys.modules, "pettingzoo", None)  # import pettingzoo now raises ImportError
    monkeypatch.delitem(sys.modules, "uavtrack_rl.envs.pettingzoo_adapter", raising=False)
    models = export.export_run(runs["vdn"], tmp_path)
    report = export.check_agreement(runs["vdn"], models, n=300)
    assert report["onnx_equal"] == dict.fromkeys(AGENTS, 300)
    assert "uavtrack_rl.envs.pettingzoo_adapter" not in sys.modules


def test_scripted_run_is_refused_in_one_line(tmp_path, capsys):
    # what a scripted run leaves (the trainer writes results.json and no checkpoint for it)
    (tmp_path / RESULTS).write_text(json.dumps({"algo": "planner"}))
    assert export.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "algo=planner is a scripted reference" in err
    assert not (tmp_path / "export").exists()


def test_onnx_policy_refuses_models_of_another_observation(runs, tmp_path):
    spec = json.loads((runs["vdn"] / "export" / export.SPEC_FILE).read_text())
    spec["obs_dim"] += 1
    (tmp_path / export.SPEC_FILE).write_text(json.dumps(spec))
    _, _, env = export.load_run(runs["vdn"])
    with pytest.raises(ValueError, match="exported for obs_dim"):
        export.OnnxTeamPolicy(tmp_path, env)
