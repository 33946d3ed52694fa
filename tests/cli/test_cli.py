"""The CLI explains itself and fails in one line: help, version, presets, typed configs, errors."""

import json
from pathlib import Path

import pytest

from admemo.cli import main as cli
from admemo.configfile import config_from_dict, config_to_dict, load_config, save_config
from admemo.data.allway import BuildConfig
from admemo.errors import AdmemoError
from admemo.eval.evaluate import EvalConfig
from admemo.reproduce import ReproduceConfig
from admemo.training.rl.trainer import RLConfig
from admemo.training.sft import SFTConfig


def test_top_level_help_describes_every_command(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in ("metrics", "data", "train", "eval", "reproduce", "plot-training"):
        assert f"  {name} " in out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("eval "))
    assert "Evaluate a model on the test split" in line  # the first docstring line of EvalConfig
    assert cli.main(["train", "--help"]) == 0
    assert "Supervised fine-tuning" in capsys.readouterr().out


def test_version(capsys):
    import admemo
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"admemo {admemo.__version__}"


def test_preset_help_shows_the_preset_values(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["train", "sft", "--preset", "tiny", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--preset" in out and "tiny: window=30, batch_size=32" in out
    block = out[out.index("--batch-size"):]
    assert "(default: 32)" in block[:200]  # the preset's value, not the paper's 128
    with pytest.raises(SystemExit):
        cli.main(["train", "sft", "--help"])
    block = capsys.readouterr().out
    assert "(default: 128)" in block[block.index("--batch-size"):][:200]


@pytest.mark.parametrize("cfg", [
    SFTConfig.tiny_preset(data=Path("d"), init=Path("m"), tiny={"hidden_size": 32}, max_steps=3, betas=(0.8, 0.9)),
    RLConfig.tiny_preset(init=Path("sft/model"), variant="capo", top_p=0.5),
    EvalConfig(model=Path("m"), memory_mode="reference", reference_kind="cot", horizon=8),
    BuildConfig(clips=12, workers=2),
    ReproduceConfig(overrides={"clips": 10, "horizons": [2]}),
])
def test_config_json_round_trip(cfg, tmp_path):
    d = json.loads(json.dumps(config_to_dict(cfg)))
    assert config_from_dict(type(cfg), d) == cfg
    save_config(tmp_path / "c.json", cfg, command="x")
    assert load_config(type(cfg), tmp_path / "c.json") == cfg
    if isinstance(cfg, SFTConfig):  # real JSON types, not str(v)
        assert d["window"] == 30 and d["betas"] == [0.8, 0.9] and d["io"]["data"] == "d" and d["tiny"] == {"hidden_size": 32}


def test_config_flag_reloads_and_flags_override(tmp_path):
    saved = SFTConfig.tiny_preset(data=tmp_path / "data", out=tmp_path / "run", epochs=3.5, betas=(0.8, 0.99), c2=2.0)
    save_config(tmp_path / "sft_config.json", saved, command="train sft")
    got = cli._parse(SFTConfig, ["--config", str(tmp_path / "sft_config.json"), "--batch-size", "7"], "admemo train sft")
    assert got == SFTConfig.tiny_preset(data=tmp_path / "data", out=tmp_path / "run", epochs=3.5, betas=(0.8, 0.99), c2=2.0,
                                        batch_size=7)


def test_bad_config_files_are_named_errors(tmp_path):
    f = tmp_path / "c.json"
    f.write_text(json.dumps({"window": 3, "wndow": 4}))
    with pytest.raises(AdmemoError, match=r"unknown SFTConfig keys \['wndow'\]"):
        load_config(SFTConfig, f)
    f.write_text(json.dumps({"window": "30"}))
    with pytest.raises(AdmemoError, match="window: expected an integer, got '30'"):
        load_config(SFTConfig, f)
    save_config(f, EvalConfig(model=Path("m")))
    with pytest.raises(AdmemoError, match="is a admemo.eval.evaluate:EvalConfig config"):
        load_config(SFTConfig, f)
    with pytest.raises(AdmemoError, match="no such file"):
        load_config(SFTConfig, tmp_path / "missing.json")


@pytest.mark.parametrize("args, message", [
    (["eval", "--model", "m", "--rollouts", "0"], "error: --rollouts must be >= 1, got 0"),
    (["eval", "--model", "m", "--horizon", "-1"], "error: --horizon must be >= 0, got -1"),
    (["eval", "--model", "m", "--top-p", "0"], "error: --top-p must be in (0, 1], got 0.0"),
    (["eval", "--model", "m", "--temperature", "-0.1"], "error: --temperature must be >= 0, got -0.1"),
    (["train", "sft", "--batch-size", "-1"], "error: --batch-size must be >= 1, got -1"),
    (["train", "sft", "--epochs", "0"], "error: --epochs must be > 0, got 0.0"),
    (["data", "allway", "--clips", "-5"], "error: --clips must be >= 1, got -5"),
    (["reproduce", "--workers", "0"], "error: --workers must be >= 1, got 0"),
    (["train", "sft", "--preset", "huge"], "error: --preset 'huge': not one of ['paper', 'tiny']"),
])
def test_range_errors_exit_2_in_one_line(args, message, capsys):
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.strip() == message and "Traceback" not in err


def test_missing_inputs_are_named_errors(tmp_path, capsys):
    assert cli.main(["data", "stats", str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {tmp_path / 'nope'}: no such dataset directory"
    assert cli.main(["eval", "--model", str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {tmp_path / 'nope'}: no such model directory"


def test_debug_shows_the_traceback(capsys, monkeypatch):
    assert cli.main(["--debug", "eval", "--model", "m", "--rollouts", "0"]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and err.strip().endswith("error: --rollouts must be >= 1, got 0")
    monkeypatch.setenv("ADMEMO_DEBUG", "1")
    assert cli.main(["eval", "--model", "m", "--rollouts", "0"]) == 2
    assert "Traceback" in capsys.readouterr().err


def test_unexpected_errors_name_the_bug_and_the_debug_flag(capsys, monkeypatch):
    def boom(self):
        raise RuntimeError("something\nbroke")
    monkeypatch.setattr(SFTConfig, "run", boom)
    assert cli.main(["train", "sft"]) == 1
    err = capsys.readouterr().err
    assert err.strip() == "error: unexpected RuntimeError: something broke (rerun with --debug (or ADMEMO_DEBUG=1) for the traceback)"
    assert cli.main(["--debug", "train", "sft"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_tyro_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["eval"])  # --model is required
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        cli.main(["eval", "--model", "m", "--rollouts", "many"])
    assert e.value.code == 2


@pytest.mark.slow
def test_the_admemo_process_exits_2_with_one_line(tmp_path):
    import os
    import subprocess
    import sys
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("ADMEMO_DEBUG", None)
    r = subprocess.run([sys.executable, "-m", "admemo.cli.main", "train", "sft", "--batch-size", "0"], capture_output=True,
                       text=True, env=env)
    assert (r.returncode, r.stdout, r.stderr) == (2, "", "error: --batch-size must be >= 1, got 0\n")
    r = subprocess.run([sys.executable, "-m", "admemo.cli.main", "--debug", "train", "sft", "--batch-size", "0"],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "Traceback (most recent call last)" in r.stderr and "__post_init__" in r.stderr


def test_cli_takes_the_same_strings():
    from admemo.agent.memory import MemoryMode
    from admemo.training.sft import SFTConfig
    assert cli._parse(SFTConfig, ["--memory-mode", "none"], "admemo train sft").memory_mode is MemoryMode.none
    got = cli._parse(EvalConfig, ["--model", "m", "--memory-mode", "reference"], "admemo eval")
    assert got.memory_mode is MemoryMode.reference
    with pytest.raises(SystemExit):
        cli._parse(SFTConfig, ["--memory-mode", "reference"], "admemo train sft")
