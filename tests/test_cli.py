import subprocess
import sys

from testbed.cli import main


def test_worlds_lists_layouts_and_envs(capsys):
    assert main(["worlds"]) == 0
    out = capsys.readouterr().out
    assert "old_town" in out and "testbed/Maze-v0" in out and "random:RxC:SEED" in out


def test_bad_config_is_one_line_and_nonzero(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("nonsense = [\n")
    assert main(["worlds", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "c.toml" in err[0]


def test_console_script_help():
    out = subprocess.run([sys.executable, "-m", "testbed.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "demo" in out.stdout


def test_installed_console_script_runs():
    from importlib.metadata import entry_points
    from pathlib import Path
    scripts = {ep.name: ep.value for ep in entry_points(group="console_scripts")}
    assert scripts.get("testbed") == "testbed.cli:main"
    exe = Path(sys.executable).with_name("testbed")
    assert exe.exists(), "pip install . puts the testbed command beside the interpreter"
    out = subprocess.run([str(exe), "worlds"], capture_output=True, text=True)
    assert out.returncode == 0 and "testbed/LostTraveller-v0" in out.stdout


def test_unknown_subcommand_and_bad_option_exit_nonzero():
    out = subprocess.run([sys.executable, "-m", "testbed.cli", "fly"], capture_output=True, text=True)
    assert out.returncode == 2 and "invalid choice" in out.stderr
    out = subprocess.run([sys.executable, "-m", "testbed.cli", "learn", "--alpha", "lots"], capture_output=True, text=True)
    assert out.returncode == 2 and "--alpha" in out.stderr
