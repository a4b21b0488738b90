"""Mistakes a new user made following the README word for word (25 Dec, session 40):
each now ends in a one-line message that names the fix, or in what the user meant."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from pushwiper.cli import main
from pushwiper.errors import InvalidInputError

ROOT = Path(__file__).resolve().parents[1]


def test_an_abbreviated_flag_is_an_error_not_a_guess(tmp_path, capsys):
    """argparse took ``--policy.devic`` for ``--policy.device`` and started a 4,000-step
    run; a prefix is now refused as an unknown flag (a usage error: exit 2)."""
    argv = ["train", "--dataset.root", str(tmp_path), "--output_dir", str(tmp_path / "o")]
    with pytest.raises(SystemExit) as info:
        main([*argv, "--policy.devic", "cpu"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "unrecognized arguments: --policy.devic" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_every_subcommand_parser_refuses_abbreviations():
    from pushwiper.cli import build_parser

    parser = build_parser()
    assert parser.allow_abbrev is False
    sub = next(a for a in parser._actions if a.dest == "command")
    assert sub.choices and all(p.allow_abbrev is False for p in sub.choices.values())


def test_a_closed_pipe_ends_the_command_quietly():
    """``pushwiper ... | head -1``: the reader closing the pipe is no error of the command
    (exit 141 = 128 + SIGPIPE, nothing on stderr)."""
    code = "import sys\nfrom pushwiper.cli import main\nsys.exit(main(['planners']))\n"
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    proc.stdout.close()  # the reader goes away before the command writes
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141, err
    assert b"Broken pipe" not in err and b"Traceback" not in err, err


def test_a_collect_resume_with_other_flags_names_them_as_flags(tmp_path):
    from pushwiper._io import atomic_write_json
    from pushwiper.commands.collect import _check_settings, _runs_path

    atomic_write_json(_runs_path(tmp_path), {"dagger/s2": {"coach": None, "tasks": 150}})
    with pytest.raises(InvalidInputError) as info:
        _check_settings(tmp_path, "dagger/s2", {"coach": 0.2, "tasks": 150})
    msg = str(info.value)
    assert "without --coach (now --coach 0.2)" in msg and "None" not in msg


def test_width_wider_than_the_samples_is_refused():
    from pushwiper.eval_cases import EvalConfig

    with pytest.raises(InvalidInputError, match="no beam"):
        EvalConfig(push_wiper="policy_proxy", width=9)
    with pytest.raises(InvalidInputError, match="no beam"):
        EvalConfig(push_wiper="policy_proxy", width=5, num_samples=4)
    EvalConfig(push_wiper="policy_proxy", width=8)


@pytest.mark.skipif(
    importlib.util.find_spec("rtde_receive") is not None, reason="ur_rtde is installed here"
)
def test_example_05_on_a_robot_without_ur_rtde_says_so_in_one_line(tmp_path):
    """The 'first run' command of docs/ur7e.md on a machine without ``ur_rtde``: one line
    naming the install command, before any camera is opened (it used to end in a
    CameraError traceback)."""
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "05_clean_ur7e.py"),
            "--robot-ip",
            "192.0.2.1",
            "--dry-run",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "camera" not in proc.stderr.lower()
    assert "rtde_receive" in proc.stderr and "pip install" in proc.stderr
